"""``python -m g1stack`` is the ``g1stack`` command."""

import sys

from g1stack.cli import main

sys.exit(main())

"""``python -m g1stack.hw_drivers.simulated.dds_g1``: the peer process (see the package docstring)."""

import sys

from g1stack.hw_drivers.simulated.dds_g1.cli import main

if __name__ == "__main__":
    sys.exit(main())

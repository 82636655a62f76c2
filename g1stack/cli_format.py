"""What every area's command-line module shares: a leaf module (stdlib only, imports no area).

g1stack/cli.py mounts the areas; the areas take their help formatter from here, never from g1stack.cli, so no area
imports the module that imports it.
"""

from __future__ import annotations

import argparse
import textwrap
from typing import Any


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the hand-wrapped descriptions and examples as written."""


def add_command(
    actions: argparse._SubParsersAction[argparse.ArgumentParser],
    name: str,
    *,
    help: str | None = None,
    description: str | None = None,
    **options: Any,
) -> argparse.ArgumentParser:
    """Add sub-command ``name`` under ``actions`` with the house's help formatter.

    ``description`` may be written as an indented triple-quoted block that starts and ends on its own lines: the
    block's common indentation and its first and last line breaks are removed, every other line break is kept as
    written (the formatter never re-wraps).
    """
    if description is not None:
        description = textwrap.dedent(description).strip("\n")
    return actions.add_parser(name, help=help, description=description, formatter_class=HelpFormatter, **options)

"""What every area's command-line module shares: a leaf module (the stdlib, g1stack.errors and, inside one function,
g1stack.presets: leaves too; it imports no area).

g1stack/cli.py mounts the areas; the areas take their help formatter, their shared options and the entry point's
error handling from here, never from g1stack.cli, so no area imports the module that imports it.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
import textwrap
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from g1stack.errors import G1StackError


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


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text}")
    return value


def nonnegative_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text}")
    return value


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    value = float(text)
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return value


def add_json_flag(parser: argparse.ArgumentParser, help: str = "print JSON") -> None:
    """``--json``: the command prints JSON on stdout instead of its text (the handler reads ``args.json``)."""
    parser.add_argument("--json", action="store_true", help=help)


def add_variant_option(parser: argparse.ArgumentParser, variants: Sequence[str]) -> None:
    """``--variant``: one of the robot variants ``variants``, the first by default."""
    parser.add_argument("--variant", choices=variants, default=variants[0], help="robot variant (default: %(default)s)")


def add_view_options(parser: argparse.ArgumentParser, help: str) -> None:
    """``--view`` (``help`` says what the 3D view in the browser shows) and ``--view-port``, the page's port."""
    parser.add_argument("--view", action="store_true", help=help)
    parser.add_argument("--view-port", type=int, default=8080, metavar="N", help="--view's port (default 8080)")


def add_mjcf_option(parser: argparse.ArgumentParser) -> None:
    """``--mjcf``: the G1 model file to load instead of the one g1stack.assets.resolve_g1_mjcf finds."""
    parser.add_argument("--mjcf", help="G1 MJCF (default: $G1STACK_MJCF, the user config, the installed model)")


def add_model_options(parser: argparse.ArgumentParser, variants: Sequence[str]) -> None:
    """The robot model a command loads: ``--mjcf`` and ``--variant``."""
    add_mjcf_option(parser)
    add_variant_option(parser, variants)


def walk_commands(
    parser: argparse.ArgumentParser, path: tuple[str, ...] = ()
) -> Iterator[tuple[tuple[str, ...], argparse.ArgumentParser]]:
    """Every parser below ``parser`` (itself first, at ``path``) with its command path, depth first."""
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from walk_commands(sub, (*path, name))


def resolve_profile_option(kind: str, name_or_path: str, command: str) -> Path:
    """The file of the ``kind`` profile (``"deploy"`` or ``"hw"``) that ``command``'s --profile names: a path, or a
    name under configs/KIND/. A file or name of the other kind is refused saying so (check_profile_kind)."""
    from g1stack.presets import PresetNotFound, check_profile_kind, resolve_preset

    try:
        path = resolve_preset(kind, name_or_path)
    except PresetNotFound as exc:
        try:  # the other kind's name: say it is the other kind
            other = resolve_preset("hw" if kind == "deploy" else "deploy", name_or_path)
        except PresetNotFound:
            raise exc from None
        check_profile_kind(other, kind, command)  # raises
        raise
    check_profile_kind(path, kind, command)
    return path


@contextlib.contextmanager
def command_errors(command: str, *errors: type[Exception]) -> Iterator[None]:
    """Re-raise any of ``errors`` from the block as a G1StackError ``"{command}: {exc}"`` (one line on stderr, exit
    status 2, no traceback: see run_main)."""
    try:
        yield
    except errors as exc:
        raise G1StackError(f"{command}: {exc}") from None


def run_main(parser: argparse.ArgumentParser, argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` and run the chosen command's ``handler``: the exit status of a ``g1stack`` entry point.

    A G1StackError prints as one line, ``g1stack: error: …``, and exits 2; Ctrl-C exits 130 quietly.
    """
    args = parser.parse_args(argv)
    try:
        return int(args.handler(args) or 0)
    except G1StackError as exc:
        print(f"g1stack: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("g1stack: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader went away (`g1stack robot info | head`): not an error; keep Python quiet at exit.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0

"""The one `g1stack` command: every level has --help, and every leaf command has a handler."""

from __future__ import annotations

import argparse

import pytest

from g1stack.cli import build_parser, main
from g1stack.cli_format import walk_commands


def _commands() -> list[tuple[str, ...]]:
    return [path for path, _ in walk_commands(build_parser())]


def test_expected_commands_exist() -> None:
    commands = set(_commands())
    expected = {("assets", "install"), ("assets", "info"), ("robot", "info"), ("robot", "view"), ("robot", "render")}
    assert expected <= commands


@pytest.mark.parametrize("path", _commands(), ids=lambda p: " ".join(p) or "g1stack")
def test_help_on_every_level(path: tuple[str, ...], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main([*path, "--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: g1stack {' '.join(path)}".rstrip())
    body = out.split("\n\n", 1)[1]  # something beyond the usage line
    assert len(body.strip()) > 20


def test_leaf_commands_have_handlers() -> None:
    for path, parser in walk_commands(build_parser()):
        has_sub = any(isinstance(a, argparse._SubParsersAction) for a in parser._actions)
        if path and not has_sub:
            assert callable(parser.get_default("handler")), f"g1stack {' '.join(path)} has no handler"


def test_missing_subcommand_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["assets"])
    assert exit_info.value.code == 2
    assert "required: ACTION" in capsys.readouterr().err


def test_every_command_is_documented() -> None:
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[1] / "docs" / "cli.md").read_text()
    for path in _commands():
        if path:
            assert f"`g1stack {' '.join(path)}" in doc, f"docs/cli.md does not document `g1stack {' '.join(path)}`"

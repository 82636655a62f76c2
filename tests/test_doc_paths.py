"""Repository paths the docs name in code spans exist: a module moved or split leaves no page pointing at its old file.

A span is taken for a repository path when all of it is one: it starts with an area folder (``contract/``,
``deploy/``, ``hw_drivers/``, …) and ends in ``.py`` or ``/``, optionally followed by a pytest node id
(``::load_motion``) or a line number (``:12``). Spans with glob characters or placeholders
(``configs/deploy/*.yaml``, ``hw_drivers/backends/<name>.py``) name no one path and are skipped, and so is code
in fenced blocks. Another project's path is written so it does not start with an area folder.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PAGES = [REPO / "README.md", *sorted((REPO / "docs").rglob("*.md"))]
# The top-level folders of the tree that hold code, tests or packaged data.
AREAS = (
    "contract",
    "deploy",
    "hw_drivers",
    "sim",
    "train",
    "g1stack",
    "scripts",
    "tests",
    "sim_tests",
    "configs",
    "policies",
)
FENCE = re.compile(r"^\s*(```|~~~)")
SPAN = re.compile(r"(?<!`)(`+)(?!`)(.+?)(?<!`)\1(?!`)")
REPO_PATH = re.compile(rf"(?P<path>(?:{'|'.join(AREAS)})/\S*?(?:\.py|/))(?:::\S+|:\d+)?")
NOT_ONE_PATH = re.compile(r"[*?\[\]{}<>…]|\.\.\.")


def path_spans(text: str) -> list[tuple[int, str, str]]:
    """``(line number, span, path)`` for every code span outside fenced blocks that names a repository path."""
    found = []
    fenced = False
    for number, line in enumerate(text.splitlines(), start=1):
        if FENCE.match(line):
            fenced = not fenced
            continue
        if fenced:
            continue
        for span in SPAN.finditer(line):
            content = span.group(2).strip()
            match = REPO_PATH.fullmatch(content)
            if match is not None and not NOT_ONE_PATH.search(content):
                found.append((number, content, match["path"]))
    return found


def test_the_matcher_takes_paths_and_skips_patterns() -> None:
    text = "\n".join(
        [
            "`deploy/safety/layer.py` and `hw_drivers/backends/`, `deploy/policy_runtime/motion_table.py::load_motion`",
            "`configs/deploy/<name>.yaml`, `deploy/*.py`, `deploy/…/x.py`, `python deploy/cli.py`, `SafetyLayer`",
            "```text",
            "`deploy/in_a_fence.py`",
            "```",
            "`tests/deploy/test_loop.py:12`",
        ]
    )
    assert [(line, path) for line, _, path in path_spans(text)] == [
        (1, "deploy/safety/layer.py"),
        (1, "hw_drivers/backends/"),
        (1, "deploy/policy_runtime/motion_table.py"),
        (6, "tests/deploy/test_loop.py"),
    ]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_paths_in_code_spans_exist(page: Path) -> None:
    name = page.relative_to(REPO)
    missing = []
    for line, span, path in path_spans(page.read_text(encoding="utf-8")):
        target = REPO / path
        if not (target.is_dir() if path.endswith("/") else target.is_file()):
            missing.append(f"{name}:{line}: `{span}`")
    assert not missing, "paths that do not exist in the repository:\n" + "\n".join(missing)

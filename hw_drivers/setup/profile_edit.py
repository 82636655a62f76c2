"""Edit numbers in a hardware profile YAML in place (comments and layout kept), and show the change as a diff.

The profiles in configs/hw/ keep one motor per line (``- {joint: …, id: …, zero_offset: 0.0}``) and one extra
joint per line (``name: {lower: …, upper: …}``); :func:`apply_edits` rewrites the numbers on those lines only and
then checks that the edited text parses to exactly the old mapping with the new values. A profile laid out
otherwise is re-written whole with ``yaml.safe_dump`` (its comments are lost; the result says so).
"""

from __future__ import annotations

import copy
import difflib
import re
from dataclasses import dataclass
from typing import Any

import yaml

from g1stack.hw_drivers.types import HardwareError
from g1stack.yaml_io import parse_yaml

_NUMBER = r"-?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"


@dataclass(frozen=True)
class Edit:
    """Set ``key`` of the mapping found at ``where`` to ``value``.

    ``where`` is ``("motor", JOINT)`` (the motor/servo entry whose ``joint`` is JOINT, under ``options``) or
    ``("extra_joint", JOINT)`` (``extra_joints.JOINT``).
    """

    where: tuple[str, str]
    key: str
    value: float


def motor_entries(raw: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Joint → its motor entry (a dict inside ``raw``): options.servos, options.motors or options.ports[].motors."""
    options = raw.get("options") or {}
    lists = [options.get("servos"), options.get("motors")]
    lists += [p.get("motors") for p in options.get("ports") or [] if isinstance(p, dict)]
    entries: dict[str, dict[str, Any]] = {}
    for entries_list in lists:
        for entry in entries_list or []:
            if isinstance(entry, dict) and isinstance(entry.get("joint"), str):
                entries[entry["joint"]] = entry
    return entries


def _target(raw: dict[str, Any], edit: Edit) -> dict[str, Any]:
    kind, joint = edit.where
    if kind == "motor":
        return motor_entries(raw)[joint]
    extra: dict[str, dict[str, Any]] = raw.setdefault("extra_joints", {})
    return extra.setdefault(joint, {})


def _format(value: float) -> str:
    text = f"{value:.4f}".rstrip("0")
    return text + "0" if text.endswith(".") else text


def _edit_line(lines: list[str], edit: Edit, start: int) -> bool:
    """Rewrite ``edit`` on its one line; False when the layout is not the one-entry-per-line kind."""
    kind, joint = edit.where
    name = re.escape(joint)
    if kind == "motor":
        pattern = re.compile(rf"\{{[^{{}}]*\bjoint:\s*['\"]?{name}['\"]?\s*[,}}]")
    else:
        pattern = re.compile(rf"^\s*['\"]?{name}['\"]?:\s*\{{[^{{}}]*\}}")
    hits = [i for i in range(start, len(lines)) if pattern.search(lines[i])]
    if len(hits) != 1:
        return False
    i = hits[0]
    line = lines[i]
    key = re.compile(rf"(\b{re.escape(edit.key)}:\s*){_NUMBER}")
    if key.search(line):
        lines[i] = key.sub(lambda m: m.group(1) + _format(edit.value), line, count=1)
    else:  # no such key yet: add it before the entry's closing brace
        close = line.rfind("}")
        if close < 0:
            return False
        lines[i] = f"{line[:close].rstrip()}, {edit.key}: {_format(edit.value)}{line[close:]}"
    return True


@dataclass(frozen=True)
class EditResult:
    text: str
    kept_layout: bool
    """False: the profile was re-written by yaml.safe_dump (comments lost)."""


def apply_edits(text: str, edits: list[Edit], where: str) -> EditResult:
    """The profile ``text`` with ``edits`` applied (see the module docstring); HardwareError if it does not parse."""
    raw = parse_yaml(text, where, error=HardwareError, what="profile")
    if not isinstance(raw, dict):
        raise HardwareError(f"{where}: a profile is a mapping with a 'backend' key")
    wanted = copy.deepcopy(raw)
    for edit in edits:
        _target(wanted, edit)[edit.key] = float(_format(edit.value))
    lines = text.splitlines(keepends=True)
    extra_start = next((i for i, line in enumerate(lines) if re.match(r"^extra_joints:", line)), 0)
    ok = all(_edit_line(lines, e, extra_start if e.where[0] == "extra_joint" else 0) for e in edits)
    if ok:
        edited = "".join(lines)
        try:
            if yaml.safe_load(edited) == wanted:
                return EditResult(edited, True)
        except yaml.YAMLError:
            pass
    return EditResult(yaml.safe_dump(wanted, sort_keys=False, width=120), False)


def unified_diff(old: str, new: str, path: str) -> str:
    """``diff -u`` of the two texts ("" when equal)."""
    return "".join(
        difflib.unified_diff(
            old.splitlines(keepends=True), new.splitlines(keepends=True), f"{path} (now)", f"{path} (calibrated)"
        )
    )

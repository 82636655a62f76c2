"""Dataclass configs ↔ plain dicts (YAML presets, run snapshots, ``--set key=value`` overrides).

The dataclasses are the schema (types, defaults, validation in ``__post_init__``); YAML only names values. Reading
is strict: an unknown key is an error that lists the known ones, so a typo never silently trains with a default.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import yaml

from g1stack.contract.dataclass_io import from_mapping, to_plain
from g1stack.contract.errors import G1StackError

__all__ = ["ConfigError", "from_plain", "merge", "parse_override", "to_plain"]


class ConfigError(G1StackError, ValueError):
    """A config file or override does not fit the schema; the message names the key path."""


def from_plain(cls: type, data: Mapping[str, Any], where: str = "") -> Any:
    """An instance of dataclass ``cls`` from a mapping; ConfigError naming the key path on any misfit.

    contract.dataclass_io's rules, lenient: a single value fills a one-element tuple, a float field reads a
    numeric string (YAML 1.1 reads ``3e-4`` as one)."""
    return from_mapping(cls, data, where, error=ConfigError, lenient=True)


def merge(base: dict[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """``override`` merged into a copy of ``base`` (nested mappings merged, everything else replaced)."""
    out = dict(base)
    for k, v in override.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = merge(dict(out[k]), v)
        else:
            out[k] = v
    return out


def parse_override(text: str) -> dict[str, Any]:
    """``"ppo.learning_rate=3e-4"`` → ``{"ppo": {"learning_rate": 3e-4}}`` (the value parsed as YAML)."""
    if "=" not in text:
        raise ConfigError(f"override {text!r}: expected KEY=VALUE, e.g. env.num_envs=128")
    key, raw = text.split("=", 1)
    parts = [p for p in key.strip().split(".") if p]
    if not parts:
        raise ConfigError(f"override {text!r}: empty key")
    value: Any = yaml.safe_load(raw) if raw.strip() else ""
    for part in reversed(parts):
        value = {part: value}
    return value

"""Frozen config dataclasses ↔ plain values (YAML, JSON), strictly, for every area's config files.

The dataclasses are the schema (types, defaults, validation in ``__post_init__``); a file only names values.
Reading is strict: an unknown key is an error listing the known ones and a missing key without a default is an
error naming it, so a typo never silently runs with a default. Every message starts with the key path (``where``,
e.g. ``"configs/hw/can.yaml: options.motors[1]"``) and is raised as the caller's error type (``error``, an
exception class built from the message), so training raises ConfigError and the hardware layer HardwareError.

Type rules (``from_mapping``): ``X | None`` takes null; a nested dataclass takes a mapping (or, when it has exactly
as many fields as values, a list: a range written ``[low, high]``); ``tuple[X, ...]`` and ``list[X]`` take a list;
``tuple[A, B]`` a list of that length; ``dict`` a mapping; ``float`` any number, ``int`` an integer, ``bool`` true
or false, ``str`` a string (a bool is never a number). ``lenient=True`` (training configs) also reads a single
value as a one-element tuple and a numeric string as a float field's number (YAML 1.1 reads ``3e-4`` as a string).
stdlib only.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Mapping
from typing import Any, TypeVar

T = TypeVar("T")
ErrorType = type[Exception]


def to_plain(value: Any) -> Any:
    """Dataclasses → dicts (init fields), tuples → lists, mappings → str-keyed dicts, recursively."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_plain(getattr(value, f.name)) for f in dataclasses.fields(value) if f.init}
    if isinstance(value, (tuple, list)):
        return [to_plain(v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): to_plain(v) for k, v in value.items()}
    return value


def from_mapping(cls: type[T], data: Any, where: str = "", *, error: ErrorType, lenient: bool = False) -> T:
    """An instance of dataclass ``cls`` from ``data``; ``error(message)`` raised on any misfit (see the module text).

    A ValueError or TypeError from the dataclass's own validation is re-raised as ``error`` with ``where`` in
    front, unless it already is of the error type.
    """
    label = where or cls.__name__
    if not isinstance(data, Mapping):
        raise error(f"{label}: expected a mapping for {cls.__name__}, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    known = {f.name: f for f in dataclasses.fields(cls) if f.init}  # type: ignore[arg-type]
    unknown = [k for k in data if k not in known]
    if unknown:
        raise error(f"{label}: unknown key(s) {unknown}; known: {sorted(known)}")
    kwargs = {}
    for name, f in known.items():
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise error(f"{label}: missing key {name!r}")
            continue
        kwargs[name] = _convert(hints[name], data[name], f"{where}.{name}" if where else name, error, lenient)
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as exc:
        if isinstance(exc, error):
            raise
        raise error(f"{label}: {exc}") from None


def _strip_optional(tp: Any) -> tuple[Any, bool]:
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return (args[0] if len(args) == 1 else tp), len(args) < len(typing.get_args(tp))
    return tp, False


def _convert(tp: Any, value: Any, where: str, error: ErrorType, lenient: bool) -> Any:
    inner, optional = _strip_optional(tp)
    if value is None:
        if optional:
            return None
        raise error(f"{where}: may not be null")
    if dataclasses.is_dataclass(inner) and isinstance(inner, type):
        if dataclasses.is_dataclass(value):
            return value
        if isinstance(value, (list, tuple)):
            names = [f.name for f in dataclasses.fields(inner) if f.init]
            if len(value) == len(names):  # a range written as [low, high]
                value = dict(zip(names, value, strict=True))
        return from_mapping(inner, value, where, error=error, lenient=lenient)
    origin = typing.get_origin(inner)
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            if not lenient:
                raise error(f"{where}: expected a list, got {value!r}")
            value = [value]
        args = typing.get_args(inner)
        if origin is list or (len(args) == 2 and args[1] is Ellipsis):
            item = args[0] if args else Any
            items = [_convert(item, v, f"{where}[{i}]", error, lenient) for i, v in enumerate(value)]
            return items if origin is list else tuple(items)
        if len(args) != len(value):
            raise error(f"{where}: expected {len(args)} values, got {len(value)}")
        pairs = enumerate(zip(args, value, strict=True))
        return tuple(_convert(a, v, f"{where}[{i}]", error, lenient) for i, (a, v) in pairs)
    if origin is dict or inner is dict:
        if not isinstance(value, Mapping):
            raise error(f"{where}: expected a mapping, got {value!r}")
        return dict(value)
    if inner is float:
        if lenient and isinstance(value, str):
            try:
                value = float(value)
            except ValueError:
                raise error(f"{where}: expected a number, got {value!r}") from None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise error(f"{where}: expected a number, got {value!r}")
        return float(value)
    expected = {int: "an integer", bool: "true or false", str: "a string"}.get(inner)
    if expected is not None and (not isinstance(value, inner) or (inner is int and isinstance(value, bool))):
        raise error(f"{where}: expected {expected}, got {value!r}")
    return value

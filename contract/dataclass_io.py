"""Frozen config dataclasses ↔ plain values (YAML, JSON), strictly, for every area's config files.

The dataclasses are the schema (types, defaults, validation in ``__post_init__``); a file only names values.
Reading is strict: an unknown key is an error listing the known ones and a missing key without a default is an
error naming it, so a typo never silently runs with a default. Every message starts with the key path (``where``,
e.g. ``"configs/hw/can.yaml: options.motors[1]"``) and is raised as the caller's error type (``error``, an
exception class built from the message), so training raises ConfigError and the hardware layer HardwareError.
A ``where`` that ends in ``:`` (``"configs/deploy/g1.yaml:"``, what ``g1stack.yaml_io.load_yaml`` passes) names
the file: its keys follow after a space (``"configs/deploy/g1.yaml: loop.decay_s"``).

Type rules (``from_mapping``): ``X | None`` takes null; a nested dataclass takes a mapping (or, when it has exactly
as many fields as values, a list: a range written ``[low, high]``); ``tuple[X, ...]`` and ``list[X]`` take a list;
``tuple[A, B]`` a list of that length; ``dict`` a mapping; ``float`` any number, ``int`` an integer, ``bool`` true
or false, ``str`` a string (a bool is never a number). ``lenient=True`` (training configs) also reads a single
value as a one-element tuple and a numeric string as a float field's number (YAML 1.1 reads ``3e-4`` as a string).

Declared field checks (``Range``, ``check_fields``): a number field states its bounds and unit in its annotation,
and the dataclass's ``__post_init__`` calls ``check_fields(self, SomeFieldError)`` once::

    @dataclass(frozen=True)
    class LoopConfig:
        decay_s: Annotated[float, Range(ge=0.0, le=5.0, unit="s")] = 0.05  # the docstring below it as ever
        retries: Annotated[int, Range(ge=1)] = 3
        max_velocity: Annotated[tuple[float, ...], Range(unit="m/s")] = (1.0, 0.5)   # each element checked
        fall_min_height: Annotated[float | None, Range(ge=0.0, unit="m")] = 0.35       # None passes

        def __post_init__(self) -> None:
            check_fields(self, DeployConfigError, "loop")  # DeployConfigError("loop.decay_s", "must be >= 0 ...")

A ``float`` field must be a finite number (never a bool; an int is stored as its float), an ``int`` field an
integer (never a bool); ``tuple``/``list`` elements and ``dict`` values are checked one by one (``name[2]``,
``name['key']``). Bounds are ``ge``/``gt`` (≥, >) and ``le``/``lt`` (≤, <); the message names the field path,
the bounds and the unit: ``loop.decay_s: must be >= 0 and <= 5 s, got 6.0``. ``POSITIVE``, ``NON_NEGATIVE`` and
``FINITE`` are the common ones without a unit. Checks run at construction and load time, never on a hot path.

Numbers in text (``parse_float``): a field of a text file or a command line read as ``float()`` reads it, None when
it is no number, so each reader words its own error (and its own check of NaN and infinity).

Reports (``json_float``, ``json_safe``): JSON has no NaN or infinity, so a non-finite float is written as null
(``json.dumps`` would write the invalid token ``NaN``); numpy arrays and scalars become lists and numbers.
numpy + stdlib only, like the rest of contract/: the YAML file reader that uses this module is
``g1stack.yaml_io``.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Callable, Mapping
from typing import Annotated, Any, Literal, TypeVar, overload

import numpy as np

T = TypeVar("T")
ErrorType = type[Exception]
FieldErrorType = Callable[[str, str], Exception]
"""Builds the error of one field from (field path, message), like SpecError and DeployConfigError."""

__all__ = [
    "FINITE",
    "NON_NEGATIVE",
    "POSITIVE",
    "Range",
    "check_fields",
    "check_number",
    "from_mapping",
    "json_float",
    "json_safe",
    "parse_float",
    "to_plain",
]


# -- declared field checks -----------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Range:
    """A number field's declared check: finite, within the bounds given (``ge`` ≥, ``gt`` >, ``le`` ≤, ``lt`` <),
    in ``unit`` (named in the message). Used as ``Annotated[float, Range(gt=0.0, unit="s")]``."""

    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    unit: str = ""

    def __post_init__(self) -> None:
        if self.ge is not None and self.gt is not None:
            raise TypeError("Range: give ge or gt, not both")
        if self.le is not None and self.lt is not None:
            raise TypeError("Range: give le or lt, not both")

    def text(self) -> str:
        """The bounds and the unit as the messages write them: ``"> 0 and <= 5 s"`` (``""`` when unbounded)."""
        pairs = ((">=", self.ge), (">", self.gt), ("<=", self.le), ("<", self.lt))
        parts = [
            f"{op} {bound if isinstance(bound, int) else format(bound, 'g')}"
            for op, bound in pairs
            if bound is not None
        ]
        return " and ".join(parts) + (f" {self.unit}" if parts and self.unit else "")

    def refusal(self, value: Any, *, integer: bool = False) -> str | None:
        """Why ``value`` does not fit (``"must be ..., got ..."``), or None when it does. A bool is never a number;
        ``integer`` asks for an int (a float field takes an int too)."""
        bounds = self.text()
        if integer:
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not self.admits(value):
                return f"must be an integer{' ' + bounds if bounds else ''}, got {value!r}"
            return None
        number = not isinstance(value, (bool, np.bool_)) and isinstance(value, (int, float, np.integer, np.floating))
        if not number or not math.isfinite(value):
            return f"must be a finite number{' ' + bounds if bounds else _in(self.unit)}, got {value!r}"
        return None if self.admits(value) else f"must be {bounds}, got {value!r}"

    def admits(self, value: float | np.integer[Any] | np.floating[Any]) -> bool:
        """True when the number ``value`` is within the bounds (NaN never is)."""
        return not (
            (self.ge is not None and not value >= self.ge)
            or (self.gt is not None and not value > self.gt)
            or (self.le is not None and not value <= self.le)
            or (self.lt is not None and not value < self.lt)
        )


def _in(unit: str) -> str:
    return f" in {unit}" if unit else ""


FINITE = Range()
"""Any finite number."""
POSITIVE = Range(gt=0.0)
"""A finite number > 0."""
NON_NEGATIVE = Range(ge=0.0)
"""A finite number >= 0."""


def _value_error(field: str, message: str) -> Exception:
    return ValueError(f"{field}: {message}" if field else message)


@overload
def check_number(
    value: Any, rule: Range, field: str, error: FieldErrorType | None = None, *, integer: Literal[False] = False
) -> float: ...
@overload
def check_number(
    value: Any, rule: Range, field: str, error: FieldErrorType | None = None, *, integer: Literal[True]
) -> int: ...
@overload
def check_number(
    value: Any, rule: Range, field: str, error: FieldErrorType | None = None, *, integer: bool
) -> float | int: ...
def check_number(
    value: Any, rule: Range, field: str, error: FieldErrorType | None = None, *, integer: bool = False
) -> float | int:
    """``value`` checked against ``rule``: the float (or, with ``integer``, the int) it stands for; else
    ``error(field, message)`` raised (a ValueError ``"field: message"`` without ``error``). For a number that is
    not a dataclass field (a command-line value, a document's entry)."""
    message = rule.refusal(value, integer=integer)
    if message is not None:
        raise (error or _value_error)(field, message)
    return int(value) if integer else float(value)


@dataclasses.dataclass(frozen=True)
class _Declared:
    name: str
    rule: Range
    shape: str  # "scalar", "items" (tuple/list), "values" (dict)
    integer: bool
    as_tuple: bool


_DECLARED: dict[type, tuple[_Declared, ...]] = {}
"""_declared's answers by class (a dict, not functools.cache: mypy does not take a class as Hashable there)."""


def _declared(cls: type) -> tuple[_Declared, ...]:
    """The Range-annotated fields of dataclass ``cls``, read once per class."""
    known = _DECLARED.get(cls)
    if known is not None:
        return known
    hints = typing.get_type_hints(cls, include_extras=True)
    out = []
    for f in dataclasses.fields(cls):
        inner, _ = _strip_optional(hints[f.name])
        if typing.get_origin(inner) is not Annotated:
            continue
        base, *extras = typing.get_args(inner)
        rules = [e for e in extras if isinstance(e, Range)]
        if not rules:
            continue
        base, _ = _strip_optional(base)
        origin, args = typing.get_origin(base), typing.get_args(base)
        if base in (float, int):
            shape, item = "scalar", base
        elif origin in (tuple, list) and args and all(a in (float, int, Ellipsis) for a in args):
            shape, item = "items", args[0]
        elif origin is dict and len(args) == 2 and args[1] in (float, int):
            shape, item = "values", args[1]
        else:
            raise TypeError(f"{cls.__name__}.{f.name}: Range applies to float, int, or a tuple, list or dict of them")
        out.append(_Declared(f.name, rules[0], shape, item is int, origin is tuple))
    declared = _DECLARED[cls] = tuple(out)
    return declared


def check_fields(obj: object, error: FieldErrorType | None = None, prefix: str = "") -> None:
    """Check every ``Annotated[..., Range(...)]`` field of dataclass instance ``obj`` (see the module text), in
    field order; the first misfit raises ``error(path, message)`` with ``path`` = ``prefix.name`` (a ValueError
    ``"path: message"`` without ``error``). A float field's int is stored as its float, a tuple field's list as a
    tuple (frozen dataclasses included). None passes (an optional field's "off")."""
    set_ = object.__setattr__
    for d in _declared(type(obj)):
        value = getattr(obj, d.name)
        if value is None:
            continue
        path = f"{prefix}.{d.name}" if prefix else d.name
        if d.shape == "scalar":
            set_(obj, d.name, check_number(value, d.rule, path, error, integer=d.integer))
        elif d.shape == "items":
            if not isinstance(value, (tuple, list)):
                raise (error or _value_error)(path, f"must be a list of numbers, got {value!r}")
            items = [check_number(v, d.rule, f"{path}[{i}]", error, integer=d.integer) for i, v in enumerate(value)]
            set_(obj, d.name, tuple(items) if d.as_tuple else items)
        else:
            if not isinstance(value, Mapping):
                raise (error or _value_error)(path, f"must be a mapping to numbers, got {value!r}")
            set_(obj, d.name, {k: check_number(v, d.rule, f"{path}[{k!r}]", error, integer=d.integer)
                               for k, v in value.items()})  # fmt: skip


# -- numbers in text -----------------------------------------------------------------------------------------------


def parse_float(text: str) -> float | None:
    """The number ``text`` spells, as ``float()`` reads it (white space around it allowed; ``"nan"`` and ``"inf"``
    are numbers too: a caller that needs a finite one checks ``math.isfinite``), or None when it spells none."""
    try:
        return float(text)
    except ValueError:
        return None


# -- JSON-safe numbers for reports ---------------------------------------------------------------------------------


def json_float(value: Any) -> float | None:
    """``value`` as a float when it is a finite real number (numpy's included); None for NaN, ±inf, None, a bool
    or anything else (JSON has no NaN: reports write a missing or undefined figure as null)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        return None
    out = float(value)
    return out if math.isfinite(out) else None


def json_safe(value: Any) -> Any:
    """A copy of ``value`` that ``json.dumps(..., allow_nan=False)`` accepts where it holds numbers: NaN and ±inf
    → None, numpy arrays → nested lists, numpy scalars → Python numbers, tuples → lists, mappings → dicts; strings,
    ints, bools, None and anything else (left to the caller's ``default=``) unchanged."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, (str, int, type(None))):
        return value
    if isinstance(value, Mapping):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray) and value.dtype.kind == "f":  # one pass over the array, not one per element
        finite = np.isfinite(value)
        if finite.all():
            return value.tolist()
        out = value.astype(object)
        out[~finite] = None
        return out.tolist()
    if isinstance(value, (np.ndarray, np.generic)):
        return json_safe(value.tolist())
    return value


# -- reading mappings into dataclasses -----------------------------------------------------------------------------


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
    label = where.removesuffix(":") or cls.__name__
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
        kwargs[name] = _convert(hints[name], data[name], _key(where, name), error, lenient)
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as exc:
        if isinstance(exc, error):
            raise
        raise error(f"{label}: {exc}") from None


def _key(where: str, name: str) -> str:
    if not where:
        return name
    return f"{where} {name}" if where.endswith(":") else f"{where}.{name}"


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
            number = parse_float(value)
            if number is None:
                raise error(f"{where}: expected a number, got {value!r}")
            value = number
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise error(f"{where}: expected a number, got {value!r}")
        return float(value)
    expected = {int: "an integer", bool: "true or false", str: "a string"}.get(inner)
    if expected is not None and (not isinstance(value, inner) or (inner is int and isinstance(value, bool))):
        raise error(f"{where}: expected {expected}, got {value!r}")
    return value

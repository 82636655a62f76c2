"""PolicySpec ↔ JSON ↔ ONNX ``metadata_props``, at full float precision, with precise errors.

Two metadata keys (string → string, as ONNX stores them):

- ``g1stack.contract_version``: the schema version as a decimal string, e.g. ``"1"``; readable without parsing the
  JSON, so a newer policy is refused with "upgrade g1stack" rather than a confusing schema error.
- ``g1stack.policy_spec``: the whole PolicySpec as one JSON object (see docs/contract.md for an example).

Floats are written with Python's ``repr`` (shortest text that parses back to the same float64), so every value,
float32-origin ones included, round-trips bit-exactly. NaN and infinities are refused when writing and when reading.
Reading refuses malformed JSON (with line and column), duplicate keys, missing keys, wrong types and unknown keys
(so a typo is never silently ignored), each as a MetadataError naming the dotted field.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from typing import Any, Literal, TypeVar

from g1stack.contract.errors import MetadataError, SpecError
from g1stack.contract.gait_clock import GaitClockSpec
from g1stack.contract.onnx_reference import OnnxReferenceSpec
from g1stack.contract.policy_spec import (
    CONTRACT_VERSION,
    ActionSpec,
    MotionRef,
    ObsSpec,
    ObsTermSpec,
    PolicySpec,
    RobotContract,
)

METADATA_KEY_SPEC = "g1stack.policy_spec"
"""ONNX metadata key holding the PolicySpec JSON."""
METADATA_KEY_VERSION = "g1stack.contract_version"
"""ONNX metadata key holding the contract version, decimal string."""

T = TypeVar("T")
_MISSING = object()


def _join(path: str, key: str | int) -> str:
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else key


def _newer(version: int) -> MetadataError:
    return MetadataError(
        "contract_version",
        f"policy was written by a newer g1stack (contract v{version}, this is v{CONTRACT_VERSION}); upgrade g1stack",
    )


# -- writing -------------------------------------------------------------------------------------------------------


# Each section's fields in document order, with how each is read (the _Obj accessor of that name) and written (a
# sequence as a JSON array); one table serves writing and reading, so the two cannot drift apart.
_Kind = Literal["text", "integer", "number", "optional_number", "numbers", "names", "number_or_numbers"]
_Fields = tuple[tuple[str, _Kind], ...]

_ROBOT_FIELDS: _Fields = (
    ("variant", "text"),
    ("mode_machine", "integer"),
    ("joint_names", "names"),
    ("default_pos", "numbers"),
    ("kp", "numbers"),
    ("kd", "numbers"),
    ("effort", "numbers"),
    ("lower", "numbers"),
    ("upper", "numbers"),
)
_TERM_FIELDS: _Fields = (
    ("name", "text"),
    ("size", "integer"),
    ("scale", "number_or_numbers"),
    ("clip", "optional_number"),
    ("noise", "number"),
    ("history_length", "integer"),
)
_ACTION_FIELDS: _Fields = (
    ("target_type", "text"),
    ("joint_names", "names"),
    ("scale", "numbers"),
    ("offset", "numbers"),
    ("clip", "optional_number"),
    ("kp", "numbers"),
    ("kd", "numbers"),
)
_MOTION_FIELDS: _Fields = (
    ("id", "text"),
    ("sha256", "text"),
    ("fps", "number"),
    ("num_frames", "integer"),
    ("anchor_body", "text"),
    ("source", "text"),
)
_ONNX_REFERENCE_FIELDS: _Fields = (
    ("time_step_input", "text"),
    ("joint_pos_output", "text"),
    ("joint_vel_output", "text"),
    ("body_pos_output", "text"),
    ("body_quat_output", "text"),
    ("body_names", "names"),
    ("anchor_body", "text"),
    ("num_frames", "integer"),
    ("start_step", "integer"),
    ("pairing", "text"),
    ("past_end", "text"),
    ("heading", "text"),
)
_GAIT_CLOCK_FIELDS: _Fields = (
    ("period_s", "number"),
    ("start_phase", "numbers"),
    ("stand_phase", "numbers"),
    ("stand_below", "number"),
)


def _written(value: Any, kind: _Kind) -> Any:
    if kind in ("numbers", "names") or (kind == "number_or_numbers" and isinstance(value, tuple)):
        return list(value)
    return value


def _fields_to_dict(section: Any, fields: _Fields) -> dict[str, Any]:
    """The JSON object of one section (a dataclass instance) by its field table."""
    return {name: _written(getattr(section, name), kind) for name, kind in fields}


def _robot_to_dict(r: RobotContract) -> dict[str, Any]:
    control_figures = {} if r.control_figures == "variant" else {"control_figures": r.control_figures}
    return _fields_to_dict(r, _ROBOT_FIELDS) | control_figures


def policy_spec_to_dict(spec: PolicySpec) -> dict[str, Any]:
    """The JSON document of ``spec`` as plain Python values (contract_version first; a v1 spec, read from an older
    policy, is written back as v1: without ``gait_clock``)."""
    terms = [_fields_to_dict(t, _TERM_FIELDS) for t in spec.obs.terms]
    doc = {
        "contract_version": spec.contract_version,
        "g1stack_version": spec.g1stack_version,
        "control_dt": spec.control_dt,
        "physics_dt": spec.physics_dt,
        "robot": _robot_to_dict(spec.robot),
        "obs": {"history_layout": spec.obs.history_layout, "terms": terms},
        "action": _fields_to_dict(spec.action, _ACTION_FIELDS),
        "motion": None if spec.motion is None else _fields_to_dict(spec.motion, _MOTION_FIELDS),
        "onnx_input_name": spec.onnx_input_name,
        "onnx_output_name": spec.onnx_output_name,
        "extra": spec.extra,
    }
    if spec.contract_version >= 2:
        doc["gait_clock"] = None if spec.gait_clock is None else _fields_to_dict(spec.gait_clock, _GAIT_CLOCK_FIELDS)
        reference = spec.onnx_reference
        doc["onnx_reference"] = None if reference is None else _fields_to_dict(reference, _ONNX_REFERENCE_FIELDS)
    return doc


def _check_finite(value: Any, path: str) -> None:
    if isinstance(value, float) and not math.isfinite(value):
        raise MetadataError(path, f"must be finite, got {value!r}; JSON metadata cannot hold NaN or infinity")
    if isinstance(value, dict):
        for k, v in value.items():
            _check_finite(v, _join(path, k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _check_finite(v, _join(path, i))


def policy_spec_to_json(spec: PolicySpec) -> str:
    """Compact JSON of ``spec``; floats as repr (bit-exact), ASCII only. MetadataError naming a non-finite field."""
    doc = policy_spec_to_dict(spec)
    _check_finite(doc, "")
    return json.dumps(doc, allow_nan=False, separators=(",", ":"))


def policy_spec_to_metadata(spec: PolicySpec) -> dict[str, str]:
    """ONNX ``metadata_props`` entries (key → string value) that carry ``spec``."""
    return {METADATA_KEY_VERSION: str(spec.contract_version), METADATA_KEY_SPEC: policy_spec_to_json(spec)}


# -- reading -------------------------------------------------------------------------------------------------------


def _type_name(value: Any) -> str:
    return {
        dict: "an object",
        list: "an array",
        str: "a string",
        bool: "a boolean",
        int: "an integer",
        float: "a number",
        type(None): "null",
    }.get(type(value), type(value).__name__)


def _described(value: Any) -> str:
    text = json.dumps(value) if isinstance(value, (str, int, float, bool)) else ""
    return f"{_type_name(value)} {text}" if text and len(text) <= 40 else _type_name(value)


class _Obj:
    """One JSON object being read: typed accessors that name the dotted field, and a check for unknown keys."""

    def __init__(self, value: Any, path: str) -> None:
        if not isinstance(value, dict):
            raise MetadataError(path, f"expected a JSON object, got {_described(value)}")
        self.data: dict[str, Any] = value
        self.path = path
        self._read: set[str] = set()

    def get(self, key: str, default: Any = _MISSING) -> Any:
        self._read.add(key)
        if key in self.data:
            return self.data[key]
        if default is _MISSING:
            raise MetadataError(_join(self.path, key), "missing")
        return default

    def _fail(self, key: str, want: str, value: Any) -> MetadataError:
        return MetadataError(_join(self.path, key), f"expected {want}, got {_described(value)}")

    def text(self, key: str) -> str:
        value = self.get(key)
        if not isinstance(value, str):
            raise self._fail(key, "a string", value)
        return value

    def integer(self, key: str) -> int:
        value = self.get(key)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self._fail(key, "an integer", value)
        return value

    def _number(self, value: Any, path: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise MetadataError(path, f"expected a number, got {_described(value)}")
        out = float(value)
        if not math.isfinite(out):
            raise MetadataError(path, f"must be finite, got {out!r}")
        return out

    def number(self, key: str) -> float:
        return self._number(self.get(key), _join(self.path, key))

    def optional_number(self, key: str) -> float | None:
        value = self.get(key)
        return None if value is None else self._number(value, _join(self.path, key))

    def array(self, key: str) -> list[Any]:
        value = self.get(key)
        if not isinstance(value, list):
            raise self._fail(key, "an array", value)
        return value

    def numbers(self, key: str) -> tuple[float, ...]:
        path = _join(self.path, key)
        return tuple(self._number(v, _join(path, i)) for i, v in enumerate(self.array(key)))

    def names(self, key: str) -> tuple[str, ...]:
        path = _join(self.path, key)
        values = self.array(key)
        for i, v in enumerate(values):
            if not isinstance(v, str):
                raise MetadataError(_join(path, i), f"expected a string, got {_described(v)}")
        return tuple(values)

    def number_or_numbers(self, key: str) -> float | tuple[float, ...]:
        value = self.get(key)
        return self.numbers(key) if isinstance(value, list) else self.number(key)

    def obj(self, key: str) -> _Obj:
        return _Obj(self.get(key), _join(self.path, key))

    def done(self) -> None:
        """MetadataError naming the first key that was never read (a typo or a field this version lacks)."""
        unknown = [k for k in self.data if k not in self._read]
        if unknown:
            raise MetadataError(_join(self.path, unknown[0]), f"unknown key; expected only {sorted(self._read)} here")


@contextmanager
def _building(path: str) -> Iterator[None]:
    """Turn a dataclass's SpecError into a MetadataError under ``path``."""
    try:
        yield
    except SpecError as e:
        raise MetadataError(e.under(path).field, e.message) from None


def _section(obj: _Obj, read: Callable[[_Obj], T]) -> T:
    with _building(obj.path):
        value = read(obj)
    obj.done()
    return value


def _read_fields(o: _Obj, fields: _Fields) -> dict[str, Any]:
    """One section's keyword arguments, each field read by its accessor in document order."""
    readers: dict[_Kind, Callable[[str], Any]] = {
        "text": o.text,
        "integer": o.integer,
        "number": o.number,
        "optional_number": o.optional_number,
        "numbers": o.numbers,
        "names": o.names,
        "number_or_numbers": o.number_or_numbers,
    }
    return {name: readers[kind](name) for name, kind in fields}


def _robot(o: _Obj) -> RobotContract:
    fields = _read_fields(o, _ROBOT_FIELDS)
    # control_figures is written only when not the variant's
    return RobotContract(**fields, control_figures=o.get("control_figures", "variant"))


def _term(o: _Obj) -> ObsTermSpec:
    return ObsTermSpec(**_read_fields(o, _TERM_FIELDS))


def _obs(o: _Obj) -> ObsSpec:
    layout = o.text("history_layout")
    terms = tuple(_section(_Obj(t, _join(_join(o.path, "terms"), i)), _term) for i, t in enumerate(o.array("terms")))
    return ObsSpec(terms=terms, history_layout=layout)


def _action(o: _Obj) -> ActionSpec:
    return ActionSpec(**_read_fields(o, _ACTION_FIELDS))


def _motion(o: _Obj) -> MotionRef:
    return MotionRef(**_read_fields(o, _MOTION_FIELDS))


def _onnx_reference(o: _Obj) -> OnnxReferenceSpec:
    return OnnxReferenceSpec(**_read_fields(o, _ONNX_REFERENCE_FIELDS))


def _gait_clock(o: _Obj) -> GaitClockSpec:
    return GaitClockSpec(**_read_fields(o, _GAIT_CLOCK_FIELDS))


def policy_spec_from_dict(doc: Any) -> PolicySpec:
    """The PolicySpec of a parsed JSON document; MetadataError naming the field on any problem."""
    root = _Obj(doc, "")
    # The version is read first: a newer document must say "upgrade", not fail on a key it added.
    version = root.integer("contract_version")
    if version > CONTRACT_VERSION:
        raise _newer(version)
    if version < 1:
        raise MetadataError("contract_version", f"must be >= 1, got {version}")
    robot = _section(root.obj("robot"), _robot)
    obs = _section(root.obj("obs"), _obs)
    action = _section(root.obj("action"), _action)
    motion_doc = root.get("motion")
    motion = None if motion_doc is None else _section(_Obj(motion_doc, "motion"), _motion)
    extra = root.get("extra")
    if not isinstance(extra, dict):
        raise MetadataError("extra", f"expected a JSON object, got {_described(extra)}")
    gait_clock = onnx_reference = None
    if version >= 2:  # v1 documents have no gait clock and no graph reference
        gait_doc = root.get("gait_clock")
        gait_clock = None if gait_doc is None else _section(_Obj(gait_doc, "gait_clock"), _gait_clock)
        # Absent in the first v2 documents (written before graph references existed): the same as null.
        reference_doc = root.get("onnx_reference", None)
        if reference_doc is not None:
            onnx_reference = _section(_Obj(reference_doc, "onnx_reference"), _onnx_reference)
    with _building(""):
        spec = PolicySpec(
            robot=robot,
            obs=obs,
            action=action,
            control_dt=root.number("control_dt"),
            physics_dt=root.number("physics_dt"),
            g1stack_version=root.text("g1stack_version"),
            motion=motion,
            onnx_input_name=root.text("onnx_input_name"),
            onnx_output_name=root.text("onnx_output_name"),
            extra=extra,
            gait_clock=gait_clock,
            onnx_reference=onnx_reference,
            contract_version=version,
        )
    root.done()
    return spec


def _no_duplicate_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise MetadataError("", f"duplicate key {k!r} in a JSON object of the policy metadata")
        out[k] = v
    return out


def policy_spec_from_json(text: str, *, source: str = "policy metadata") -> PolicySpec:
    """Parse PolicySpec JSON; MetadataError with line and column for malformed JSON."""
    if not isinstance(text, str):
        raise MetadataError("", f"{source} must be a JSON string, got {type(text).__name__}")
    try:
        doc = json.loads(text, object_pairs_hook=_no_duplicate_keys)
    except json.JSONDecodeError as e:
        raise MetadataError("", f"{source} is not valid JSON: {e.msg} at line {e.lineno}, column {e.colno}") from None
    return policy_spec_from_dict(doc)


def policy_spec_from_metadata(props: Mapping[str, str]) -> PolicySpec:
    """The PolicySpec carried by ONNX metadata (e.g. onnxruntime's ``get_modelmeta().custom_metadata_map``)."""
    version_text = props.get(METADATA_KEY_VERSION)
    version: int | None = None
    if version_text is not None:
        if not isinstance(version_text, str) or not version_text.strip().isdigit():
            raise MetadataError(METADATA_KEY_VERSION, f"expected a decimal integer string, got {version_text!r}")
        version = int(version_text)
        if version > CONTRACT_VERSION:
            raise _newer(version)
    text = props.get(METADATA_KEY_SPEC)
    if text is None:
        present = sorted(props)
        raise MetadataError(
            METADATA_KEY_SPEC,
            f"missing: this model carries no g1stack policy contract (metadata keys present: {present}); "
            "export it with g1stack",
        )
    spec = policy_spec_from_json(text, source=f"metadata key {METADATA_KEY_SPEC!r}")
    if version is not None and version != spec.contract_version:
        raise MetadataError(
            METADATA_KEY_VERSION,
            f"says contract v{version} but {METADATA_KEY_SPEC} says v{spec.contract_version}; the metadata was edited",
        )
    return spec

"""PolicySpec: everything deploy must know about a trained policy, as frozen, validated data.

A PolicySpec is produced by training, written into the exported ONNX model (see ``metadata.py``) and read back by
deploy, which checks it against the robot it is about to drive (see ``compat.py``). Its parts:

- ``RobotContract``: the robot figures the policy was trained against (variant, joint names and order, default pose,
  gains, limits), snapshotted from a RobotSpec.
- ``ObsSpec``: the observation terms (name, size, scale, clip, noise, history) and the history layout.
- ``ActionSpec``: how a network output becomes joint targets (joints, scale, offset, clip, target type, gains).
- ``MotionRef``: the reference motion a tracking policy follows (``None`` for policies that track none).

Observation processing order, per term and per frame (mjlab/IsaacLab order)::

    raw value (its own units) → + uniform noise (training only) → clip to ±clip → × scale → history

Every float is a Python float (float64); values given as float32 are widened exactly, so nothing is rounded.
Construction validates everything and raises SpecError (a ValueError) naming the field.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from g1stack.contract.dataclass_io import FINITE, NON_NEGATIVE, POSITIVE, check_number
from g1stack.contract.errors import SpecError
from g1stack.contract.gait_clock import GaitClockSpec
from g1stack.contract.onnx_reference import OnnxReferenceSpec
from g1stack.contract.robot_spec import RobotSpec

CONTRACT_VERSION = 2
"""Version of the contract schema this code writes and the newest it reads. v2 added ``gait_clock``; v1 documents
(no gait clock) are still read."""
CONTROL_FIGURES = ("variant", "policy")
"""Who owns a RobotContract's default pose and gains (RobotContract.control_figures)."""

HISTORY_LAYOUTS = ("term_major", "frame_major")
"""Known observation history layouts (see ObsSpec.history_layout)."""

TARGET_TYPES = ("joint_position",)
"""Known action target types (see ActionSpec.target_type)."""


# -- validation helpers (each returns the normalised value or raises SpecError naming the field) ----------------


def _str(name: str, value: object, *, allow_empty: bool = False) -> str:
    if not isinstance(value, str):
        raise SpecError(name, f"must be a string, got {type(value).__name__}")
    if not allow_empty and not value:
        raise SpecError(name, "must not be empty")
    return value


def _int(name: str, value: object, *, minimum: int | None = None) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise SpecError(name, f"must be an integer, got {type(value).__name__} {value!r}")
    value = int(value)
    if minimum is not None and value < minimum:
        raise SpecError(name, f"must be >= {minimum}, got {value}")
    return value


def _float(name: str, value: object, *, positive: bool = False, nonnegative: bool = False) -> float:
    rule = POSITIVE if positive else NON_NEGATIVE if nonnegative else FINITE
    return check_number(value, rule, name, SpecError)  # float(): exact for float32/float64/int inputs that fit


def _floats(name: str, value: object, length: int | None = None, *, nonnegative: bool = False) -> tuple[float, ...]:
    if isinstance(value, np.ndarray):
        if value.ndim != 1:
            raise SpecError(name, f"must be one-dimensional, got shape {value.shape}")
        value = value.tolist()
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
        raise SpecError(name, f"must be a sequence of numbers, got {type(value).__name__}")
    out = tuple(_float(f"{name}[{i}]", v, nonnegative=nonnegative) for i, v in enumerate(value))
    if length is not None and len(out) != length:
        raise SpecError(name, f"must have {length} values, got {len(out)}")
    return out


def _names(name: str, value: object) -> tuple[str, ...]:
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
        raise SpecError(name, f"must be a sequence of names, got {type(value).__name__}")
    out = tuple(_str(f"{name}[{i}]", v) for i, v in enumerate(value))
    if not out:
        raise SpecError(name, "must name at least one joint")
    dupes = sorted({n for n in out if out.count(n) > 1})
    if dupes:
        raise SpecError(name, f"duplicate names {dupes}")
    return out


def _optional_clip(name: str, value: object) -> float | None:
    return None if value is None else _float(name, value, positive=True)


def _json_safe(name: str, value: Any) -> Any:
    """A deep copy of ``value`` in canonical JSON form (dict/list/str/int/float/bool/None), or SpecError."""
    if value is None or isinstance(value, (str, bool)):
        return value
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return _float(name, value)
    if isinstance(value, Mapping):
        out: dict[str, Any] = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise SpecError(name, f"keys must be strings, got {type(k).__name__} {k!r}")
            out[k] = _json_safe(f"{name}.{k}", v)
        return out
    if isinstance(value, (list, tuple)):
        return [_json_safe(f"{name}[{i}]", v) for i, v in enumerate(value)]
    if isinstance(value, np.ndarray):
        return _json_safe(name, value.tolist())
    raise SpecError(name, f"must be JSON-safe (dict, list, str, int, float, bool, None), got {type(value).__name__}")


def _frozen_array(values: tuple[float, ...]) -> np.ndarray:
    out = np.array(values, dtype=np.float64)
    out.flags.writeable = False
    return out


# -- the robot section ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RobotContract:
    """The robot figures a policy was trained against, in the policy's joint order.

    Joint-indexed observation inputs (``joint_pos``, ``joint_vel``, reference joint values) are in ``joint_names``
    order. Deploy compares every figure with its RobotSpec (see ``compat.check_policy_matches``).
    """

    variant: str
    """Robot variant id, e.g. ``"g1_29dof"``."""
    mode_machine: int
    """Robot type code the firmware reports (echoed in LowCmd_)."""
    joint_names: tuple[str, ...]
    """Joint names in the policy's joint order (the order of joint-indexed observation inputs)."""
    default_pos: tuple[float, ...]
    """Default pose, rad, one per joint; ``joint_pos_rel`` is measured from it."""
    kp: tuple[float, ...]
    """Position gains of the robot spec trained against, N·m/rad."""
    kd: tuple[float, ...]
    """Velocity gains of the robot spec trained against, N·m·s/rad."""
    effort: tuple[float, ...]
    """Peak torques, N·m."""
    lower: tuple[float, ...]
    """Hard lower position limits, rad."""
    upper: tuple[float, ...]
    """Hard upper position limits, rad."""
    control_figures: str = "variant"
    """Whose ``default_pos``, ``kp`` and ``kd`` these are: ``"variant"``, the robot variant's (deploy refuses any
    other); ``"policy"`` (contract v2), the policy's own, trained with other gains than g1stack's (an imported
    unitree_rl_lab policy): deploy then checks only the variant's physical figures (effort, limits), stands the robot
    at this default pose, and the safety layer bounds the gains (kp_max, kd_max, torque cap) as for any policy."""

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "variant", _str("variant", self.variant))
        if self.control_figures not in CONTROL_FIGURES:
            raise SpecError("control_figures", f"{self.control_figures!r} is not one of {', '.join(CONTROL_FIGURES)}")
        set_(self, "mode_machine", _int("mode_machine", self.mode_machine, minimum=0))
        set_(self, "joint_names", _names("joint_names", self.joint_names))
        n = len(self.joint_names)
        for label in ("default_pos", "lower", "upper"):
            set_(self, label, _floats(label, getattr(self, label), n))
        for label in ("kp", "kd", "effort"):
            set_(self, label, _floats(label, getattr(self, label), n, nonnegative=True))
        bad = [i for i in range(n) if not self.lower[i] < self.upper[i]]
        if bad:
            i = bad[0]
            raise SpecError(
                "lower", f"joint {self.joint_names[i]!r}: lower {self.lower[i]!r} must be below upper {self.upper[i]!r}"
            )

    @classmethod
    def from_robot_spec(cls, robot: RobotSpec, joint_names: Sequence[str] | None = None) -> RobotContract:
        """Snapshot ``robot``'s figures, in its canonical order or in the given ``joint_names`` order."""
        names = tuple(robot.joint_names if joint_names is None else joint_names)
        joints = [robot.joint(n) for n in names]
        return cls(
            variant=robot.variant,
            mode_machine=robot.mode_machine,
            joint_names=names,
            default_pos=tuple(j.default_pos for j in joints),
            kp=tuple(j.kp for j in joints),
            kd=tuple(j.kd for j in joints),
            effort=tuple(j.effort for j in joints),
            lower=tuple(j.lower for j in joints),
            upper=tuple(j.upper for j in joints),
        )

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    @property
    def default_pos_array(self) -> np.ndarray:
        """Default pose as a read-only float64 array, rad. Shape: ``(num_joints,)``."""
        return _frozen_array(self.default_pos)


# -- observations --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ObsTermSpec:
    """One observation term of a policy: which term, its width and how its raw value is processed.

    Processing, per frame: ``raw → + U(−noise, noise) (training only) → clip to [−clip, clip] → × scale``.
    """

    name: str
    """Registered term name (see ``obs_terms.OBS_TERMS``), e.g. ``"base_ang_vel"``."""
    size: int
    """Values per frame (3 for ``base_ang_vel``, num_joints for ``joint_pos_rel``)."""
    scale: float | tuple[float, ...] = 1.0
    """Multiplier applied last, dimensionless: one float for all elements or one per element (``size`` values)."""
    clip: float | None = None
    """Symmetric clip half-width in the term's raw units (rad, rad/s, m, …), applied after noise; None = no clip."""
    noise: float = 0.0
    """Uniform additive noise half-width in the term's raw units, training only; 0 = no noise."""
    history_length: int = 1
    """Frames of this term in the observation, oldest → newest; 1 = the current frame only."""

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        where = f" (observation term {self.name!r})" if isinstance(self.name, str) else ""
        try:
            set_(self, "name", _str("name", self.name))
            set_(self, "size", _int("size", self.size, minimum=1))
            scale: object = self.scale  # as given: a list, an array or a string arrive here too
            if isinstance(scale, (Sequence, np.ndarray)) and not isinstance(scale, str):
                set_(self, "scale", _floats("scale", scale, self.size))
            else:
                set_(self, "scale", _float("scale", scale))
            set_(self, "clip", _optional_clip("clip", self.clip))
            set_(self, "noise", _float("noise", self.noise, nonnegative=True))
            set_(self, "history_length", _int("history_length", self.history_length, minimum=1))
        except SpecError as e:
            raise SpecError(e.field, e.message + where) from None

    @property
    def dim(self) -> int:
        """Width of this term in the observation vector: ``size · history_length``."""
        return self.size * self.history_length

    def scale_array(self) -> np.ndarray:
        """Per-element scale, float64. Shape: ``(size,)``."""
        return np.broadcast_to(np.asarray(self.scale, dtype=np.float64), (self.size,)).copy()


@dataclass(frozen=True)
class ObsSlot:
    """Where one frame of one term sits in the observation vector (see ObsSpec.layout)."""

    term: str
    """Term name."""
    term_index: int
    """Index of the term in ObsSpec.terms."""
    age: int
    """Steps before the current one: 0 = newest frame, history_length − 1 = oldest."""
    start: int
    """First column in the observation vector."""
    stop: int
    """One past the last column."""


@dataclass(frozen=True)
class ObsSpec:
    """The actor observation: its terms in order and how their histories are laid out.

    ``term_major`` (mjlab/IsaacLab, ``flatten_history_dim``): each term's frames oldest → newest, then the next
    term; terms may have different history lengths. ``frame_major`` (legged_gym style stacking): the whole frame
    (all terms, current step) repeated oldest → newest; every term must have the same history length.
    """

    terms: tuple[ObsTermSpec, ...]
    """Terms in the order they appear in a frame."""
    history_layout: str = "term_major"
    """``"term_major"`` or ``"frame_major"``; irrelevant when every history length is 1."""

    def __post_init__(self) -> None:
        given: object = self.terms  # as given: a list, or anything a document held
        if isinstance(given, (str, bytes)) or not isinstance(given, Sequence):
            raise SpecError("terms", f"must be a sequence of ObsTermSpec, got {type(given).__name__}")
        terms = tuple(given)
        if not terms:
            raise SpecError("terms", "must hold at least one term")
        for i, t in enumerate(terms):
            if not isinstance(t, ObsTermSpec):
                raise SpecError(f"terms[{i}]", f"must be an ObsTermSpec, got {type(t).__name__}")
        seen: dict[str, int] = {}
        for i, t in enumerate(terms):
            if t.name in seen:
                raise SpecError(f"terms[{i}].name", f"term {t.name!r} appears twice (also at terms[{seen[t.name]}])")
            seen[t.name] = i
        object.__setattr__(self, "terms", terms)
        if self.history_layout not in HISTORY_LAYOUTS:
            raise SpecError("history_layout", f"unknown layout {self.history_layout!r}; known: {list(HISTORY_LAYOUTS)}")
        if self.history_layout == "frame_major":
            lengths = {t.history_length for t in terms}
            if len(lengths) > 1:
                detail = ", ".join(f"{t.name}={t.history_length}" for t in terms)
                raise SpecError("history_layout", f"frame_major needs one history length for every term, got {detail}")

    @property
    def term_names(self) -> tuple[str, ...]:
        return tuple(t.name for t in self.terms)

    @property
    def frame_dim(self) -> int:
        """Width of one frame (every term once): ``Σ size``."""
        return sum(t.size for t in self.terms)

    @property
    def dim(self) -> int:
        """Width of the observation vector the network takes: ``Σ size · history_length``."""
        return sum(t.dim for t in self.terms)

    @property
    def max_history_length(self) -> int:
        return max(t.history_length for t in self.terms)

    def term(self, name: str) -> ObsTermSpec:
        for t in self.terms:
            if t.name == name:
                return t
        raise KeyError(f"observation has no term {name!r}; terms: {list(self.term_names)}")

    def layout(self) -> tuple[ObsSlot, ...]:
        """Every (term, frame) block of the observation vector, in vector order."""
        slots: list[ObsSlot] = []
        col = 0
        if self.history_layout == "term_major":
            for k, t in enumerate(self.terms):
                for age in range(t.history_length - 1, -1, -1):
                    slots.append(ObsSlot(t.name, k, age, col, col + t.size))
                    col += t.size
        else:
            for age in range(self.max_history_length - 1, -1, -1):
                for k, t in enumerate(self.terms):
                    slots.append(ObsSlot(t.name, k, age, col, col + t.size))
                    col += t.size
        return tuple(slots)

    def frame_slices(self) -> tuple[slice, ...]:
        """Columns of each term within one frame, in term order."""
        out, col = [], 0
        for t in self.terms:
            out.append(slice(col, col + t.size))
            col += t.size
        return tuple(out)


# -- actions -------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ActionSpec:
    """How the network output becomes joint targets: ``target = offset + scale · clip(action, −clip, clip)``.

    The action joints may be any subset of the robot's joints, in any order; deploy maps them by name.
    """

    joint_names: tuple[str, ...]
    """Joint of each action element, in the network's output order."""
    scale: tuple[float, ...]
    """Target units per action unit, rad per unit for ``joint_position``; one per joint."""
    offset: tuple[float, ...]
    """Target for a zero action, rad for ``joint_position`` (usually the default pose); one per joint."""
    kp: tuple[float, ...]
    """Position gains to command with the targets, N·m/rad; one per joint."""
    kd: tuple[float, ...]
    """Velocity gains to command with the targets, N·m·s/rad; one per joint."""
    clip: float | None = None
    """Symmetric clip of the raw action, in action units, applied before scaling; None = no clip."""
    target_type: str = "joint_position"
    """What the targets are: ``"joint_position"`` (rad, tracked by the joint PD loop)."""
    _scale: np.ndarray = field(init=False, repr=False, compare=False)
    _offset: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "joint_names", _names("joint_names", self.joint_names))
        n = len(self.joint_names)
        set_(self, "scale", _floats("scale", self.scale, n))
        set_(self, "offset", _floats("offset", self.offset, n))
        set_(self, "kp", _floats("kp", self.kp, n, nonnegative=True))
        set_(self, "kd", _floats("kd", self.kd, n, nonnegative=True))
        set_(self, "clip", _optional_clip("clip", self.clip))
        if self.target_type not in TARGET_TYPES:
            raise SpecError("target_type", f"unknown target type {self.target_type!r}; known: {list(TARGET_TYPES)}")
        set_(self, "_scale", _frozen_array(self.scale))
        set_(self, "_offset", _frozen_array(self.offset))

    @classmethod
    def from_robot_spec(
        cls, robot: RobotSpec, joint_names: Sequence[str] | None = None, *, clip: float | None = None
    ) -> ActionSpec:
        """Joint-position actions about the default pose with the robot's action scales and gains."""
        names = tuple(robot.joint_names if joint_names is None else joint_names)
        joints = [robot.joint(n) for n in names]
        return cls(
            joint_names=names,
            scale=tuple(j.action_scale for j in joints),
            offset=tuple(j.default_pos for j in joints),
            kp=tuple(j.kp for j in joints),
            kd=tuple(j.kd for j in joints),
            clip=clip,
        )

    @property
    def num_actions(self) -> int:
        return len(self.joint_names)

    def decode(self, actions: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Joint targets from raw network actions: ``offset + scale · clip(actions)``.

        Returns float64 unless ``out`` (any float dtype, may be ``actions`` itself) is given. NaN passes through (the
        deploy safety layer refuses it).
        Shape: ``(num_envs, num_actions)`` → ``(num_envs, num_actions)`` (any leading shape works).
        """
        actions = np.asarray(actions)
        if actions.shape[-1:] != (self.num_actions,):
            raise ValueError(f"actions have shape {actions.shape}, expected (..., {self.num_actions})")
        if out is None:
            out = np.empty(actions.shape, dtype=np.float64)
        elif out.shape != actions.shape:
            raise ValueError(f"out has shape {out.shape}, expected {actions.shape}")
        if self.clip is None:
            np.copyto(out, actions)
        else:
            np.clip(actions, -self.clip, self.clip, out=out)
        np.multiply(out, self._scale, out=out, casting="same_kind")
        np.add(out, self._offset, out=out, casting="same_kind")
        return out


# -- motion reference ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MotionRef:
    """The reference motion a tracking policy was trained on; deploy must load the same clip (same sha256)."""

    id: str
    """Motion id, e.g. the clip's file stem ``"cmu_walk_01"``: a plain file stem (no ``/`` or ``\\``, not
    starting with a dot, no control characters), never a path — deploy opens ``<motion_dir>/<id>.npz``."""
    sha256: str
    """SHA-256 of the motion file's bytes, 64 lowercase hex digits."""
    fps: float
    """Frame rate of the reference, Hz."""
    num_frames: int
    """Frames in the clip."""
    anchor_body: str = ""
    """Body whose pose anchors the tracking terms (``"torso_link"`` in BeyondMimic); "" if none."""
    source: str = ""
    """Where the motion came from (free text: dataset, retargeter, licence)."""

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "id", _motion_id(self.id))
        sha = _str("sha256", self.sha256)
        if len(sha) != 64 or any(c not in "0123456789abcdef" for c in sha):
            raise SpecError("sha256", f"must be 64 lowercase hex digits, got {sha!r}")
        set_(self, "fps", _float("fps", self.fps, positive=True))
        set_(self, "num_frames", _int("num_frames", self.num_frames, minimum=1))
        set_(self, "anchor_body", _str("anchor_body", self.anchor_body, allow_empty=True))
        set_(self, "source", _str("source", self.source, allow_empty=True))


def _motion_id(value: object) -> str:
    """A MotionRef id, refused unless it is a plain file stem (train.export's rule): a policy's metadata must not
    choose which file deploy opens (``../elsewhere/x``, ``/etc/x``, ``..``, a hidden ``.x``)."""
    text = _str("id", value)
    if (
        text.startswith(".")
        or any(c in text for c in "/\\")
        or any(ord(c) < 32 for c in text)
        or len(text.encode("utf-8", "surrogatepass")) > 200
    ):
        raise SpecError(
            "id", f"a motion id is a plain file stem such as 'walk_01' (no folders, no leading '.'), got {text!r}"
        )
    return text


# -- the whole policy ----------------------------------------------------------------------------------------------


def decimation_of(control_dt: float, physics_dt: float) -> int:
    """Physics steps per control step; SpecError unless control_dt is an integer multiple of physics_dt."""
    ratio = control_dt / physics_dt
    steps = round(ratio)
    if steps < 1 or abs(ratio - steps) > 1e-9 * steps:
        raise SpecError(
            "control_dt",
            f"control timestep must be an integer multiple of the physics timestep "
            f"(control_dt {control_dt!r} s / physics_dt {physics_dt!r} s = {ratio!r})",
        )
    return steps


@dataclass(frozen=True)
class PolicySpec:
    """Everything deploy needs to run a trained policy; written into the ONNX model's metadata."""

    robot: RobotContract
    """The robot figures the policy was trained against."""
    obs: ObsSpec
    """The actor observation (the ONNX input)."""
    action: ActionSpec
    """How the ONNX output becomes joint targets."""
    control_dt: float
    """Policy period, s (0.02 = 50 Hz)."""
    physics_dt: float
    """Simulator step the policy was trained with, s; control_dt must be an integer multiple of it."""
    g1stack_version: str
    """g1stack release that exported the policy, e.g. ``"0.1.0"``."""
    motion: MotionRef | None = None
    """Reference motion for tracking policies; None when the policy tracks none."""
    onnx_input_name: str = "obs"
    """Name of the ONNX graph input holding the observation, shape ``(batch, obs.dim)``, float32."""
    onnx_output_name: str = "actions"
    """Name of the ONNX graph output holding the raw actions, shape ``(batch, action.num_actions)``."""
    extra: dict[str, Any] = field(default_factory=dict)
    """JSON-safe free-form values (command names and ranges, run id, …); deploy never depends on them."""
    gait_clock: GaitClockSpec | None = None
    """The per-foot gait clock the ``gait_phase_*`` terms read (contract v2); None when no term reads it."""
    onnx_reference: OnnxReferenceSpec | None = None
    """A reference motion baked into the graph behind a ``time_step`` input (contract v2; BeyondMimic/mjlab tracking
    exports), instead of a motion file; None otherwise. Never set together with ``motion``."""
    contract_version: int = CONTRACT_VERSION
    """Contract schema version the spec was written with."""

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        for label, cls in (("robot", RobotContract), ("obs", ObsSpec), ("action", ActionSpec)):
            if not isinstance(getattr(self, label), cls):
                raise SpecError(label, f"must be of type {cls.__name__}, got {type(getattr(self, label)).__name__}")
        if self.motion is not None and not isinstance(self.motion, MotionRef):
            raise SpecError("motion", f"must be a MotionRef or None, got {type(self.motion).__name__}")
        if self.gait_clock is not None and not isinstance(self.gait_clock, GaitClockSpec):
            raise SpecError("gait_clock", f"must be a GaitClockSpec or None, got {type(self.gait_clock).__name__}")
        version = _int("contract_version", self.contract_version, minimum=1)
        if version > CONTRACT_VERSION:
            raise SpecError(
                "contract_version", f"contract v{version} is newer than this g1stack's (v{CONTRACT_VERSION})"
            )
        set_(self, "contract_version", version)
        set_(self, "g1stack_version", _str("g1stack_version", self.g1stack_version))
        set_(self, "control_dt", _float("control_dt", self.control_dt, positive=True))
        set_(self, "physics_dt", _float("physics_dt", self.physics_dt, positive=True))
        decimation_of(self.control_dt, self.physics_dt)
        set_(self, "onnx_input_name", _str("onnx_input_name", self.onnx_input_name))
        set_(self, "onnx_output_name", _str("onnx_output_name", self.onnx_output_name))
        if not isinstance(self.extra, Mapping):
            raise SpecError("extra", f"must be a mapping, got {type(self.extra).__name__}")
        set_(self, "extra", _json_safe("extra", self.extra))
        robot_joints = set(self.robot.joint_names)
        unknown = [n for n in self.action.joint_names if n not in robot_joints]
        if unknown:
            raise SpecError("action.joint_names", f"joints {unknown} are not in robot.joint_names")
        gait_terms = [t.name for t in self.obs.terms if t.name.startswith("gait_phase")]
        if gait_terms and self.gait_clock is None:
            raise SpecError("gait_clock", f"terms {gait_terms} read the gait clock, and none is declared")
        if self.gait_clock is not None and version < 2:
            raise SpecError("gait_clock", f"needs contract v2, this spec says v{version}")
        if self.robot.control_figures != "variant" and version < 2:
            raise SpecError("robot.control_figures", f"needs contract v2, this spec says v{version}")
        reference = self.onnx_reference
        if reference is not None:
            if not isinstance(reference, OnnxReferenceSpec):
                raise SpecError("onnx_reference", f"must be an OnnxReferenceSpec, got {type(reference).__name__}")
            if version < 2:
                raise SpecError("onnx_reference", f"needs contract v2, this spec says v{version}")
            if self.motion is not None:
                raise SpecError("onnx_reference", "a policy reads its reference from a motion file or from its graph")
            names = [self.onnx_input_name, reference.time_step_input]
            names += [self.onnx_output_name, reference.joint_pos_output, reference.joint_vel_output]
            names += [reference.body_pos_output, reference.body_quat_output]
            if len(set(names[:2])) != 2 or len(set(names[2:])) != 5:
                raise SpecError("onnx_reference", f"graph input and output names must differ, got {names}")

    @property
    def decimation(self) -> int:
        """Physics steps per policy step: ``control_dt / physics_dt``."""
        return decimation_of(self.control_dt, self.physics_dt)

    @property
    def control_hz(self) -> float:
        return 1.0 / self.control_dt

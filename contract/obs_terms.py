"""Observation terms: a small explicit registry of batched numpy functions, used by training and deploy alike.

Each term reads named fields of an ``ObsInputs`` (batched state arrays, leading dimension ``num_envs``; deploy has
``num_envs = 1``) and writes its raw value, in its own units, into an ``out`` block of shape ``(num_envs, size)``.
Noise, clip, scale and history are applied by ``ObsBuilder`` from the policy's ObsSpec, never by the terms.

Every term declares the inputs it reads, so deploy can say up front "observation term X needs base_lin_vel, which
this backend does not provide" instead of failing on the first tick.

Adding a term: write ``def _my_term(inputs, ctx, out) -> None`` (vectorised, no per-env or per-joint loops, write
into ``out``) and add an ``ObsTermDef`` to ``_BUILTIN`` below, or call ``register_term`` from your own code.

Each term also declares, next to its numpy function, its compiled form: a ``CompiledForm`` naming one of
``COMPILED_OPS`` and the inputs it reads, or ``compiled=None`` (deploy then builds that policy's observation with the
ObsBuilder). deploy/kernels/observation.py implements each op once and deploy builds its compiled observation from
these declarations; tests/deploy/test_obs_compiled.py walks the whole registry and compares every declared compiled
form with the numpy function bit for bit, so a term whose declaration no kernel implements, or that the test cannot
feed, fails it. contract itself never imports numba: a declaration is data.
"""

from __future__ import annotations

import math
import types
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from g1stack.contract.policy_spec import ObsTermSpec
from g1stack.contract.rotations import (
    projected_gravity,
    projected_gravity_floats,
    quat_apply_inverse,
    quat_apply_inverse_floats,
    quat_conjugate,
    quat_mul,
)

if TYPE_CHECKING:
    from g1stack.contract.policy_spec import PolicySpec


# -- inputs --------------------------------------------------------------------------------------------------------


@dataclass
class ObsInputs:
    """Batched robot state (and reference) the observation terms read; leave a field None if it is not available.

    Joint-indexed arrays are in the policy's joint order (``PolicySpec.robot.joint_names``), ``last_action`` in its
    action order. Quaternions are ``(w, x, y, z)``, body → world. Any float dtype; N = num_envs (1 in deploy).
    """

    joint_pos: np.ndarray | None = None
    """Joint positions, rad. Shape: (num_envs, num_joints)."""
    joint_vel: np.ndarray | None = None
    """Joint velocities, rad/s. Shape: (num_envs, num_joints)."""
    base_quat_wxyz: np.ndarray | None = None
    """Base (pelvis IMU) orientation in the world, unit quaternion (w, x, y, z). Shape: (num_envs, 4)."""
    base_ang_vel: np.ndarray | None = None
    """Base angular velocity in the base frame (gyroscope), rad/s. Shape: (num_envs, 3)."""
    base_lin_vel: np.ndarray | None = None
    """Base linear velocity in the base frame, m/s (needs a state estimator on hardware). Shape: (num_envs, 3)."""
    last_action: np.ndarray | None = None
    """Previous raw network output (before clip and scale), action units. Shape: (num_envs, num_actions)."""
    velocity_command: np.ndarray | None = None
    """Commanded (vx m/s, vy m/s, yaw rate rad/s) in the heading frame. Shape: (num_envs, 3)."""
    phase: np.ndarray | None = None
    """Gait or motion phase in [0, 1), dimensionless. Shape: (num_envs,)."""
    gait_phase: np.ndarray | None = None
    """Per-foot gait clock angle (left, right), rad in [−π, π) (contract.gait_clock). Shape: (num_envs, 2)."""
    motion_joint_pos: np.ndarray | None = None
    """Reference joint positions at the current motion frame, rad. Shape: (num_envs, num_joints)."""
    motion_joint_vel: np.ndarray | None = None
    """Reference joint velocities at the current motion frame, rad/s. Shape: (num_envs, num_joints)."""
    motion_anchor_pos_w: np.ndarray | None = None
    """Reference anchor-body position in the world, m. Shape: (num_envs, 3)."""
    motion_anchor_quat_w: np.ndarray | None = None
    """Reference anchor-body orientation in the world, (w, x, y, z). Shape: (num_envs, 4)."""
    robot_anchor_pos_w: np.ndarray | None = None
    """Robot anchor-body position in the world, m. Shape: (num_envs, 3)."""
    robot_anchor_quat_w: np.ndarray | None = None
    """Robot anchor-body orientation in the world, (w, x, y, z). Shape: (num_envs, 4)."""

    def provided(self) -> frozenset[str]:
        """Names of the fields that are set (not None)."""
        return frozenset(f.name for f in fields(self) if getattr(self, f.name) is not None)


INPUT_SHAPES: Mapping[str, tuple[str | int, ...]] = types.MappingProxyType(
    {
        # "N" = num_envs, "J" = num_joints, "A" = num_actions
        "joint_pos": ("N", "J"),
        "joint_vel": ("N", "J"),
        "base_quat_wxyz": ("N", 4),
        "base_ang_vel": ("N", 3),
        "base_lin_vel": ("N", 3),
        "last_action": ("N", "A"),
        "velocity_command": ("N", 3),
        "phase": ("N",),
        "gait_phase": ("N", 2),
        "motion_joint_pos": ("N", "J"),
        "motion_joint_vel": ("N", "J"),
        "motion_anchor_pos_w": ("N", 3),
        "motion_anchor_quat_w": ("N", 4),
        "robot_anchor_pos_w": ("N", 3),
        "robot_anchor_quat_w": ("N", 4),
    }
)
"""Expected shape of every ObsInputs field."""

MOTION_INPUTS = frozenset({"motion_joint_pos", "motion_joint_vel", "motion_anchor_pos_w", "motion_anchor_quat_w"})
"""Inputs that come from a reference motion: a term reading one needs the policy's MotionRef clip loaded."""


@dataclass(frozen=True)
class TermContext:
    """Per-policy constants the terms need (never per-env state)."""

    num_joints: int
    """Joints in the policy's joint order."""
    num_actions: int
    """Action elements."""
    default_pos: np.ndarray
    """Default pose, rad, policy joint order. Shape: (num_joints,)."""

    @classmethod
    def from_policy(cls, spec: PolicySpec) -> TermContext:
        return cls(spec.robot.num_joints, spec.action.num_actions, spec.robot.default_pos_array)

    @cached_property
    def _default_pos_row(self) -> np.ndarray:
        """default_pos as a (1, num_joints) view: subtracting it from (N, J) needs no broadcast of a 1-D operand,
        which costs a ufunc call about 0.4 µs at N = 1 (the arithmetic is the same)."""
        return self.default_pos.reshape(1, -1)

    def shape_of(self, input_name: str, num_envs: int) -> tuple[int, ...]:
        """Expected shape of ObsInputs field ``input_name`` for ``num_envs`` envs."""
        sym = {"N": num_envs, "J": self.num_joints, "A": self.num_actions}
        return tuple(sym[d] if isinstance(d, str) else d for d in INPUT_SHAPES[input_name])


def check_inputs(inputs: ObsInputs, names: tuple[str, ...], ctx: TermContext, num_envs: int, term: str) -> None:
    """ValueError unless every field in ``names`` is set with the expected shape."""
    for name in names:
        value = getattr(inputs, name)
        if value is None:
            raise ValueError(f"observation term {term!r} needs ObsInputs.{name}, which is None")
        expected = ctx.shape_of(name, num_envs)
        if value.shape != expected:
            raise ValueError(
                f"observation term {term!r}: ObsInputs.{name} has shape {value.shape}, expected {expected} "
                f"({', '.join(str(d) for d in INPUT_SHAPES[name])})"
            )


# -- term functions: raw values in their own units, written into out (num_envs, size) ------------------------------

TermFn = Callable[[ObsInputs, TermContext, np.ndarray], None]

_F64 = np.dtype(np.float64)
_QUAT_1 = (1, 4)
_VEC_1 = (1, 3)


def _single_f64_quat(q: np.ndarray) -> bool:
    """True for one float64 quaternion, shape (1, 4): the N = 1 deploy case the ``*_floats`` helpers serve."""
    return q.dtype is _F64 and q.shape == _QUAT_1


# Plain copies are written ``out[...] = value``: the same cast and broadcast as np.copyto, at a third of its call
# overhead (~0.1 against ~0.35 µs), which is most of a copy term's cost at N = 1.
#
# A term runs only after ObsBuilder checked that every input it declares is set (check_inputs), so the asserts below
# never fire: they narrow ``np.ndarray | None`` to ``np.ndarray`` for the type checker (one compare each, ~15 ns).


def _base_ang_vel(inputs: ObsInputs, ctx: TermContext, out: np.ndarray) -> None:
    out[...] = inputs.base_ang_vel


def _base_lin_vel(inputs: ObsInputs, ctx: TermContext, out: np.ndarray) -> None:
    out[...] = inputs.base_lin_vel


def _projected_gravity(inputs: ObsInputs, ctx: TermContext, out: np.ndarray) -> None:
    q = inputs.base_quat_wxyz
    assert q is not None
    if _single_f64_quat(q):
        # N = 1: the same float64 arithmetic on Python floats (bit-identical, see rotations), ~8× cheaper.
        out[0] = projected_gravity_floats(q.tolist()[0])
        return
    projected_gravity(q, out=out)


def _joint_pos_rel(inputs: ObsInputs, ctx: TermContext, out: np.ndarray) -> None:
    assert inputs.joint_pos is not None
    np.subtract(inputs.joint_pos, ctx._default_pos_row, out=out)


def _joint_vel(inputs: ObsInputs, ctx: TermContext, out: np.ndarray) -> None:
    out[...] = inputs.joint_vel


def _last_action(inputs: ObsInputs, ctx: TermContext, out: np.ndarray) -> None:
    out[...] = inputs.last_action


def _velocity_command(inputs: ObsInputs, ctx: TermContext, out: np.ndarray) -> None:
    out[...] = inputs.velocity_command


def _phase(inputs: ObsInputs, ctx: TermContext, out: np.ndarray) -> None:
    # out[:, 1] holds the angle 2πφ first, so no temporary is needed.
    assert inputs.phase is not None
    np.multiply(inputs.phase, 2.0 * math.pi, out=out[:, 1])
    np.sin(out[:, 1], out=out[:, 0])
    np.cos(out[:, 1], out=out[:, 1])


def _lin_vel_command(inputs: ObsInputs, ctx: TermContext, out: np.ndarray) -> None:
    assert inputs.velocity_command is not None
    out[...] = inputs.velocity_command[:, :2]


def _yaw_rate_command(inputs: ObsInputs, ctx: TermContext, out: np.ndarray) -> None:
    assert inputs.velocity_command is not None
    out[...] = inputs.velocity_command[:, 2:3]


def _gait_phase_sin(inputs: ObsInputs, ctx: TermContext, out: np.ndarray) -> None:
    assert inputs.gait_phase is not None
    np.sin(inputs.gait_phase, out=out)


def _gait_phase_cos(inputs: ObsInputs, ctx: TermContext, out: np.ndarray) -> None:
    assert inputs.gait_phase is not None
    np.cos(inputs.gait_phase, out=out)


def _motion_joint_pos(inputs: ObsInputs, ctx: TermContext, out: np.ndarray) -> None:
    out[...] = inputs.motion_joint_pos


def _motion_joint_vel(inputs: ObsInputs, ctx: TermContext, out: np.ndarray) -> None:
    out[...] = inputs.motion_joint_vel


def _motion_anchor_pos_b(inputs: ObsInputs, ctx: TermContext, out: np.ndarray) -> None:
    # Reference anchor position in the robot anchor frame: R_robotᵀ (p_ref − p_robot).
    ref, robot, quat = inputs.motion_anchor_pos_w, inputs.robot_anchor_pos_w, inputs.robot_anchor_quat_w
    assert ref is not None and robot is not None and quat is not None
    if _single_f64_quat(quat) and ref.dtype is _F64 and robot.dtype is _F64 and ref.shape == robot.shape == _VEC_1:
        # N = 1: the same float64 operations on Python floats (bit-identical), without np.cross's ~10 µs.
        (rx, ry, rz), (px, py, pz) = ref.tolist()[0], robot.tolist()[0]
        out[0] = quat_apply_inverse_floats(quat.tolist()[0], (rx - px, ry - py, rz - pz))
        return
    delta = np.subtract(ref, robot)
    quat_apply_inverse(quat, delta, out=out)


def motion_anchor_ori_b_floats(
    robot: Sequence[float], ref: Sequence[float]
) -> tuple[float, float, float, float, float, float]:
    """``motion_anchor_ori_b`` of one pair of quaternions of Python floats, bit-identical to the batched term.

    The same float64 operations in the same order as ``quat_mul(quat_conjugate(robot), ref)`` and the batched
    matrix columns below. Self-contained arithmetic on floats and tuples, so deploy compiles this very function
    (deploy/kernels/observation.py) instead of a copy of it.
    """
    aw, ax, ay, az = robot
    ax, ay, az = -ax, -ay, -az  # quat_conjugate
    bw, bx, by, bz = ref
    w = aw * bw - ax * bx - ay * by - az * bz  # quat_mul's expressions, in its order
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    s = 2.0 / (w * w + x * x + y * y + z * z)
    return (
        1.0 - s * (y * y + z * z),
        s * (x * y - w * z),
        s * (x * y + w * z),
        1.0 - s * (x * x + z * z),
        s * (x * z - w * y),
        s * (y * z + w * x),
    )


def _motion_anchor_ori_b(inputs: ObsInputs, ctx: TermContext, out: np.ndarray) -> None:
    # q_rel = q_robot* ⊗ q_ref; the first two columns of R(q_rel), flattened row by row as BeyondMimic/mjlab do
    # (matrix[..., :2].reshape(N, 6)): [R00, R01, R10, R11, R20, R21]. R is scaled by s = 2/|q_rel|², as mjlab's
    # matrix_from_quat does, so a quaternion that is not exactly unit (float32 IMU readings and clips: |q|² − 1 up to
    # ~1e-7) gives the rotation's matrix, not one scaled off it by that much.
    robot, ref = inputs.robot_anchor_quat_w, inputs.motion_anchor_quat_w
    assert robot is not None and ref is not None
    if _single_f64_quat(robot) and _single_f64_quat(ref):
        # N = 1: the same float64 operations in the same order on Python floats (bit-identical to the batched
        # path below); the numpy version costs ~35 µs per tick in 1-element temporaries.
        out[0] = motion_anchor_ori_b_floats(robot.tolist()[0], ref.tolist()[0])
        return
    q = quat_mul(quat_conjugate(robot), ref)
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    s = 2.0 / (w * w + x * x + y * y + z * z)
    out[:, 0] = 1.0 - s * (y * y + z * z)
    out[:, 1] = s * (x * y - w * z)
    out[:, 2] = s * (x * y + w * z)
    out[:, 3] = 1.0 - s * (x * x + z * z)
    out[:, 4] = s * (x * z - w * y)
    out[:, 5] = s * (y * z + w * x)


# -- the registry --------------------------------------------------------------------------------------------------

SIZE_RULES = ("num_joints", "num_actions")
"""Symbolic sizes a term may declare instead of a fixed int."""

COMPILED_OPS: Mapping[str, str] = types.MappingProxyType(
    {
        "copy": "the values of reads[0], element by element (an input of the term's size)",
        "minus_default": "reads[0] − TermContext.default_pos, element by element",
        "projected_gravity": "rotations.projected_gravity_floats(reads[0])",
        "motion_anchor_ori_b": "motion_anchor_ori_b_floats(reads[0], reads[1])",
        "tabulated": "the term's own numpy function of the motion phase, evaluated at load for every tick, then copied",
    }
)
"""The ops a ``CompiledForm`` may name, and what each computes; deploy/kernels/observation.py implements each one
(``OBS_OPS``). The two rotation ops compile the very ``*_floats`` functions named here; "tabulated" exists because a
compiled sin/cos is not bit-identical to numpy's."""

TABULATED_FROM = ("phase",)
"""The reads a "tabulated" op may have: inputs deploy knows for every tick at load (the motion phase k / K)."""


@dataclass(frozen=True)
class CompiledForm:
    """How deploy's compiled observation computes a term: an op of ``COMPILED_OPS`` on the inputs ``reads``."""

    op: str
    """One of ``COMPILED_OPS``."""
    reads: tuple[str, ...]
    """The ObsInputs fields the op takes, in the op's argument order (the same set as the term's ``requires``)."""


@dataclass(frozen=True)
class ObsTermDef:
    """A registered observation term: its function, size rule, the inputs it reads and its units."""

    name: str
    """Term name, as written in ObsTermSpec.name and in the policy metadata."""
    fn: TermFn
    """Writes the raw value into ``out``. Shape of out: (num_envs, size)."""
    size: int | str
    """Values per frame: a fixed int or ``"num_joints"`` / ``"num_actions"``."""
    requires: tuple[str, ...]
    """ObsInputs fields the function reads."""
    units: str
    """Units of the raw value (what noise and clip are expressed in)."""
    doc: str
    """One line: what the value is."""
    compiled: CompiledForm | None = field(kw_only=True)
    """Its compiled form for deploy (same values bit for bit), or None: always the numpy function (``fn``)."""

    def __post_init__(self) -> None:
        unknown = [r for r in self.requires if r not in INPUT_SHAPES]
        if unknown:
            raise ValueError(f"observation term {self.name!r} requires unknown inputs {unknown}")
        c = self.compiled
        if c is not None:
            if c.op not in COMPILED_OPS:
                raise ValueError(f"observation term {self.name!r}: compiled op {c.op!r} not in {list(COMPILED_OPS)}")
            if sorted(c.reads) != sorted(self.requires):
                raise ValueError(
                    f"observation term {self.name!r}: compiled form reads {list(c.reads)}, the term requires "
                    f"{list(self.requires)}"
                )
            if c.op == "tabulated" and not set(c.reads) <= set(TABULATED_FROM):
                raise ValueError(f"observation term {self.name!r}: a tabulated op reads only {list(TABULATED_FROM)}")
        if isinstance(self.size, str) and self.size not in SIZE_RULES:
            raise ValueError(f"observation term {self.name!r}: size rule {self.size!r} not in {list(SIZE_RULES)}")
        if isinstance(self.size, int) and self.size < 1:
            raise ValueError(f"observation term {self.name!r}: size must be >= 1")

    def size_for(self, num_joints: int, num_actions: int) -> int:
        """Values per frame for a policy with ``num_joints`` joints and ``num_actions`` actions."""
        if self.size == "num_joints":
            return num_joints
        if self.size == "num_actions":
            return num_actions
        return int(self.size)

    @property
    def needs_motion(self) -> bool:
        """Whether the term reads a reference motion."""
        return any(r in MOTION_INPUTS for r in self.requires)


def _copy(name: str) -> CompiledForm:
    return CompiledForm("copy", (name,))


_BUILTIN = (
    ObsTermDef(
        "base_ang_vel",
        _base_ang_vel,
        3,
        ("base_ang_vel",),
        "rad/s",
        "base angular velocity, base frame",
        compiled=_copy("base_ang_vel"),
    ),
    ObsTermDef(
        "base_lin_vel",
        _base_lin_vel,
        3,
        ("base_lin_vel",),
        "m/s",
        "base linear velocity, base frame",
        compiled=None,  # no deploy backend or estimator provides it yet
    ),
    ObsTermDef(
        "projected_gravity",
        _projected_gravity,
        3,
        ("base_quat_wxyz",),
        "unit vector",
        "gravity direction in the base frame, (0, 0, −1) upright",
        compiled=CompiledForm("projected_gravity", ("base_quat_wxyz",)),
    ),
    ObsTermDef(
        "joint_pos_rel",
        _joint_pos_rel,
        "num_joints",
        ("joint_pos",),
        "rad",
        "joint_pos − default_pos",
        compiled=CompiledForm("minus_default", ("joint_pos",)),
    ),
    ObsTermDef(
        "joint_vel", _joint_vel, "num_joints", ("joint_vel",), "rad/s", "joint velocities", compiled=_copy("joint_vel")
    ),
    ObsTermDef(
        "last_action",
        _last_action,
        "num_actions",
        ("last_action",),
        "action units",
        "previous raw action",
        compiled=_copy("last_action"),
    ),
    ObsTermDef(
        "velocity_command",
        _velocity_command,
        3,
        ("velocity_command",),
        "m/s, m/s, rad/s",
        "commanded vx, vy, yaw rate",
        compiled=_copy("velocity_command"),
    ),
    ObsTermDef(
        "phase",
        _phase,
        2,
        ("phase",),
        "dimensionless",
        "sin 2πφ, cos 2πφ",
        compiled=CompiledForm("tabulated", ("phase",)),
    ),
    ObsTermDef(
        "lin_vel_command",
        _lin_vel_command,
        2,
        ("velocity_command",),
        "m/s",
        "commanded vx, vy (heading frame)",
        compiled=None,
    ),
    ObsTermDef(
        "yaw_rate_command",
        _yaw_rate_command,
        1,
        ("velocity_command",),
        "rad/s",
        "commanded yaw rate",
        compiled=None,
    ),
    ObsTermDef(
        "gait_phase_sin",
        _gait_phase_sin,
        2,
        ("gait_phase",),
        "dimensionless",
        "sin of each foot's phase",
        compiled=None,  # the clock runs live: a compiled sin would not be numpy's bit for bit
    ),
    ObsTermDef(
        "gait_phase_cos",
        _gait_phase_cos,
        2,
        ("gait_phase",),
        "dimensionless",
        "cos of each foot's phase",
        compiled=None,
    ),
    ObsTermDef(
        "motion_joint_pos",
        _motion_joint_pos,
        "num_joints",
        ("motion_joint_pos",),
        "rad",
        "reference joint positions",
        compiled=_copy("motion_joint_pos"),
    ),
    ObsTermDef(
        "motion_joint_vel",
        _motion_joint_vel,
        "num_joints",
        ("motion_joint_vel",),
        "rad/s",
        "reference joint velocities",
        compiled=_copy("motion_joint_vel"),
    ),
    ObsTermDef(
        "motion_anchor_pos_b",
        _motion_anchor_pos_b,
        3,
        ("motion_anchor_pos_w", "robot_anchor_pos_w", "robot_anchor_quat_w"),
        "m",
        "reference anchor position in the robot anchor frame",
        compiled=None,  # deploy has no robot_anchor_pos_w
    ),
    ObsTermDef(
        "motion_anchor_ori_b",
        _motion_anchor_ori_b,
        6,
        ("motion_anchor_quat_w", "robot_anchor_quat_w"),
        "dimensionless",
        "reference anchor orientation relative to the robot anchor: R[:, :2] row by row",
        compiled=CompiledForm("motion_anchor_ori_b", ("robot_anchor_quat_w", "motion_anchor_quat_w")),
    ),
)

_REGISTRY: dict[str, ObsTermDef] = {}

OBS_TERMS: Mapping[str, ObsTermDef] = types.MappingProxyType(_REGISTRY)
"""Every registered observation term by name (read-only view; add terms with ``register_term``)."""


def register_term(term: ObsTermDef) -> None:
    """Add a term to the registry; ValueError if the name is taken (terms are never silently replaced)."""
    if term.name in _REGISTRY:
        raise ValueError(f"observation term {term.name!r} is already registered")
    _REGISTRY[term.name] = term


for _term in _BUILTIN:
    register_term(_term)


def get_term(name: str) -> ObsTermDef:
    """The registered term ``name``; KeyError listing the known terms otherwise."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown observation term {name!r}; known terms: {sorted(_REGISTRY)}") from None


def term_spec(
    name: str,
    *,
    num_joints: int,
    num_actions: int,
    scale: float | tuple[float, ...] = 1.0,
    clip: float | None = None,
    noise: float = 0.0,
    history_length: int = 1,
) -> ObsTermSpec:
    """An ObsTermSpec for registered term ``name`` with its size filled in from the registry."""
    size = get_term(name).size_for(num_joints, num_actions)
    return ObsTermSpec(name, size, scale=scale, clip=clip, noise=noise, history_length=history_length)


def compute_term(name: str, inputs: ObsInputs, ctx: TermContext) -> np.ndarray:
    """The raw value of term ``name`` in a new float64 array (for rewards, debugging and tests).

    Shape: ``(num_envs, size)``.
    """
    term = get_term(name)
    first = getattr(inputs, term.requires[0]) if term.requires else None
    num_envs = 1 if first is None else int(first.shape[0])
    check_inputs(inputs, term.requires, ctx, num_envs, name)
    out = np.empty((num_envs, term.size_for(ctx.num_joints, ctx.num_actions)), dtype=np.float64)
    term.fn(inputs, ctx, out)
    return out

"""Does a policy fit the robot, backend and deploy settings it is about to drive? Every mismatch, by field.

``collect_mismatches`` returns every ContractMismatch (for a full report); ``check_policy_matches`` raises the
first. Each optional argument left as None skips its check (e.g. ``available_inputs=None``: backend not known yet).
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import ParamSpec

import numpy as np

from g1stack.contract.errors import ContractMismatch
from g1stack.contract.obs_terms import MOTION_INPUTS, OBS_TERMS
from g1stack.contract.policy_spec import ActionSpec, ObsSpec, PolicySpec
from g1stack.contract.robot_spec import RobotSpec

_FIGURES = (
    # RobotContract field, RobotSpec attribute, unit
    ("default_pos", "default_pos", "rad"),
    ("kp", "kp", "N·m/rad"),
    ("kd", "kd", "N·m·s/rad"),
    ("effort", "effort", "N·m"),
    ("lower", "lower", "rad"),
    ("upper", "upper", "rad"),
)

POLICY_CONTROL_FIGURES = frozenset({"default_pos", "kp", "kd"})
"""The figures a policy with ``control_figures: policy`` owns: not compared with the robot variant's."""

Shape = Sequence[int | str | None]
"""An ONNX value shape as onnxruntime reports it: ints, or a str/None for a symbolic dimension."""


def _dt_text(dt: float) -> str:
    return f"{dt!r} s ({1.0 / dt:g} Hz)"


def robot_mismatches(
    policy: PolicySpec, robot: RobotSpec, *, allow_reorder: bool = False, rtol: float = 1e-6, atol: float = 1e-9
) -> list[ContractMismatch]:
    """Differences between the robot section of ``policy`` and ``robot``."""
    out: list[ContractMismatch] = []
    rc = policy.robot
    if rc.variant != robot.variant:
        out.append(
            ContractMismatch("robot.variant", f"policy was trained for {rc.variant!r}, this robot is {robot.variant!r}")
        )
    if rc.mode_machine != robot.mode_machine:
        out.append(
            ContractMismatch(
                "robot.mode_machine",
                f"policy expects mode_machine {rc.mode_machine}, this robot's variant has {robot.mode_machine}",
            )
        )
    robot_names = robot.joint_names
    on_robot = set(robot_names)
    in_policy = set(rc.joint_names)
    missing = [n for n in rc.joint_names if n not in on_robot]
    extra = [n for n in robot_names if n not in in_policy]
    if missing or extra:
        parts = [f"policy has {rc.num_joints} joints, robot {robot.variant!r} has {robot.num_joints}"]
        if missing:
            parts.append(f"not on the robot: {missing}")
        if extra:
            parts.append(f"not in the policy: {extra}")
        out.append(ContractMismatch("robot.joint_names", "; ".join(parts)))
    elif rc.joint_names != robot_names and not allow_reorder:
        i = next(k for k, (a, b) in enumerate(zip(rc.joint_names, robot_names, strict=True)) if a != b)
        out.append(
            ContractMismatch(
                "robot.joint_names",
                f"joint order differs at index {i}: policy has {rc.joint_names[i]!r}, robot has {robot_names[i]!r} "
                f"(allow_reorder=True maps them by name)",
            )
        )
    # Compare figures of the joints both know, by name.
    common = [n for n in rc.joint_names if n in on_robot]
    if common:
        pol_idx = np.array([rc.joint_names.index(n) for n in common])
        rob_idx = np.array([robot.joint_index(n) for n in common])
        for label, attr, unit in _FIGURES:
            if rc.control_figures == "policy" and label in POLICY_CONTROL_FIGURES:
                continue  # the policy's own default pose and gains (RobotContract.control_figures)
            a = np.asarray(getattr(rc, label), dtype=np.float64)[pol_idx]
            b = np.asarray(getattr(robot, attr), dtype=np.float64)[rob_idx]
            bad = np.flatnonzero(~np.isclose(a, b, rtol=rtol, atol=atol))
            if bad.size:
                k = int(bad[0])
                more = f" ({bad.size - 1} more joints differ)" if bad.size > 1 else ""
                out.append(
                    ContractMismatch(
                        f"robot.{label}",
                        f"joint {common[k]!r}: policy {float(a[k])!r} {unit}, robot {float(b[k])!r} {unit}{more}",
                    )
                )
    return out


def obs_term_mismatches(
    obs: ObsSpec, num_joints: int, num_actions: int, *, available_inputs: Iterable[str] | None = None
) -> list[ContractMismatch]:
    """Unknown terms, sizes that disagree with the registry, and inputs the backend lacks."""
    out: list[ContractMismatch] = []
    available = None if available_inputs is None else frozenset(available_inputs)
    for i, t in enumerate(obs.terms):
        term = OBS_TERMS.get(t.name)
        if term is None:
            out.append(
                ContractMismatch(
                    f"obs.terms[{i}].name", f"unknown observation term {t.name!r}; known terms: {sorted(OBS_TERMS)}"
                )
            )
            continue
        expected = term.size_for(num_joints, num_actions)
        if t.size != expected:
            out.append(
                ContractMismatch(
                    f"obs.terms[{i}].size",
                    f"term {t.name!r} has size {t.size} in the policy, but {expected} ({term.size}) "
                    f"for {num_joints} joints and {num_actions} actions",
                )
            )
        if available is not None:
            lacking = [r for r in term.requires if r not in available and r not in MOTION_INPUTS]
            if lacking:
                out.append(
                    ContractMismatch(
                        f"obs.terms[{i}]",
                        f"observation term {t.name!r} needs {', '.join(lacking)}, which this backend does not provide "
                        f"(provided: {sorted(available)})",
                    )
                )
    return out


def motion_mismatches(
    policy: PolicySpec, *, available_inputs: Iterable[str] | None = None, motion_sha256: str | None = None
) -> list[ContractMismatch]:
    """A tracking term without a MotionRef, a reference motion not loaded, or a different clip loaded."""
    out: list[ContractMismatch] = []
    tracking = [t.name for t in policy.obs.terms if t.name in OBS_TERMS and OBS_TERMS[t.name].needs_motion]
    if tracking and policy.motion is None and policy.onnx_reference is None:
        out.append(
            ContractMismatch("motion", f"observation terms {tracking} read a reference motion, but the policy has none")
        )
    if available_inputs is not None and tracking:
        available = frozenset(available_inputs)
        lacking = sorted({r for name in tracking for r in OBS_TERMS[name].requires if r in MOTION_INPUTS} - available)
        if lacking:
            what = "a reference motion" if policy.motion is None else f"reference motion {policy.motion.id!r}"
            if policy.onnx_reference is not None:
                what = "the reference motion baked into its graph"
            out.append(
                ContractMismatch(
                    "motion", f"policy needs {what} ({', '.join(lacking)}) for terms {tracking}, and none is loaded"
                )
            )
    if motion_sha256 is not None and policy.motion is not None and motion_sha256 != policy.motion.sha256:
        out.append(
            ContractMismatch(
                "motion.sha256",
                f"policy was trained on motion {policy.motion.id!r} with sha256 {policy.motion.sha256}, "
                f"the loaded motion has sha256 {motion_sha256}",
            )
        )
    return out


def layout_mismatches(
    policy: PolicySpec, *, obs: ObsSpec | None = None, action: ActionSpec | None = None, runner: str = "deploy"
) -> list[ContractMismatch]:
    """Every field where the observation or action layout ``runner`` builds differs from the policy's, by dotted
    path (``obs.terms[1].scale``, ``action.kp``); numbers equal to 1e-9 relative (1e-12 absolute)."""
    out: list[ContractMismatch] = []
    for label, ours, theirs in (("obs", obs, policy.obs), ("action", action, policy.action)):
        if ours is not None:
            _field_mismatches(label, ours, theirs, runner, "", out)
    return out


def _field_mismatches(
    path: str, ours: object, theirs: object, runner: str, what: str, out: list[ContractMismatch]
) -> None:
    """Append a ContractMismatch for each field (dotted path) where two contract values differ: dataclasses of one
    type field by field, tuples of dataclasses item by item, anything else as a whole (``what``: the term named)."""
    if dataclasses.is_dataclass(ours) and not isinstance(ours, type) and type(ours) is type(theirs):
        name = getattr(ours, "name", None)
        label = f" (term {name!r})" if isinstance(name, str) else what
        for f in dataclasses.fields(ours):
            if f.compare:
                _field_mismatches(
                    f"{path}.{f.name}", getattr(ours, f.name), getattr(theirs, f.name), runner, label, out
                )
        return
    if isinstance(ours, tuple) and ours and dataclasses.is_dataclass(ours[0]):
        if not isinstance(theirs, tuple) or len(ours) != len(theirs):
            names = [getattr(t, "name", "?") for t in ours]
            other = [getattr(t, "name", "?") for t in theirs] if isinstance(theirs, tuple) else theirs
            out.append(ContractMismatch(path, f"{runner} has {names}, the policy {other}"))
            return
        for i, (a, b) in enumerate(zip(ours, theirs, strict=True)):
            _field_mismatches(f"{path}[{i}]", a, b, runner, "", out)
        return
    if not _same(ours, theirs):
        values = f"{runner} has {_short(ours)}, the policy's contract {_short(theirs)}{what}"
        out.append(
            ContractMismatch(
                path,
                f"{values}{_first_index(ours, theirs)}: the policy was exported with another observation/action "
                "layout than this g1stack builds; re-export it or run it with the release that trained it",
            )
        )


def _same(a: object, b: object) -> bool:
    """Equal contract values: numbers to 1e-9 relative (1e-12 absolute), tuples item by item, else same type and ==."""
    numeric = (int, float, np.floating, np.integer)
    if isinstance(a, numeric) and isinstance(b, numeric) and not isinstance(a, bool) and not isinstance(b, bool):
        return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-12)
    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return type(a) is type(b) and a == b


def _short(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _first_index(a: object, b: object) -> str:
    """`` (first at index i: x vs y)`` for two tuples of one length, whose reprs ``_short`` may cut; else ``""``."""
    if not (isinstance(a, tuple) and isinstance(b, tuple) and len(a) == len(b)):
        return ""
    i = next(k for k, (x, y) in enumerate(zip(a, b, strict=True)) if not _same(x, y))
    return f" (first at index {i}: {a[i]!r} vs {b[i]!r})"


def _io_mismatches(
    kind: str,
    want_name: str,
    want_width: int,
    field: str,
    what: str,
    shapes: Mapping[str, Shape],
    fed: frozenset[str] = frozenset(),
) -> list[ContractMismatch]:
    out: list[ContractMismatch] = []
    if want_name not in shapes:
        return [ContractMismatch(f"onnx_{kind}_name", f"the ONNX graph has no {kind} {want_name!r}: {sorted(shapes)}")]
    others = sorted(n for n in shapes if n != want_name and n not in fed)
    if kind == "input" and others:
        feeds = "the observation" + (f" and {sorted(fed)}" if fed else "")
        message = f"the ONNX graph has inputs {others} besides {want_name!r}; deploy feeds only {feeds}"
        out.append(ContractMismatch("onnx_input_name", message))
    shape = tuple(shapes[want_name])
    width = shape[-1] if shape else None
    if len(shape) != 2 or (isinstance(width, int) and width != want_width):
        out.append(
            ContractMismatch(
                field,
                f"ONNX {kind} {want_name!r} has shape {list(shape)}, the contract says (batch, {want_width}) {what}",
            )
        )
    return out


def _reference_io_mismatches(
    policy: PolicySpec, inputs: Mapping[str, Shape] | None, outputs: Mapping[str, Shape] | None
) -> list[ContractMismatch]:
    """The graph interface an OnnxReferenceSpec names: the (1, 1) time-step input and the four reference outputs."""
    ref = policy.onnx_reference
    if ref is None:
        return []
    out: list[ContractMismatch] = []
    j, b = policy.robot.num_joints, len(ref.body_names)
    if inputs is not None:
        shape = inputs.get(ref.time_step_input)
        if shape is None:
            out.append(
                ContractMismatch(
                    "onnx_reference.time_step_input",
                    f"the ONNX graph has no input {ref.time_step_input!r}: {sorted(inputs)}",
                )
            )
        elif len(shape) != 2 or any(isinstance(d, int) and d != 1 for d in shape):
            out.append(
                ContractMismatch(
                    "onnx_reference.time_step_input",
                    f"ONNX input {ref.time_step_input!r} has shape {list(shape)}, deploy feeds (1, 1)",
                )
            )
    if outputs is not None:
        for field, name, tail in (
            ("joint_pos_output", ref.joint_pos_output, (j,)),
            ("joint_vel_output", ref.joint_vel_output, (j,)),
            ("body_pos_output", ref.body_pos_output, (b, 3)),
            ("body_quat_output", ref.body_quat_output, (b, 4)),
        ):
            shape = outputs.get(name)
            if shape is None:
                message = f"the ONNX graph has no output {name!r}: {sorted(outputs)}"
                out.append(ContractMismatch(f"onnx_reference.{field}", message))
                continue
            got = tuple(shape)[-len(tail) :]
            if len(shape) != len(tail) + 1 or any(
                isinstance(g, int) and g != w for g, w in zip(got, tail, strict=True)
            ):
                message = f"ONNX output {name!r} has shape {list(shape)}, the contract says {[1, *tail]}"
                out.append(ContractMismatch(f"onnx_reference.{field}", message))
    return out


def collect_mismatches(
    policy: PolicySpec,
    robot: RobotSpec,
    *,
    control_dt: float | None = None,
    physics_dt: float | None = None,
    available_inputs: Iterable[str] | None = None,
    motion_sha256: str | None = None,
    onnx_inputs: Mapping[str, Shape] | None = None,
    onnx_outputs: Mapping[str, Shape] | None = None,
    obs: ObsSpec | None = None,
    action: ActionSpec | None = None,
    runner: str = "deploy",
    allow_reorder: bool = False,
    rtol: float = 1e-6,
    atol: float = 1e-9,
) -> list[ContractMismatch]:
    """Every way ``policy`` does not fit ``robot`` and the deploy settings given; empty if it fits.

    control_dt / physics_dt: the periods deploy (or sim2sim) will run at, s.
    available_inputs: ObsInputs field names deploy can fill (backend state plus what the runtime holds, such as
        last_action and velocity_command); the reference-motion fields count only when a reference motion is loaded.
    motion_sha256: SHA-256 of the reference motion file deploy loaded.
    onnx_inputs / onnx_outputs: graph value name → shape, as onnxruntime reports them.
    obs / action: the observation and action layout the runner builds (an eval env's), compared field by field.
    runner: who runs the policy, as the messages name it (``"deploy"``, ``"the eval env"``).
    allow_reorder: accept a policy whose joint order differs from the robot's (deploy maps joints by name).
    rtol / atol: tolerance on default pose, gains, effort and limits (``|a − b| <= atol + rtol·|b|``).
    """
    available = None if available_inputs is None else frozenset(available_inputs)
    out = robot_mismatches(policy, robot, allow_reorder=allow_reorder, rtol=rtol, atol=atol)
    for label, want in (("control_dt", control_dt), ("physics_dt", physics_dt)):
        have = getattr(policy, label)
        if want is not None and not math.isclose(have, want, rel_tol=1e-9, abs_tol=0.0):
            out.append(
                ContractMismatch(label, f"policy was trained at {_dt_text(have)}, {runner} runs at {_dt_text(want)}")
            )
    out += obs_term_mismatches(
        policy.obs, policy.robot.num_joints, policy.action.num_actions, available_inputs=available
    )
    out += motion_mismatches(policy, available_inputs=available, motion_sha256=motion_sha256)
    if onnx_inputs is not None:
        fed = frozenset() if policy.onnx_reference is None else frozenset({policy.onnx_reference.time_step_input})
        out += _io_mismatches("input", policy.onnx_input_name, policy.obs.dim, "obs", "observation", onnx_inputs, fed)
    if onnx_outputs is not None:
        out += _io_mismatches(
            "output", policy.onnx_output_name, policy.action.num_actions, "action.joint_names", "actions", onnx_outputs
        )
    out += _reference_io_mismatches(policy, onnx_inputs, onnx_outputs)
    out += layout_mismatches(policy, obs=obs, action=action, runner=runner)
    return out


def raise_first(problems: Sequence[ContractMismatch]) -> None:
    """Raise the first mismatch, its message counting and naming the others (``… (and 2 more: a, b)``); nothing
    when there are none. The one way every check in g1stack reports a list of contract mismatches."""
    if not problems:
        return
    first = problems[0]
    message = first.message
    if len(problems) > 1:
        message += f" (and {len(problems) - 1} more: {', '.join(p.field for p in problems[1:])})"
    raise ContractMismatch(first.field, message)


_P = ParamSpec("_P")


def _raising_first(collect: Callable[_P, Sequence[ContractMismatch]], name: str, doc: str) -> Callable[_P, None]:
    """The check that takes ``collect``'s very arguments and raises the first mismatch it finds (``raise_first``):
    one signature for the collecting and the raising form, so the two cannot drift apart."""

    @functools.wraps(collect)
    def check(*args: _P.args, **kwargs: _P.kwargs) -> None:
        raise_first(collect(*args, **kwargs))

    check.__name__ = check.__qualname__ = name
    check.__doc__ = doc
    check.__signature__ = inspect.signature(collect).replace(return_annotation="None")  # type: ignore[attr-defined]
    return check


check_policy_matches = _raising_first(
    collect_mismatches,
    "check_policy_matches",
    "Raise the first ContractMismatch of ``collect_mismatches`` (its message names how many more there are); "
    "the same arguments.",
)

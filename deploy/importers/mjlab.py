"""mjlab and BeyondMimic ONNX exports: their CSV metadata, their observation names, and the clip baked into tracking
graphs.

What an export carries (mjlab 1.6 ``rl/exporter_utils.py`` ``get_base_metadata`` + ``attach_metadata_to_onnx``;
BeyondMimic's ``whole_body_tracking`` exporter writes the first set): string values, lists as CSV with 3 decimals —

- ``joint_names``, ``joint_stiffness``, ``joint_damping``, ``default_joint_pos``, ``action_scale`` (one number, or
  one per joint), ``command_names``, ``observation_names`` (the actor's terms in the order concatenated);
- mjlab only: ``observation_terms_scale``, ``observation_terms_clip`` (``min;max``),
  ``observation_terms_history_length`` (0 = no history), ``observation_terms_flatten_history_dim``; the
  sub-delimiter of a per-element entry is ``;``;
- tracking exports: ``anchor_body_name`` and ``body_names``, and a graph ``(obs, time_step) → (actions, joint_pos,
  joint_vel, body_pos_w, body_quat_w, body_lin_vel_w, body_ang_vel_w)`` with the whole clip as constants, indexed by
  the time step clamped to the last frame (``tasks/tracking/rl/runner.py`` ``_OnnxMotionModel``).

What neither writes, and their code applies: the policy and simulator rates (G1 tasks: 200 Hz physics, decimation 4),
the action offset (``JointPositionAction``: the default pose, ``use_default_offset``) and clip (none), the robot
variant and its limits, and — for graph references — how the deploy side feeds the time step, what happens past the
end and how the heading is aligned (BeyondMimic's motion_tracking_controller: a priming call at reset, then one step
ahead per call; the clamp holds the last frame; the start yaw of the reference and of the robot removed). These come
from the user's declared contract (configs/contracts/mjlab_g1_*.yaml, beyondmimic_g1_tracking.yaml), and a key
neither gives is refused with the evidence below.

Precision: the exporters write kp, kd, the default pose and the action scale with 3 decimals, which loses 0.7 % of the
4010 wrist motors' action scale (0.0745 → 0.075) and makes every gain differ from the robot's. Where every joint's
value is the G1's own figure rounded to 3 decimals (the mjlab/BeyondMimic G1 gains are g1stack's: kp = J·ω², kd =
2ζJω, scale 0.25·effort/kp), the importer takes the G1's full-precision figure, as training used it, and says so
(:func:`notes`); any other value is kept as written, and deploy's robot check judges it.

Observation names map to g1stack's terms by :data:`TERMS`; mjlab's ``command`` is the motion command (reference joint
positions then velocities: two g1stack terms) in a tracking task and the twist (vx, vy, yaw rate) in a velocity task,
told apart by ``command_names``. Processing order is the same on both sides (clip, then scale; history per term,
oldest first). A clip that is not symmetric about 0 has no g1stack form and is refused.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from g1stack.contract.g1_constants import g1_robot_spec
from g1stack.deploy.errors import PolicyImportError
from g1stack.deploy.importers.onnx_file import SourcePolicy

STACKS = ("mjlab", "beyondmimic")
"""The ``--from`` names this module reads (one metadata format)."""

TERMS: dict[str, tuple[str, ...]] = {
    "base_lin_vel": ("base_lin_vel",),
    "base_ang_vel": ("base_ang_vel",),
    "projected_gravity": ("projected_gravity",),
    "joint_pos": ("joint_pos_rel",),
    "joint_vel": ("joint_vel",),
    "actions": ("last_action",),
    "motion_anchor_pos_b": ("motion_anchor_pos_b",),
    "motion_anchor_ori_b": ("motion_anchor_ori_b",),
}
"""An exporter's observation name → the g1stack terms it is (``command``: see :func:`_command_terms`)."""

REFERENCE_OUTPUTS = ("joint_pos", "joint_vel", "body_pos_w", "body_quat_w")
"""The graph outputs a tracking export's reference is read from (the velocity outputs are not needed)."""

_EVIDENCE_COMMON: dict[str, str] = {
    "control_dt": "the exports carry no rate; the G1 tasks run the policy at 50 Hz (sim 0.005 s × decimation 4)",
    "physics_dt": "the exports carry no simulator step; the G1 tasks step physics at 0.005 s",
    "robot.variant": "the exports name no robot variant (mjlab's and BeyondMimic's G1 is g1stack's g1_29dof)",
    "robot.figures_from_variant": "the exports carry no effort or joint limits",
    "robot.control_figures": "the G1 tasks' gains and default pose are g1stack's g1_29dof figures (declare variant; "
    "policy if the task set its own)",
    "robot.effort": "the exports carry no effort limits",
    "robot.lower": "the exports carry no joint limits",
    "robot.upper": "the exports carry no joint limits",
    "action.offset": "JointPositionAction adds the default pose to the scaled action (use_default_offset)",
    "action.clip": "JointPositionAction clips nothing by default (declare null, or the clip your task set)",
    "gait_clock": "the tracking and velocity tasks read no gait clock (declare null)",
    "commands": "the exports carry no command ranges (declare {} for a tracking policy)",
    "reference.start_step": "the first time step deploy feeds (0: the clip's start)",
    "reference.pairing": "motion_tracking_controller primes one call at reset and feeds one step ahead (previous_call)",
    "reference.past_end": "the graph clamps the time step to the last frame (hold_last)",
    "reference.heading": "motion_tracking_controller removes the reference's start yaw and the robot's "
    "(align_start_yaw)",
    "reference.num_frames": "no (frames, joints) constant found in the graph to count the clip's frames",
    "reference": "a policy without a time_step input carries no clip (declare null)",
}
EVIDENCE: dict[str, str] = {
    **_EVIDENCE_COMMON,
    "observation": "BeyondMimic's exports name the actor terms (observation_names) but not their scales, clips or "
    "history (its tracking task sets none: scale 1.0, clip null, history 1); declare them in that order",
}
"""What to tell the user for each key an export cannot give."""


def _csv(meta: dict[str, str], key: str) -> list[str]:
    text = meta[key].strip()
    return [] if not text else [item.strip() for item in text.split(",")]


def _float(text: str, key: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise PolicyImportError(f"metadata {key!r}: {text!r} is not a number") from None


def _floats(meta: dict[str, str], key: str, count: int | None = None) -> list[float]:
    values = [_float(v, key) for v in _csv(meta, key)]
    if count is not None and len(values) != count:
        raise PolicyImportError(f"metadata {key!r}: {len(values)} values for {count} joints")
    if not all(math.isfinite(v) for v in values):
        raise PolicyImportError(f"metadata {key!r}: holds a non-finite value")
    return values


def _entries(meta: dict[str, str], key: str, count: int) -> list[list[float]]:
    """A per-term list whose entries are a number or ``a;b;…`` (mjlab's sub-delimiter)."""
    items = _csv(meta, key)
    if len(items) != count:
        raise PolicyImportError(f"metadata {key!r}: {len(items)} entries for {count} observation terms")
    return [[_float(v, key) for v in item.split(";")] for item in items]


def _command_terms(meta: dict[str, str]) -> tuple[str, ...]:
    commands = _csv(meta, "command_names") if "command_names" in meta else []
    if "motion" in commands:
        return ("motion_joint_pos", "motion_joint_vel")
    if "twist" in commands or "base_velocity" in commands:
        return ("velocity_command",)
    raise PolicyImportError(
        f"observation 'command': command_names {commands} name neither a motion nor a twist command, so the width and "
        "meaning of the command term are unknown; declare the observation in a contract (--from yaml)"
    )


def _terms(meta: dict[str, str], names: list[str], joints: int) -> list[dict[str, Any]]:
    """The full observation of an mjlab export (per-term scale, clip and history are in its metadata)."""
    n = len(names)
    scales = _entries(meta, "observation_terms_scale", n)
    clips = _entries(meta, "observation_terms_clip", n)
    history = _entries(meta, "observation_terms_history_length", n)
    if "observation_terms_flatten_history_dim" in meta:
        flat = _csv(meta, "observation_terms_flatten_history_dim")
        unflat = [name for name, f in zip(names, flat, strict=False) if f.lower() != "true"]
        if unflat:
            raise PolicyImportError(f"observation terms {unflat} keep their history unflattened; deploy feeds flat")
    out: list[dict[str, Any]] = []
    for name, scale, clip, hist in zip(names, scales, clips, history, strict=True):
        terms = _command_terms(meta) if name == "command" else TERMS.get(name)
        if terms is None:
            raise PolicyImportError(
                f"observation {name!r}: no g1stack term computes it (known: command, {', '.join(sorted(TERMS))}); "
                "a policy reading it cannot run through deploy"
            )
        length = max(1, int(hist[0]))  # mjlab: 0 = no history, the current frame only
        if len(clip) != 2:
            raise PolicyImportError(f"metadata 'observation_terms_clip' of {name!r}: expected min;max, got {clip}")
        lo, hi = clip
        if math.isinf(lo) and math.isinf(hi) and lo < 0 < hi:
            bound = None
        elif lo == -hi and hi > 0:
            bound = hi
        else:
            raise PolicyImportError(
                f"observation {name!r}: clip [{lo}, {hi}] is not symmetric about 0 (g1stack clips ±c)"
            )
        if len(terms) > 1 and length > 1:
            raise PolicyImportError(f"observation {name!r}: a history of {length} frames of the motion command")
        if len(terms) == 1:
            out.append(_term(terms[0], name, scale, bound, length))
            continue
        # The motion command: joint positions then velocities, one scale per element or one for both.
        for i, term in enumerate(terms):
            part = scale if len(scale) == 1 else scale[i * joints : (i + 1) * joints]
            if len(part) not in (1, joints):
                raise PolicyImportError(f"observation {name!r}: {len(scale)} scales for {2 * joints} values")
            out.append(_term(term, name, part, bound, 1))
    return out


def _term(name: str, source_name: str, scale: list[float], clip: float | None, history: int) -> dict[str, Any]:
    return {
        "name": name,
        "source_name": source_name,
        "scale": scale[0] if len(scale) == 1 else scale,
        "clip": clip,
        "history_length": history,
    }


def _clip_frames(source: SourcePolicy, joints: int) -> int | None:
    """Frames of the clip baked into the graph: the first dimension of its (T, joints) constants, if one T."""
    frames = {
        int(init.dims[0])
        for init in source.model.graph.initializer
        if len(init.dims) == 2 and init.dims[1] == joints and init.dims[0] > 1
    }
    return frames.pop() if len(frames) == 1 else None


ROUNDED_FIGURES = {
    "joint_stiffness": "kp",
    "joint_damping": "kd",
    "default_joint_pos": "default_pos",
    "action_scale": "action_scale",
}
"""Metadata key → the G1 RobotSpec figure whose 3-decimal rounding it may be."""


def _full_precision(meta: dict[str, str], key: str, names: list[str]) -> list[float] | None:
    """The G1's figures for ``names`` when the metadata's ``key`` is exactly them rounded to 3 decimals, else None."""
    g1 = g1_robot_spec("g1_29dof")
    if any(n not in g1.joint_names for n in names):
        return None
    figure = ROUNDED_FIGURES[key]
    full = [float(getattr(g1.joint(n), figure)) for n in names]
    written = _floats(meta, key)
    if len(written) == 1 and key == "action_scale":
        written = written * len(names)
    if len(written) != len(names) or any(round(f, 3) != w for f, w in zip(full, written, strict=True)):
        return None
    return full if any(f != w for f, w in zip(full, written, strict=True)) else None


def notes(source: SourcePolicy) -> list[str]:
    """What the importer did beyond copying: the figures it took at the G1's full precision."""
    meta = source.metadata
    if "joint_names" not in meta:
        return []
    names = _csv(meta, "joint_names")
    return [
        f"{key}: the file's 3-decimal values are the G1's {ROUNDED_FIGURES[key]} rounded; imported at full precision"
        for key in ROUNDED_FIGURES
        if key in meta and _full_precision(meta, key, names) is not None
    ]


def infer(source: SourcePolicy, sidecar: Path | None = None, *, stack: str = "mjlab") -> dict[str, Any]:
    """The part of a declared contract the file states (a nested mapping of the keys it gives)."""
    if sidecar is not None:
        raise PolicyImportError(f"--stack-config {sidecar}: {stack} keeps its conventions in the ONNX; none is read")
    meta = source.metadata
    needed = ("joint_names", "joint_stiffness", "joint_damping", "default_joint_pos", "action_scale")
    missing = [k for k in needed if k not in meta]
    if missing:
        raise PolicyImportError(
            f"{source.path.name}: no {missing} metadata, so not an mjlab/BeyondMimic export (metadata keys: "
            f"{sorted(meta)}); BeyondMimic writes its metadata only when it logs to W&B"
        )
    names = _csv(meta, "joint_names")
    j = len(names)
    scale = _floats(meta, "action_scale")
    if len(scale) not in (1, j):
        raise PolicyImportError(f"metadata 'action_scale': {len(scale)} values for {j} joints")

    def figure(key: str) -> list[float]:
        full = _full_precision(meta, key, names)
        return full if full is not None else _floats(meta, key, j)

    full_scale = _full_precision(meta, "action_scale", names)
    inferred: dict[str, Any] = {
        "source": stack,
        "motion": None,  # mjlab's and BeyondMimic's policies read no g1stack motion file (a clip is in the graph)
        "robot": {
            "joint_names": names,
            "default_pos": figure("default_joint_pos"),
            "kp": figure("joint_stiffness"),
            "kd": figure("joint_damping"),
        },
        "action": {"joint_names": names, "scale": full_scale or (scale[0] if len(scale) == 1 else scale)},
    }
    obs_names = _csv(meta, "observation_names") if "observation_names" in meta else []
    if obs_names and "observation_terms_scale" in meta:
        inferred["observation"] = {"history_layout": "term_major", "terms": _terms(meta, obs_names, j)}
    inputs, outputs = set(source.inputs), list(source.outputs)
    if "time_step" in inputs:
        lacking = [o for o in REFERENCE_OUTPUTS if o not in outputs]
        if lacking or "anchor_body_name" not in meta or "body_names" not in meta:
            raise PolicyImportError(
                f"{source.path.name}: a time_step input, but not a tracking export's interface (outputs "
                f"{outputs}, needs {list(REFERENCE_OUTPUTS)}; metadata anchor_body_name and body_names)"
            )
        policy_inputs = sorted(inputs - {"time_step"})
        reference: dict[str, Any] = {
            "time_step_input": "time_step",
            "outputs": {name: name for name in REFERENCE_OUTPUTS},
            "body_names": _csv(meta, "body_names"),
            "anchor_body": meta["anchor_body_name"].strip(),
        }
        frames = _clip_frames(source, j)
        if frames is not None:
            reference["num_frames"] = frames
        inferred["reference"] = reference
        if len(policy_inputs) == 1 and "actions" in outputs:
            inferred["onnx"] = {"input": policy_inputs[0], "output": "actions"}
    else:
        inferred["reference"] = None
        if len(inputs) == 1 and len(outputs) == 1:
            inferred["onnx"] = {"input": next(iter(inputs)), "output": outputs[0]}
    return inferred


def check(declared: Any, source: SourcePolicy) -> None:
    """The declared observation must be the export's ``observation_names``, in that order (by ``source_name``)."""
    meta = source.metadata
    if "observation_names" not in meta:
        return
    names = _csv(meta, "observation_names")
    declared_names = [t.source_name for t in declared.observation.terms]
    collapsed = [n for i, n in enumerate(declared_names) if i == 0 or n != declared_names[i - 1] or n != "command"]
    if collapsed != names:
        raise PolicyImportError(
            f"observation.terms: the export concatenates {names} (observation_names); the contract lists "
            f"{collapsed} (by source_name)"
        )

"""holosoma's ONNX exports: what their metadata states, and the conventions its inference code applies.

What an export carries (``holosoma`` ``utils/inference_helpers.py``, read from the files in
``holosoma-inference`` 0.1.3): JSON values ``dof_names``, ``kp``, ``kd``, ``command_ranges`` and, on some exports,
``action_scale``. What it does not carry, and holosoma_inference applies in code (``policies/base.py``,
``policies/locomotion.py``, ``config/config_values/``):

- the observation terms, their scales and history — per task config (e.g. ``loco_g1_29dof``);
- their order: each group's terms are concatenated **sorted by name** (``obs_terms_sorted``);
- the default pose (``default_dof_angles`` of the robot config) and the action rule
  ``q* = default + policy_action_scale · clip(a, ±100)``;
- the policy rate (``rl_rate``, 50 Hz) and the gait clock (``gait_period``, phases (0, π), π while standing).

So :func:`infer` fills the first list from the file and leaves the rest to the user's declared contract; a key
neither gives is refused with the evidence below. :func:`check` then enforces the sorted order, the one convention
holosoma never writes down anywhere a deploy stack could read it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from g1stack.deploy.errors import PolicyImportError
from g1stack.deploy.importers.onnx_file import SourcePolicy

STACK = "holosoma"

EVIDENCE: dict[str, str] = {
    "control_dt": "holosoma exports carry no rate; its tasks run at rl_rate 50 (0.02 s)",
    "physics_dt": "holosoma exports carry no simulator step; its G1 configs train at 200 Hz (0.005 s)",
    "robot.variant": "holosoma exports name no robot variant (its G1 29-DoF config is g1stack's g1_29dof)",
    "robot.figures_from_variant": "holosoma exports carry no effort or joint limits",
    "robot.control_figures": "holosoma's G1 gains and default pose are g1stack's g1_29dof figures (declare variant; "
    "policy if you trained with your own)",
    "robot.default_pos": "holosoma exports carry no default pose (robot config default_dof_angles)",
    "robot.effort": "holosoma exports carry no effort limits",
    "robot.lower": "holosoma exports carry no joint limits",
    "robot.upper": "holosoma exports carry no joint limits",
    "action.scale": "this export has no action_scale (holosoma's locomotion task uses policy_action_scale 0.25, "
    "its whole-body tracking task effort/kp per joint)",
    "action.offset": "holosoma adds the default pose to the scaled action (q* = default + scale·a)",
    "action.clip": "holosoma clips raw actions to ±100 before scaling (rl_inference)",
    "observation": "holosoma exports carry no observation layout: it is the task's ObservationConfig "
    "(loco_g1_29dof: 9 terms, 100 values), concatenated sorted by term name",
    "gait_clock": "holosoma's locomotion policies read sin/cos of a per-foot phase (gait_period 1.0 s, start (0, π), "
    "π while standing); declare null for a policy without phase terms",
}
"""What to tell the user for each key an export cannot give."""


def _json(metadata: dict[str, str], key: str) -> Any:
    try:
        return json.loads(metadata[key])
    except json.JSONDecodeError as exc:
        raise PolicyImportError(f"metadata {key!r}: not JSON ({exc}); is this a holosoma export?") from None


def infer(source: SourcePolicy, sidecar: Path | None = None) -> dict[str, Any]:
    """The part of a declared contract the file states (a nested mapping of the keys it gives)."""
    if sidecar is not None:
        raise PolicyImportError(f"--stack-config {sidecar}: holosoma keeps its conventions in the ONNX; none is read")
    meta = source.metadata
    if "dof_names" not in meta:
        raise PolicyImportError(
            f"{source.path}: no 'dof_names' metadata, so not a holosoma export (metadata keys: {sorted(meta)})"
        )
    names = _json(meta, "dof_names")
    inferred: dict[str, Any] = {
        "source": STACK,
        "robot": {"joint_names": names},
        "action": {"joint_names": names},
    }
    for key in ("kp", "kd"):
        if key in meta:
            inferred["robot"][key] = _json(meta, key)
    if "action_scale" in meta:
        inferred["action"]["scale"] = _json(meta, "action_scale")
    if "command_ranges" in meta:
        inferred["commands"] = _json(meta, "command_ranges")
    if len(source.inputs) == 1 and len(source.outputs) == 1:
        inferred["onnx"] = {"input": next(iter(source.inputs)), "output": next(iter(source.outputs))}
        inferred["reference"] = None  # one input: no clip baked into the graph
        inferred["motion"] = None  # holosoma's policies read no g1stack motion file
    elif "time_step" in source.inputs:
        raise PolicyImportError(
            f"{source.path.name}: a holosoma motion-tracking export (a time_step input, outputs "
            f"{sorted(source.outputs)}) returns only the anchor's reference pose, as (x, y, z, w); g1stack reads "
            "graph references with every tracked body (BeyondMimic/mjlab exports), so this one cannot be imported yet"
        )
    return inferred


def check(declared: Any, source: SourcePolicy) -> None:
    """holosoma concatenates a group's terms sorted by name: refuse a declared order that is not (by source_name)."""
    names = [t.source_name for t in declared.observation.terms]
    if names != sorted(names):
        raise PolicyImportError(
            f"observation.terms: holosoma concatenates terms sorted by name, so the network reads {sorted(names)}; "
            f"the contract lists {names}"
        )

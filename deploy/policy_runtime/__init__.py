"""PolicyRuntime: an exported ONNX policy, checked against the robot and run one tick at a time without allocating.

Loading (``PolicyRuntime.load``) refuses to arm on anything that does not fit, before a single command is built:

1. the file: missing, empty, truncated, corrupt or not ONNX → ``PolicyLoadError``;
2. the contract: no g1stack PolicySpec in the metadata, or unreadable metadata → ``PolicyLoadError``;
3. the fit (every problem collected, the first raised with a count of the others) → ``ContractMismatch`` naming
   the field: robot variant, joints and figures, control dt, ONNX input/output names, shapes and types, the backend's
   joints, observation inputs the daemon cannot produce, and the reference motion (missing, other sha256, other
   fps, frame count or joints).

Then the session is warmed up with dummy runs, so the first real tick does not pay onnxruntime's lazy initialisation.
See docs/deploy/policy_runtime.md. One module per responsibility:

==================  ================================================================================================
module              what it holds
==================  ================================================================================================
``runtime``         ``PolicyRuntime`` (load, reset, step) and ``StageTimings``
``session``         onnxruntime: the session opened and checked, the PolicySpec read, io_binding, ``read_policy_spec``
``fit``             which observation inputs this backend can feed, and the backend's joints, as ContractMismatches
``motion_table``    the reference clip file (``load_motion``) and its per-tick table, heading alignment
``graph_reference`` the reference a BeyondMimic/mjlab graph carries in its outputs
``layout``          the float64 inputs buffer and the motion row, by name (``input_layout``, ``tabulated_columns``)
``fast_obs``        the compiled observation's program, built from the terms' compiled forms
``files``           capped single reads and SHA-256 of policy and motion files
``measure``         the tick benchmark (``measure_tick``)
==================  ================================================================================================
"""

from __future__ import annotations

from g1stack.deploy.policy_runtime.files import read_capped, sha256_file
from g1stack.deploy.policy_runtime.fit import (
    CLOCK_INPUTS,
    IMU_INPUTS,
    PELVIS_BODIES,
    RUNTIME_INPUTS,
    STATE_INPUTS,
    TORSO_BODIES,
    WAIST_JOINTS,
    anchor_body_of,
)
from g1stack.deploy.policy_runtime.graph_reference import graph_reference, time_step_dtype
from g1stack.deploy.policy_runtime.layout import input_layout, tabulated_columns
from g1stack.deploy.policy_runtime.measure import measure_tick
from g1stack.deploy.policy_runtime.motion_table import MAX_MOTION_BYTES, MotionReference, load_motion, tabulate
from g1stack.deploy.policy_runtime.runtime import DEFAULT_WARMUP_RUNS, PolicyRuntime, StageTimings
from g1stack.deploy.policy_runtime.session import MAX_POLICY_BYTES, read_policy_spec

__all__ = [
    "CLOCK_INPUTS",
    "DEFAULT_WARMUP_RUNS",
    "IMU_INPUTS",
    "MAX_MOTION_BYTES",
    "MAX_POLICY_BYTES",
    "PELVIS_BODIES",
    "RUNTIME_INPUTS",
    "STATE_INPUTS",
    "TORSO_BODIES",
    "WAIST_JOINTS",
    "MotionReference",
    "PolicyRuntime",
    "StageTimings",
    "anchor_body_of",
    "graph_reference",
    "input_layout",
    "load_motion",
    "measure_tick",
    "read_capped",
    "read_policy_spec",
    "sha256_file",
    "tabulate",
    "tabulated_columns",
    "time_step_dtype",
]

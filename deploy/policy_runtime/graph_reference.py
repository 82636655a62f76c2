"""The reference clip a BeyondMimic/mjlab graph carries inside the ONNX (``OnnxReferenceSpec``), read from its outputs.

The graph returns its reference for a time step fed as an input; this reads every step once, at load, into a
``MotionReference`` as if the clip were a file, so a tick copies one row and the time step each tick feeds keeps the
graph's own outputs equal to the row the next observation reads.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import numpy.typing as npt
import onnxruntime as ort

from g1stack.contract.errors import ContractMismatch
from g1stack.contract.policy_spec import MotionRef, PolicySpec
from g1stack.deploy.policy_runtime.motion_table import MotionReference

_TIME_STEP_DTYPES: dict[str, type[np.generic]] = {
    "tensor(float)": np.float32,
    "tensor(double)": np.float64,
    "tensor(int64)": np.int64,
}
"""Graph input types a time step can be fed as, and the numpy dtype fed."""


def time_step_dtype(session: ort.InferenceSession, name: str) -> type[np.generic] | None:
    """The numpy dtype to feed graph input ``name`` a time step as; None for a type a time step cannot be."""
    for value in session.get_inputs():
        if value.name == name:
            return _TIME_STEP_DTYPES.get(value.type)
    return None


def graph_reference(session: ort.InferenceSession, spec: PolicySpec, path: Path, sha256: str) -> MotionReference:
    """The reference clip an ``OnnxReferenceSpec`` policy carries in its graph, read from the graph's outputs.

    One call per time step from ``start_step`` to the last frame (a zero observation: the reference outputs depend
    on the time step only), so a tick copies one row, as for a clip file; the time step each tick feeds keeps the
    graph's own outputs equal to the row the next observation reads (tests/deploy/test_graph_reference.py). Raises
    ContractMismatch ``onnx_reference.*`` for a graph whose outputs do not fit: non-finite values, non-unit
    quaternions, or a clip longer than ``num_frames`` (step ``num_frames`` returns another frame than the last).
    """
    ref = spec.onnx_reference
    assert ref is not None
    dtype = time_step_dtype(session, ref.time_step_input)
    if dtype is None:
        raise ContractMismatch(
            "onnx_reference.time_step_input",
            f"ONNX input {ref.time_step_input!r} must be float, double or int64 (one time step, shape (1, 1))",
        )
    names = [ref.joint_pos_output, ref.joint_vel_output, ref.body_pos_output, ref.body_quat_output]
    feed: dict[str, npt.NDArray[np.generic]] = {spec.onnx_input_name: np.zeros((1, spec.obs.dim), dtype=np.float32)}
    anchor = ref.anchor_index

    def frame(step: int) -> list[npt.NDArray[np.float64]]:
        feed[ref.time_step_input] = np.full((1, 1), step, dtype=dtype)
        try:
            outputs = session.run(names, feed)
        except Exception as exc:  # onnxruntime's own exception types
            raise ContractMismatch(
                "onnx_reference", f"the graph fails to return its reference at time step {step} ({exc})"
            ) from None
        return [np.asarray(o, dtype=np.float64).reshape(-1) for o in outputs]

    steps = range(ref.start_step, ref.num_frames)
    j = spec.robot.num_joints
    joint_pos, joint_vel = np.empty((len(steps), j)), np.empty((len(steps), j))
    anchor_pos, anchor_quat = np.empty((len(steps), 3)), np.empty((len(steps), 4))
    for row, step in enumerate(steps):
        q, dq, pos, quat = frame(step)
        joint_pos[row], joint_vel[row] = q, dq
        # the body outputs flattened, (B·3,) and (B·4,): the anchor body's slice of each
        anchor_pos[row], anchor_quat[row] = pos[3 * anchor : 3 * anchor + 3], quat[4 * anchor : 4 * anchor + 4]
    past = frame(ref.num_frames)
    last = [joint_pos[-1], joint_vel[-1]]
    if not all(np.array_equal(a, b) for a, b in zip(past[:2], last, strict=True)):
        raise ContractMismatch(
            "onnx_reference.num_frames",
            f"time step {ref.num_frames} returns another frame than step {ref.num_frames - 1}: the graph's clip is "
            f"longer than the {ref.num_frames} frames declared",
        )
    for label, values in (("joint_pos_output", joint_pos), ("joint_vel_output", joint_vel)):
        if not np.all(np.isfinite(values)):
            raise ContractMismatch(f"onnx_reference.{label}", "the graph's reference holds NaN or infinity")
    if not (np.all(np.isfinite(anchor_pos)) and np.all(np.isfinite(anchor_quat))):
        raise ContractMismatch("onnx_reference.body_pos_output", "the anchor's reference pose holds NaN or infinity")
    norms = np.linalg.norm(anchor_quat, axis=1)
    if np.any(np.abs(norms - 1.0) > 1e-3):
        raise ContractMismatch(
            "onnx_reference.body_quat_output",
            f"the anchor's reference orientation is not a unit (w, x, y, z) quaternion (norms {norms.min():g}…)",
        )
    for a in (joint_pos, joint_vel, anchor_pos, anchor_quat):
        a.flags.writeable = False
    stand_in = MotionRef(
        id="onnx_reference",
        sha256=sha256,
        fps=1.0 / spec.control_dt,
        num_frames=len(steps),
        anchor_body=ref.anchor_body,
        source=f"baked into {path.name}",
    )
    return MotionReference(
        ref=stand_in,
        path=path,
        sha256=sha256,
        control_dt=spec.control_dt,
        joint_pos=joint_pos,
        joint_vel=joint_vel,
        anchor_pos_w=anchor_pos,
        anchor_quat_w=anchor_quat,
    )

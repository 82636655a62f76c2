"""What the discriminators see: AMP's observation map Φ(s) and ADD's differential vector Δ = φ(ŝ) ⊖ φ(s).

Pure numpy, batched over N states, from :class:`~g1stack.train.env.rewards.TrackingState` (the robot's, built
from the simulator, or the reference's, from the clip table). Every root quantity is read from the root BODY's
row of the tracked-body arrays (``root_body``): on the robot those come from the same MuJoCo sensors as the
end-effector positions, so Φ never mixes a qpos-based root with sensor-based bodies one substep apart.

The character's local frame (the notes, AMP and ADD) is the root's HEADING frame: origin at the root, x along the
root's facing direction projected on the ground, z up (world). ``heading_frame`` gives its (cos ψ, sin ψ).
"""

from __future__ import annotations

import numpy as np

from g1stack.contract.motion import quat_log
from g1stack.contract.rotations import quat_conjugate, quat_mul
from g1stack.train.env.rewards import TrackingState

# ---------------------------------------------------------------------------------------------------------------------
# The heading frame
# ---------------------------------------------------------------------------------------------------------------------


def heading_frame(quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(cos ψ, sin ψ) of the heading ψ of body→world quaternions (w, x, y, z). Shapes: (N, 4) → (N,), (N,).

    ψ is the yaw of the body's x-axis projected on the ground: that axis is R·e_x = (1 − 2(y² + z²), 2(wz + xy),
    …); normalising its ground components gives cos ψ and sin ψ without an atan2. A body x-axis pointing straight
    up or down (no heading) gives ψ = 0.
    """
    w, x, y, z = quat[:, 0], quat[:, 1], quat[:, 2], quat[:, 3]
    fx = 1.0 - 2.0 * (y * y + z * z)
    fy = 2.0 * (w * z + x * y)
    norm = np.hypot(fx, fy)
    flat = norm < 1e-9
    safe = np.where(flat, 1.0, norm)
    return np.where(flat, 1.0, fx / safe), np.where(flat, 0.0, fy / safe)


def to_heading(cos: np.ndarray, sin: np.ndarray, v: np.ndarray) -> np.ndarray:
    """World vectors expressed in the heading frame: R_z(−ψ)·v. Shapes: (N,), (N,), (N, ..., 3) → (N, ..., 3)."""
    shape = (-1,) + (1,) * (v.ndim - 2)
    c, s = cos.reshape(shape), sin.reshape(shape)
    out = np.empty(v.shape)
    out[..., 0] = c * v[..., 0] + s * v[..., 1]
    out[..., 1] = c * v[..., 1] - s * v[..., 0]
    out[..., 2] = v[..., 2]
    return out


def rotation_difference(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a ⊖ b: the rotation vector of a ⊗ b*, rad (axis · angle, world frame, angle in [0, π]; zero iff a = ±b).

    Shape: (..., 4), (..., 4) → (..., 3).
    """
    return quat_log(quat_mul(a, quat_conjugate(b)))


# ---------------------------------------------------------------------------------------------------------------------
# AMP: Φ(s)
# ---------------------------------------------------------------------------------------------------------------------


def amp_feature_dim(num_joints: int, num_end_effectors: int, *, velocities: bool = True) -> int:
    """Length of Φ(s): J + 3E, plus 3 + 3 + J with velocities."""
    return num_joints + 3 * num_end_effectors + (6 + num_joints if velocities else 0)


def amp_features(
    state: TrackingState, root_body: int, end_effectors: np.ndarray, *, velocities: bool = True
) -> np.ndarray:
    """The notes' AMP observation map Φ(s), batched. Shape: TrackingState of N → (N, amp_feature_dim) float64.

    Layout (local = the root's heading frame):

    ========================  =====  ==========================================================================
    joint_pos                  J     hinge angles, rad: the "local rotation of each joint" of a 1-DoF joint
    end-effector positions     3E    p_e − p_root in the local frame, m (E = ``end_effectors``)
    root linear velocity       3     local frame, m/s                                  (with ``velocities``)
    root angular velocity      3     local frame, rad/s                                (with ``velocities``)
    joint_vel                  J     rad/s                                             (with ``velocities``)
    ========================  =====  ==========================================================================

    ``velocities=False`` is the notes' ablation that removes the velocity information.
    """
    root_pos = state.body_pos[:, root_body]
    cos, sin = heading_frame(state.body_quat[:, root_body])
    ee = to_heading(cos, sin, state.body_pos[:, end_effectors] - root_pos[:, None, :])
    parts = [state.joint_pos, ee.reshape(ee.shape[0], -1)]
    if velocities:
        parts += [
            to_heading(cos, sin, state.body_lin_vel[:, root_body]),
            to_heading(cos, sin, state.body_ang_vel[:, root_body]),
            state.joint_vel,
        ]
    return np.concatenate(parts, axis=1)


# ---------------------------------------------------------------------------------------------------------------------
# ADD: Δ = φ(ŝ) ⊖ φ(s)
# ---------------------------------------------------------------------------------------------------------------------


def add_delta_dim(num_joints: int, num_bodies: int) -> int:
    """Length of Δ for B tracked bodies (the root among them): 3 + 3 + 6(B − 1) + 6 + J."""
    return 12 + 6 * (num_bodies - 1) + num_joints


def add_delta(reference: TrackingState, robot: TrackingState, root_body: int) -> np.ndarray:
    """ADD's differential vector Δ = φ(ŝ) ⊖ φ(s) over the notes' features, batched. Shape: (N, add_delta_dim).

    ⊖ is a subtraction for positions and velocities and :func:`rotation_difference` for rotations. Layout
    (bodies = every tracked body but the root, in the tracked-body order; local = each state's own heading frame):

    =========================  ======  =======================================================================
    root position              3       global, m
    root rotation              3       global, rotation vector of q̂ ⊗ q*, rad
    body positions             3(B−1)  p_b − p_root in the local frame, m ("position of each joint")
    body rotations             3(B−1)  global, rotation vector of q̂_b ⊗ q_b*, rad
    root linear velocity       3       local frame, m/s
    root angular velocity      3       local frame, rad/s
    joint velocities           J       rad/s
    =========================  ======  =======================================================================

    Sign: reference minus robot, so perfect tracking is exactly the zero vector, the discriminator's only positive
    sample. This is the ADD paper's "negative relative difference" −(φ(s) ⊖ φ(ŝ)) and MimicKit's
    ``disc_obs_demo − disc_obs``; the notes' parenthetical "0 − (p^I − p)" reads as the opposite sign. Nothing
    depends on the choice: an MLP discriminator and the |Δ| normaliser are symmetric under Δ → −Δ.
    """
    b = reference.num_bodies
    others = np.array([i for i in range(b) if i != root_body], dtype=np.intp)
    ref_root, rob_root = reference.body_pos[:, root_body], robot.body_pos[:, root_body]
    ref_cos, ref_sin = heading_frame(reference.body_quat[:, root_body])
    rob_cos, rob_sin = heading_frame(robot.body_quat[:, root_body])
    n = reference.num_envs

    def local(state: TrackingState, root: np.ndarray, cos: np.ndarray, sin: np.ndarray) -> np.ndarray:
        return to_heading(cos, sin, state.body_pos[:, others] - root[:, None, :]).reshape(n, -1)

    def local_vel(state: TrackingState, cos: np.ndarray, sin: np.ndarray) -> np.ndarray:
        return np.concatenate(
            [
                to_heading(cos, sin, state.body_lin_vel[:, root_body]),
                to_heading(cos, sin, state.body_ang_vel[:, root_body]),
            ],
            axis=1,
        )

    parts = [
        ref_root - rob_root,
        rotation_difference(reference.body_quat[:, root_body], robot.body_quat[:, root_body]),
        local(reference, ref_root, ref_cos, ref_sin) - local(robot, rob_root, rob_cos, rob_sin),
        rotation_difference(reference.body_quat[:, others], robot.body_quat[:, others]).reshape(n, -1),
        local_vel(reference, ref_cos, ref_sin) - local_vel(robot, rob_cos, rob_sin),
        reference.joint_vel - robot.joint_vel,
    ]
    return np.concatenate(parts, axis=1)

"""The tracking policy's actor observation (a contract ObsSpec) and its privileged critic observation.

The actor reads only what deploy can produce on the robot, without a state estimator (BeyondMimic's
"without state estimation" variant, algorithms.md §1a): the reference joint positions and velocities, the reference
pelvis orientation relative to the robot's (the pelvis is the anchor: its orientation is the IMU's), the gyro,
projected gravity, joint positions and velocities, the previous action and the DeepMimic phase. Noise half-widths
are BeyondMimic's/unitree_rl_gym's; they are written into the ObsSpec and applied by ObsBuilder during training only.

The critic additionally sees, without noise: the base linear velocity, the root height, and every tracked body's
position relative to the pelvis (robot, and its error to the re-anchored reference), in the pelvis frame.
"""

from __future__ import annotations

from collections.abc import Sequence

from g1stack.contract.obs_terms import term_spec
from g1stack.contract.policy_spec import ObsSpec, ObsTermSpec

OBS_ANCHOR_BODY = "pelvis"
"""Anchor of the actor's orientation term: deploy derives the robot's anchor orientation from the pelvis IMU."""

ACTOR_TERMS: tuple[tuple[str, float, float | None], ...] = (
    # (term, noise half-width in the term's units, clip)
    ("motion_joint_pos", 0.0, None),
    ("motion_joint_vel", 0.0, None),
    ("motion_anchor_ori_b", 0.05, None),
    ("base_ang_vel", 0.2, None),
    ("projected_gravity", 0.05, None),
    ("joint_pos_rel", 0.01, None),
    ("joint_vel", 0.5, None),
    ("last_action", 0.0, None),
    ("phase", 0.0, None),
)
"""Actor terms in observation order with their training noise (rad, rad/s, unit vector) and clip."""

REFERENCE_TERMS = frozenset({"motion_joint_pos", "motion_joint_vel", "motion_anchor_ori_b", "phase"})
"""The actor terms that read the reference motion: left out of the observation of AMP as the notes define it."""

COMMAND_TERM = "velocity_command"
"""The contract term that carries a task command (vx, vy in the heading frame, m/s; yaw rate, rad/s); deploy fills
it from ``set-command velocity`` and the remote's sticks."""

JOINT_VEL_SCALE = 0.05
"""Joint velocities (rad/s, up to ~30) scaled into the range of the other terms (legged_gym's dof_vel scale)."""


def actor_obs_spec(
    num_joints: int,
    num_actions: int,
    *,
    noise: bool = True,
    extra_terms: Sequence[str] = (),
    reference: bool = True,
) -> ObsSpec:
    """The actor ObsSpec; ``noise=False`` writes zero noise (the spec deploy reads is the same either way apart from
    the noise figures, which deploy ignores). ``reference=False`` leaves out REFERENCE_TERMS; ``extra_terms`` are
    appended after the others (noise-free, scale 1)."""
    terms: list[ObsTermSpec] = []
    for name, half_width, clip in ACTOR_TERMS:
        if not reference and name in REFERENCE_TERMS:
            continue
        scale = JOINT_VEL_SCALE if name in ("joint_vel", "motion_joint_vel") else 1.0
        terms.append(
            term_spec(
                name,
                num_joints=num_joints,
                num_actions=num_actions,
                scale=scale,
                clip=clip,
                noise=half_width if noise else 0.0,
            )
        )
    for name in extra_terms:
        terms.append(term_spec(name, num_joints=num_joints, num_actions=num_actions))
    return ObsSpec(tuple(terms))


def critic_extra_dim(num_bodies: int) -> int:
    """Critic values beyond the (noise-free) actor frame: lin vel (3) + root height (1) + 2 × bodies × 3."""
    return 3 + 1 + 6 * num_bodies

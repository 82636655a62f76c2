"""Imitation rewards (train/env/rewards.py): every term against hand-worked numbers on a 2-joint, 2-body state."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from g1stack.contract.errors import SpecError
from g1stack.contract.rotations import quat_apply, quat_from_axis_angle, quat_mul
from g1stack.train.env.rewards import (
    AnchorTrackingRewardConfig,
    DeepMimicRewardConfig,
    TrackedBodies,
    TrackingState,
    action_rate_l2,
    combine,
    composite_max,
    imitation_reward,
    joint_pos_limits,
    relative_body_targets,
    tracking_errors,
)

Z = np.array([0.0, 0.0, 1.0])
Y = np.array([0.0, 1.0, 0.0])
IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
BODIES = TrackedBodies(("torso", "foot"), anchor=0, end_effectors=(1,))
PAPER = DeepMimicRewardConfig()
ANCHOR = AnchorTrackingRewardConfig()


def yaw(angle: float) -> np.ndarray:
    """(cos(ψ/2), 0, 0, sin(ψ/2)). Shape: (4,)."""
    return quat_from_axis_angle(Z, np.array(angle))


def make_state(n: int = 1, **overrides: object) -> TrackingState:
    """A standing 2-joint robot, torso (the anchor) at (0, 0, 0.9), foot (the end-effector) at (0.1, 0, 0.5),
    tiled over n envs; ``overrides`` replace whole fields (already batched)."""
    base: dict[str, np.ndarray] = {
        "joint_pos": np.array([0.3, -0.2]),
        "joint_vel": np.array([1.0, 0.5]),
        "root_pos": np.array([0.0, 0.0, 0.8]),
        "root_quat": IDENTITY,
        "root_ang_vel": np.zeros(3),
        "body_pos": np.array([[0.0, 0.0, 0.9], [0.1, 0.0, 0.5]]),
        "body_quat": np.stack([IDENTITY, IDENTITY]),
        "body_lin_vel": np.zeros((2, 3)),
        "body_ang_vel": np.zeros((2, 3)),
        "com_pos": np.array([0.0, 0.0, 0.7]),
    }
    fields = {k: np.tile(v, (n,) + (1,) * v.ndim) for k, v in base.items()}
    fields.update({k: np.asarray(v, dtype=np.float64) for k, v in overrides.items()})
    return TrackingState(**fields)


def shifted(state: TrackingState, name: str, delta: object) -> TrackingState:
    """A copy of ``state`` with ``delta`` added to field ``name``."""
    return dataclasses.replace(state, **{name: getattr(state, name) + np.asarray(delta)})


# ----- DeepMimic ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("preset", "cfg", "keys", "total"),
    [
        ("deepmimic", PAPER, {"pose", "vel", "end_effector", "com"}, 0.65 + 0.1 + 0.15 + 0.1),
        ("deepmimic", DeepMimicRewardConfig.reference_code(), {"pose", "vel", "end_effector", "root", "com"}, 1.0),
        (
            "anchor_tracking",
            ANCHOR,
            {"anchor_pos", "anchor_ori", "body_pos", "body_ori", "body_lin_vel", "body_ang_vel"},
            0.5 + 0.5 + 1 + 1 + 1 + 1,
        ),
    ],
)
def test_perfect_tracking_scores_every_term_one_and_the_sum_of_weights(
    preset: str, cfg: DeepMimicRewardConfig | AnchorTrackingRewardConfig, keys: set[str], total: float
) -> None:
    ref = make_state(3)
    r, terms = imitation_reward(preset, ref, make_state(3), BODIES, cfg)  # type: ignore[arg-type]
    assert set(terms) == keys
    for value in terms.values():
        np.testing.assert_allclose(value, 1.0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(r, total, rtol=1e-15)
    assert cfg.total_weight == pytest.approx(total)


def test_pose_term_joint_errors_point_one_and_point_two() -> None:
    ref = make_state()
    robot = shifted(ref, "joint_pos", [[-0.1, 0.2]])
    r, terms = imitation_reward("deepmimic", ref, robot, BODIES, PAPER)
    # Σ_j d_j² = 0.1² + 0.2² = 0.05 (root orientation equal) → r_p = exp(−2·0.05) = exp(−0.1) = 0.904837418…
    np.testing.assert_allclose(terms["pose"], [0.9048374180359595], rtol=1e-12)
    np.testing.assert_allclose(terms["vel"], [1.0])
    # r = 0.65·0.904837418 + 0.1 + 0.15 + 0.1 = 0.938144322
    np.testing.assert_allclose(r, [0.9381443217233737], rtol=1e-12)


def test_pose_error_wraps_around_pi() -> None:
    # q̂ = π − 0.05, q = −π + 0.05: q̂ − q = 2π − 0.1 wraps to −0.1 → Σ = 0.01 → r_p = exp(−0.02) = 0.980198673…
    ref = make_state(joint_pos=[[math.pi - 0.05, 0.0]])
    robot = make_state(joint_pos=[[-math.pi + 0.05, 0.0]])
    _, terms = imitation_reward("deepmimic", ref, robot, BODIES, PAPER)
    np.testing.assert_allclose(terms["pose"], [0.9801986733067553], rtol=1e-12)
    np.testing.assert_allclose(tracking_errors(ref, robot, BODIES)["joint_pos_per_joint"], [[0.1, 0.0]], atol=1e-12)


def test_root_orientation_enters_the_pose_sum_as_its_difference_angle() -> None:
    ref = make_state()
    robot = make_state(root_quat=yaw(math.pi / 2)[None])
    # q̂ ⊗ q* is a 90° yaw: θ = π/2 → r_p = exp(−2·(π/2)²) = exp(−π²/2) = 0.0071918834
    _, terms = imitation_reward("deepmimic", ref, robot, BODIES, PAPER)
    np.testing.assert_allclose(terms["pose"], [0.007191883355826368], rtol=1e-12)
    np.testing.assert_allclose(tracking_errors(ref, robot, BODIES)["root_rot"], [math.pi / 2], rtol=1e-12)
    # −q is the same rotation: angle 0, not 2π.
    flipped = make_state(root_quat=-IDENTITY[None])
    np.testing.assert_allclose(tracking_errors(ref, flipped, BODIES)["root_rot"], [0.0], atol=1e-15)


def test_reference_code_preset_adds_the_root_term() -> None:
    ref = make_state()
    robot = make_state(root_quat=yaw(math.pi / 2)[None])
    r, terms = imitation_reward("deepmimic", ref, robot, BODIES, DeepMimicRewardConfig.reference_code())
    # pose: exp(−(2/15)·(π/2)²) = exp(−0.328987) = 0.719652506
    np.testing.assert_allclose(terms["pose"], [0.7196525064760932], rtol=1e-12)
    # root: exp(−5·0.1·(π/2)²) = exp(−1.233701) = 0.291212933
    np.testing.assert_allclose(terms["root"], [0.29121293321402086], rtol=1e-12)
    # 0.5·0.719653 + 0.2·0.291213 + 0.05 + 0.15 + 0.1 = 0.718068840
    np.testing.assert_allclose(r, [0.7180688398808508], rtol=1e-12)


def test_velocity_term_includes_the_root_angular_velocity() -> None:
    ref = make_state()
    robot = shifted(ref, "joint_vel", [[-1.0, 2.0]])
    # Σ_j (dq̂ − dq)² = 1 + 4 = 5 → exp(−0.1·5) = exp(−0.5)
    _, terms = imitation_reward("deepmimic", ref, robot, BODIES, PAPER)
    np.testing.assert_allclose(terms["vel"], [math.exp(-0.5)], rtol=1e-12)
    # plus ‖Δω_root‖² = 1 → Σ = 6 → exp(−0.6) = 0.548811636
    robot = shifted(robot, "root_ang_vel", [[0.0, 0.0, 1.0]])
    _, terms = imitation_reward("deepmimic", ref, robot, BODIES, PAPER)
    np.testing.assert_allclose(terms["vel"], [0.5488116360940264], rtol=1e-12)


def test_end_effector_term_counts_only_end_effectors() -> None:
    ref = make_state()
    robot = shifted(ref, "body_pos", [[[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]]])
    # foot 0.1 m off: Σ_e ‖Δp‖² = 0.01 → exp(−40·0.01) = exp(−0.4) = 0.670320046
    _, terms = imitation_reward("deepmimic", ref, robot, BODIES, PAPER)
    np.testing.assert_allclose(terms["end_effector"], [0.6703200460356393], rtol=1e-12)
    # the torso (not an end-effector) 0.5 m off leaves the term at 1
    robot = shifted(ref, "body_pos", [[[0.5, 0.0, 0.0], [0.0, 0.0, 0.0]]])
    _, terms = imitation_reward("deepmimic", ref, robot, BODIES, PAPER)
    np.testing.assert_allclose(terms["end_effector"], [1.0])
    # both bodies as end-effectors, each 0.1 m off: Σ = 0.02 → exp(−0.8)
    both = TrackedBodies(("torso", "foot"), anchor=0, end_effectors=(0, 1))
    robot = shifted(ref, "body_pos", [[[0.0, 0.1, 0.0], [0.0, 0.0, 0.1]]])
    _, terms = imitation_reward("deepmimic", ref, robot, both, PAPER)
    np.testing.assert_allclose(terms["end_effector"], [math.exp(-0.8)], rtol=1e-12)


def test_com_term() -> None:
    ref = make_state()
    robot = shifted(ref, "com_pos", [[0.0, 0.1, 0.2]])
    # ‖Δc‖² = 0.01 + 0.04 = 0.05 → exp(−10·0.05) = exp(−0.5) = 0.606530660
    _, terms = imitation_reward("deepmimic", ref, robot, BODIES, PAPER)
    np.testing.assert_allclose(terms["com"], [0.6065306597126334], rtol=1e-12)


def test_all_deepmimic_errors_at_once_batched_without_cross_talk() -> None:
    ref = make_state(3)
    robot = make_state(
        3,
        joint_pos=ref.joint_pos + np.array([[0.0, 0.0], [-0.1, 0.2], [0.0, 0.0]]),
        joint_vel=ref.joint_vel + np.array([[0.0, 0.0], [-1.0, 2.0], [0.0, 0.0]]),
        root_ang_vel=[[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]],
        body_pos=ref.body_pos + np.array([[[0, 0, 0], [0, 0, 0]], [[0, 0, 0], [0.1, 0, 0]], [[0, 0, 0], [0, 0, 0]]]),
        com_pos=ref.com_pos + np.array([[0.0, 0.0, 0.0], [0.0, 0.1, 0.2], [0.0, 0.0, 0.0]]),
    )
    r, _ = imitation_reward("deepmimic", ref, robot, BODIES, PAPER)
    # row 1: 0.65·e^−0.1 + 0.1·e^−0.6 + 0.15·e^−0.4 + 0.1·e^−0.5 = 0.588144 + 0.054881 + 0.100548 + 0.060653
    np.testing.assert_allclose(r, [1.0, 0.8042265582093856, 1.0], rtol=1e-12)


def test_zero_weight_terms_are_left_out() -> None:
    cfg = DeepMimicRewardConfig(com_weight=0.0, end_effector_weight=0.0)
    _, terms = imitation_reward("deepmimic", make_state(), make_state(), BODIES, cfg)
    assert set(terms) == {"pose", "vel"}


# ----- anchor-relative tracking ------------------------------------------------------------------------------------


def test_relative_targets_follow_the_robot_anchor_xy_and_yaw_with_reference_z() -> None:
    ref = make_state()  # torso (0, 0, 0.9), foot (0.1, 0, 0.5), both unrotated
    # Robot torso at (1, 2, 0.7), yawed 90° and pitched 0.3 rad (the pitch must not leak into the re-anchoring).
    robot_q = quat_mul(yaw(math.pi / 2), quat_from_axis_angle(Y, np.array(0.3)))
    robot = make_state(
        body_pos=[[[1.0, 2.0, 0.7], [5.0, 5.0, 5.0]]],
        body_quat=np.stack([robot_q, IDENTITY])[None],
    )
    pos, quat = relative_body_targets(ref, robot, anchor=0)
    # torso target: robot xy (1, 2), reference z 0.9.
    # foot target: (1, 2, 0.9) + Rz(90°)·(0.1, 0, −0.4) = (1, 2, 0.9) + (0, 0.1, −0.4) = (1, 2.1, 0.5): z = ref's 0.5.
    np.testing.assert_allclose(pos, [[[1.0, 2.0, 0.9], [1.0, 2.1, 0.5]]], atol=1e-12)
    # both orientations: the 90° yaw applied to the reference's identity.
    np.testing.assert_allclose(quat, np.tile(yaw(math.pi / 2), (1, 2, 1)), atol=1e-12)
    # the TrackedBodies may stand for its anchor index
    np.testing.assert_array_equal(relative_body_targets(ref, robot, BODIES)[0], pos)


def test_anchor_position_term_and_relative_terms_ignore_a_translation() -> None:
    ref = make_state()
    robot = shifted(ref, "body_pos", [[[0.3, 0.0, 0.0], [0.3, 0.0, 0.0]]])  # whole robot 0.3 m along x
    r, terms = imitation_reward("anchor_tracking", ref, robot, BODIES, ANCHOR)
    # anchor_pos: ‖Δp‖² / σ² = 0.09 / 0.3² = 1 → e^−1; the re-anchored body terms see no error.
    np.testing.assert_allclose(terms["anchor_pos"], [math.exp(-1.0)], rtol=1e-12)
    np.testing.assert_allclose(terms["body_pos"], [1.0], atol=1e-15)
    # 0.5·e^−1 + 0.5 + 1 + 1 + 1 + 1 = 4.683939721
    np.testing.assert_allclose(r, [4.683939720585721], rtol=1e-12)


def test_anchor_orientation_term_and_relative_terms_ignore_a_yaw() -> None:
    ref = make_state()
    q = yaw(0.4)
    # The whole robot yawed 0.4 rad about the torso: foot at torso + Rz(0.4)·(0.1, 0, −0.4).
    foot = np.array([0.0, 0.0, 0.9]) + quat_apply(q, np.array([0.1, 0.0, -0.4]))
    robot = make_state(body_pos=[[[0.0, 0.0, 0.9], foot]], body_quat=np.stack([q, q])[None])
    _, terms = imitation_reward("anchor_tracking", ref, robot, BODIES, ANCHOR)
    # anchor_ori: θ² / σ² = 0.16 / 0.4² = 1 → e^−1; body_pos and body_ori re-anchored on the yaw → 1.
    np.testing.assert_allclose(terms["anchor_ori"], [math.exp(-1.0)], rtol=1e-12)
    np.testing.assert_allclose(terms["body_pos"], [1.0], rtol=1e-12)
    np.testing.assert_allclose(terms["body_ori"], [1.0], rtol=1e-12)


def test_relative_body_position_and_velocity_terms_average_over_bodies() -> None:
    ref = make_state()
    robot = make_state(
        body_pos=ref.body_pos + np.array([[[0.0, 0.0, 0.0], [0.0, 0.0, 0.3]]]),
        body_lin_vel=[[[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]],
        body_ang_vel=[[[0.0, 0.0, 0.0], [0.0, 0.0, 3.14]]],
    )
    _, terms = imitation_reward("anchor_tracking", ref, robot, BODIES, ANCHOR)
    # body_pos: mean(0, 0.09) = 0.045; / 0.3² = 0.5 → e^−0.5
    np.testing.assert_allclose(terms["body_pos"], [math.exp(-0.5)], rtol=1e-12)
    # body_lin_vel: mean(1, 0) = 0.5; / 1² → e^−0.5.   body_ang_vel: mean(0, 3.14²) / 3.14² = 0.5 → e^−0.5
    np.testing.assert_allclose(terms["body_lin_vel"], [math.exp(-0.5)], rtol=1e-12)
    np.testing.assert_allclose(terms["body_ang_vel"], [math.exp(-0.5)], rtol=1e-12)
    np.testing.assert_allclose(terms["anchor_pos"], [1.0])


def test_penalties() -> None:
    # (0.1 − 0)² + (−0.2 − 0)² = 0.05;  second env unchanged → 0
    a = np.array([[0.1, -0.2], [0.5, 0.5]])
    prev = np.array([[0.0, 0.0], [0.5, 0.5]])
    np.testing.assert_allclose(action_rate_l2(a, prev), [0.05, 0.0], rtol=1e-12)
    lower, upper = np.array([-1.0, -0.4, -1.0]), np.array([1.0, 1.0, 1.0])
    q = np.array([[1.1, -0.5, 0.0], [0.9, -0.4, 1.0]])
    # env 0: 0.1 above joint 0's upper, 0.1 below joint 1's lower → 0.2; env 1: inside or on the limits → 0
    np.testing.assert_allclose(joint_pos_limits(q, lower, upper), [0.2, 0.0], atol=1e-12)


def test_combine_and_composite_max() -> None:
    # 0.7·0.8 + 0.3·0.5 = 0.71
    np.testing.assert_allclose(combine(np.array([0.8]), np.array([0.5]), 0.7, 0.3), [0.71], rtol=1e-12)
    np.testing.assert_allclose(composite_max(np.array([[0.2, 0.9, 0.4], [0.3, 0.1, 0.0]])), [0.9, 0.3])
    with pytest.raises(ValueError, match="shape"):
        composite_max(np.zeros(3))


# ----- tracking errors ---------------------------------------------------------------------------------------------


def test_tracking_errors_hand_worked() -> None:
    ref = make_state()
    robot = make_state(
        joint_pos=ref.joint_pos + np.array([[0.1, -0.2]]),
        root_pos=ref.root_pos + np.array([[0.3, 0.4, 0.0]]),
        body_pos=ref.body_pos + np.array([[[0.3, 0.4, 0.0], [0.3, 0.4, 0.0]]]),
    )
    err = tracking_errors(ref, robot, BODIES)
    # every body and the root 0.5 m off (3-4-5) in xy; re-anchored on the robot's anchor xy → 0
    np.testing.assert_allclose(err["body_pos"], [0.5], rtol=1e-12)
    np.testing.assert_allclose(err["body_pos_per_body"], [[0.5, 0.5]], rtol=1e-12)
    np.testing.assert_allclose(err["body_pos_rel"], [0.0], atol=1e-12)
    np.testing.assert_allclose(err["root_pos"], [0.5], rtol=1e-12)
    np.testing.assert_allclose(err["root_rot"], [0.0], atol=1e-15)
    # mean(|0.1|, |−0.2|) = 0.15 rad
    np.testing.assert_allclose(err["joint_pos"], [0.15], rtol=1e-12)


# ----- validation --------------------------------------------------------------------------------------------------


def test_inputs_and_configs_are_validated() -> None:
    with pytest.raises(SpecError, match="com_pos"):
        make_state(2, com_pos=np.zeros((3, 3)))
    with pytest.raises(SpecError, match="anchor"):
        TrackedBodies(("a", "b"), anchor=2, end_effectors=())
    with pytest.raises(SpecError, match="end_effectors"):
        TrackedBodies.from_names(("a", "b"), "a", ("c",))
    assert TrackedBodies.from_names(("a", "b", "c"), "b", ("c", "a")) == TrackedBodies(("a", "b", "c"), 1, (2, 0))
    with pytest.raises(SpecError, match="pose_scale"):
        DeepMimicRewardConfig(pose_scale=0.0)
    with pytest.raises(SpecError, match="body_ang_vel_sigma"):
        AnchorTrackingRewardConfig(body_ang_vel_sigma=-1.0)
    with pytest.raises(ValueError, match="AnchorTrackingRewardConfig"):
        imitation_reward("anchor_tracking", make_state(), make_state(), BODIES, PAPER)
    with pytest.raises(ValueError, match="unknown reward preset"):
        imitation_reward("amp", make_state(), make_state(), BODIES)  # type: ignore[arg-type]


def _unit(shape: tuple[int, ...], seed: int) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(*shape, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def test_fast_paths_agree_with_the_generic_quaternion_maths_on_random_states() -> None:
    # The angle and the re-anchoring use closed forms; check them against quat_mul/quat_apply on random inputs.
    n, b = 64, 5
    rng = np.random.default_rng(20)
    body_pos = rng.normal(size=(2, n, b, 3))

    def random_state(k: int, seed: int) -> TrackingState:
        """Body positions ``body_pos[k]``, root and body orientations drawn with ``seed`` and ``seed + 1``, at rest."""
        zero = np.zeros((n, b, 3))
        quats = {"root_quat": _unit((n,), seed), "body_quat": _unit((n, b), seed + 1)}
        return make_state(n, **quats, body_pos=body_pos[k], body_lin_vel=zero, body_ang_vel=zero)

    ref, robot = random_state(0, 21), random_state(1, 23)
    bodies = TrackedBodies(tuple("abcde"), anchor=2, end_effectors=(0, 4))
    diff = quat_mul(ref.root_quat, robot.root_quat * [1, -1, -1, -1])
    angle = 2 * np.arctan2(np.linalg.norm(diff[:, 1:], axis=1), np.abs(diff[:, 0]))
    np.testing.assert_allclose(tracking_errors(ref, robot, bodies)["root_rot"], angle, atol=1e-12)
    # generic re-anchoring: Δq = yaw part of q_a ⊗ q̂_a*, p = Δp + Δq·(p̂ − p̂_a)
    p = quat_mul(robot.body_quat[:, 2], ref.body_quat[:, 2] * [1, -1, -1, -1])
    psi = np.arctan2(2 * (p[:, 0] * p[:, 3] + p[:, 1] * p[:, 2]), 1 - 2 * (p[:, 2] ** 2 + p[:, 3] ** 2))
    dq = quat_from_axis_angle(Z, psi)[:, None, :]
    dp = np.concatenate([robot.body_pos[:, 2, :2], ref.body_pos[:, 2, 2:]], axis=1)[:, None, :]
    want_pos = dp + quat_apply(dq, ref.body_pos - ref.body_pos[:, 2:3])
    pos, quat = relative_body_targets(ref, robot, bodies)
    np.testing.assert_allclose(pos, want_pos, atol=1e-12)
    np.testing.assert_allclose(quat, quat_mul(dq, ref.body_quat), atol=1e-12)

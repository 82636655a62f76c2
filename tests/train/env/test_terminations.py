"""Early terminations (train/env/terminations.py): each trigger fires exactly when its threshold is crossed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from g1stack.contract.errors import SpecError
from g1stack.contract.rotations import quat_from_axis_angle
from g1stack.train.env.rewards import TrackedBodies, TrackingState
from g1stack.train.env.terminations import TerminationConfig, check_terminations

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
X = np.array([1.0, 0.0, 0.0])
Z = np.array([0.0, 0.0, 1.0])
BODIES = TrackedBodies(("torso", "foot"), anchor=0, end_effectors=(1,))
ALL_KEYS = ("anchor_z", "anchor_orientation", "end_effector_z", "body_error", "forbidden_contact")


def make_state(
    n: int, body_pos: np.ndarray | None = None, body_quat: np.ndarray | None = None, root_pos: np.ndarray | None = None
) -> TrackingState:
    """n envs; torso (anchor) at (0, 0, 1), foot (end-effector) at (0, 0, 0.5), root at (0, 0, 0.8), all upright.
    Coordinates chosen so the differences below are exact in binary (1 − 0.75 = 0.25)."""
    default_pos = np.tile([[0.0, 0.0, 1.0], [0.0, 0.0, 0.5]], (n, 1, 1))
    return TrackingState(
        joint_pos=np.zeros((n, 2)),
        joint_vel=np.zeros((n, 2)),
        root_pos=np.tile([0.0, 0.0, 0.8], (n, 1)) if root_pos is None else root_pos,
        root_quat=np.tile(IDENTITY, (n, 1)),
        root_ang_vel=np.zeros((n, 3)),
        body_pos=default_pos if body_pos is None else body_pos,
        body_quat=np.tile(IDENTITY, (n, 2, 1)) if body_quat is None else body_quat,
        body_lin_vel=np.zeros((n, 2, 3)),
        body_ang_vel=np.zeros((n, 2, 3)),
        com_pos=np.zeros((n, 3)),
    )


def check(robot: TrackingState, cfg: TerminationConfig | None = None, contact: np.ndarray | None = None):
    n = robot.num_envs
    contact = np.zeros(n, dtype=bool) if contact is None else contact
    return check_terminations(make_state(n), robot, BODIES, contact, cfg)


def test_default_thresholds_and_keys() -> None:
    cfg = TerminationConfig()
    assert (cfg.anchor_z_error, cfg.anchor_gravity_z_error, cfg.end_effector_z_error, cfg.max_body_error) == (
        0.25,
        0.8,
        0.25,
        1.0,
    )
    assert cfg.enabled == ALL_KEYS
    terminated, reasons = check(make_state(2))
    assert tuple(reasons) == ALL_KEYS
    assert not terminated.any()


def test_anchor_z_fires_strictly_above_a_quarter_metre() -> None:
    # reference torso z = 1.0; robot z 0.76, 0.75, 0.74, 1.26 → |Δz| = 0.24, 0.25 (= threshold), 0.26, 0.26
    pos = np.tile([[0.0, 0.0, 1.0], [0.0, 0.0, 0.5]], (4, 1, 1))
    pos[:, 0, 2] = [0.76, 0.75, 0.74, 1.26]
    terminated, reasons = check(make_state(4, body_pos=pos))
    np.testing.assert_array_equal(reasons["anchor_z"], [False, False, True, True])
    np.testing.assert_array_equal(terminated, [False, False, True, True])
    for key in ("anchor_orientation", "end_effector_z", "body_error"):
        assert not reasons[key].any(), key


def test_anchor_orientation_fires_past_acos_point_two_of_tilt() -> None:
    # Upright reference: g_z = −1. Robot torso tilted θ about x: g_z = −cos θ, |Δg_z| = 1 − cos θ > 0.8
    # ⇔ θ > acos(0.2) = 1.369438 rad (78.5°). A pure 90° yaw leaves gravity alone.
    limit = math.acos(0.2)
    quats = np.tile(IDENTITY, (3, 2, 1))
    quats[0, 0] = quat_from_axis_angle(X, np.array(limit - 1e-6))
    quats[1, 0] = quat_from_axis_angle(X, np.array(limit + 1e-6))
    quats[2, 0] = quat_from_axis_angle(Z, np.array(math.pi / 2))
    terminated, reasons = check(make_state(3, body_quat=quats))
    np.testing.assert_array_equal(reasons["anchor_orientation"], [False, True, False])
    np.testing.assert_array_equal(terminated, [False, True, False])


def test_end_effector_z_fires_on_height_only_and_only_for_end_effectors() -> None:
    pos = np.tile([[0.0, 0.0, 1.0], [0.0, 0.0, 0.5]], (4, 1, 1))
    pos[0, 1, 2] = 0.25  # foot |Δz| = 0.25 = threshold → no
    pos[1, 1, 2] = 0.24  # 0.26 → yes
    pos[2, 1, :2] = [0.5, 0.5]  # 0.71 m off horizontally, height right → no
    pos[3, 0, 2] = 0.74  # the torso (not an end-effector) 0.26 low → anchor_z, not end_effector_z
    terminated, reasons = check(make_state(4, body_pos=pos))
    np.testing.assert_array_equal(reasons["end_effector_z"], [False, True, False, False])
    np.testing.assert_array_equal(reasons["anchor_z"], [False, False, False, True])
    np.testing.assert_array_equal(terminated, [False, True, False, True])


def test_body_error_fires_strictly_above_one_metre_for_any_body_or_the_root() -> None:
    pos = np.tile([[0.0, 0.0, 1.0], [0.0, 0.0, 0.5]], (4, 1, 1))
    root = np.tile([0.0, 0.0, 0.8], (4, 1))
    pos[0, 1, 0] = 1.0  # foot exactly 1 m off in x → no
    pos[1, 1, 0] = 1.01  # 1.01 m → yes
    root[2, 1] = -1.01  # the root 1.01 m off in y → yes
    pos[3, 0, 0] = 0.99  # torso 0.99 m → no
    terminated, reasons = check(make_state(4, body_pos=pos, root_pos=root))
    np.testing.assert_array_equal(reasons["body_error"], [False, True, True, False])
    np.testing.assert_array_equal(terminated, [False, True, True, False])


def test_forbidden_contact_is_passed_through() -> None:
    terminated, reasons = check(make_state(3), contact=np.array([False, True, False]))
    np.testing.assert_array_equal(reasons["forbidden_contact"], [False, True, False])
    np.testing.assert_array_equal(terminated, [False, True, False])
    with pytest.raises(ValueError, match="forbidden_contact"):
        check_terminations(make_state(3), make_state(3), BODIES, None, TerminationConfig())
    with pytest.raises(ValueError, match="shape"):
        check_terminations(make_state(3), make_state(3), BODIES, np.zeros(2, bool), TerminationConfig())


def test_each_trigger_switches_off() -> None:
    pos = np.tile([[0.0, 0.0, 1.0], [0.0, 0.0, 0.5]], (1, 1, 1))
    pos[0, 0] = [2.0, 0.0, 0.0]  # torso 2.24 m off, 1 m low: anchor_z and body_error both fire when on
    quats = np.tile(IDENTITY, (1, 2, 1))
    quats[0, 0] = quat_from_axis_angle(X, np.array(math.pi / 2))  # tilted 90°: |Δg_z| = 1
    robot = make_state(1, body_pos=pos, body_quat=quats)
    terminated, reasons = check(robot, contact=np.array([True]))
    assert terminated[0] and all(reasons[k][0] for k in ("anchor_z", "anchor_orientation", "body_error"))
    off = TerminationConfig(
        anchor_z_error=None,
        anchor_gravity_z_error=None,
        end_effector_z_error=None,
        max_body_error=None,
        forbidden_contact=False,
    )
    assert off.enabled == ()
    terminated, reasons = check_terminations(make_state(1), robot, BODIES, None, off)
    assert reasons == {} and not terminated.any()


@pytest.mark.parametrize("bad", [0.0, -0.1, math.inf, True])
def test_thresholds_are_validated(bad: float) -> None:
    with pytest.raises(SpecError, match="anchor_z_error"):
        TerminationConfig(anchor_z_error=bad)

"""IK targets from a synthetic standing skeleton: leg-ratio scale, floor, stance pins, offsets, orientations."""

from __future__ import annotations

import numpy as np
import pytest

from g1stack.train.retarget.mapping import map_from_dict
from g1stack.train.retarget.source import SourceMotion
from g1stack.train.retarget.targets import RobotGeometry, build_targets

NAMES = ("Hips", "LHip", "LKnee", "LAnkle", "LToe", "RHip", "RKnee", "RAnkle", "RToe")


def standing(t: int = 11, fps: float = 10.0, drift_x: float = 0.0) -> SourceMotion:
    """Hip joints 0.1 m either side at z 0.9, knees 0.5, ankles 0.1 (legs 0.8 m), toes 0.1 m ahead at z 0.05."""
    p = np.zeros((t, len(NAMES), 3))
    for side, y in (("L", 0.1), ("R", -0.1)):
        p[:, NAMES.index(f"{side}Hip")] = [0.0, y, 0.9]
        p[:, NAMES.index(f"{side}Knee")] = [0.0, y, 0.5]
        p[:, NAMES.index(f"{side}Ankle")] = [0.0, y, 0.1]
        p[:, NAMES.index(f"{side}Toe")] = [0.1, y, 0.05]
    p[:, 0] = [0.0, 0.0, 1.0]
    p[..., 0] += drift_x * np.arange(t)[:, None] / fps  # everything moves forward at drift_x m/s
    return SourceMotion(NAMES, p, fps)


def the_map() -> dict:
    return {
        "name": "test",
        "root": "Hips",
        "leg": [["LHip", "LKnee", "LAnkle"], ["RHip", "RKnee", "RAnkle"]],
        "robot_leg": ["a", "b", "c"],
        "fps": 10.0,
        "bodies": [
            {"body": "pelvis", "source": "Hips", "position_weight": 10.0, "orientation_weight": 5.0,
             "orientation": {"left": ["RHip", "LHip"], "up": "world"}},
            {"body": "lfoot", "source": "LAnkle", "position_weight": 10.0, "orientation_weight": [2.0, 0.2, 2.0],
             "orientation": {"up": "world", "forward": ["LAnkle", "LToe"]}, "offset_m": [0.0, 0.05, 0.0]},
            {"body": "rfoot", "source": "RAnkle", "position_weight": 10.0},
            {"body": "mid", "source": ["LKnee", "RKnee"], "position_weight": 1.0},
        ],
        "feet": [{"body": "lfoot", "keypoints": ["LAnkle", "LToe"]},
                 {"body": "rfoot", "keypoints": ["RAnkle", "RToe"]}],
        "stance": {"weight_scale": 5.0, "swing_orientation_scale": 0.2},
    }  # fmt: skip


def test_scale_floor_and_stance_pins() -> None:
    cfg = map_from_dict(the_map())
    robot = RobotGeometry(leg_length_m=0.6, foot_z_m=0.03)
    tg = build_targets(standing(), cfg, robot)
    # s = 0.6 / 0.8 = 0.75; floor = stance ankle z − foot_z / s = 0.1 − 0.03/0.75 = 0.06 (source m)
    assert tg.scale == pytest.approx(0.75)
    assert tg.floor_m == pytest.approx(0.06)
    assert tg.stance.all()  # standing still on the floor
    # pelvis: (1.0 − 0.06)·0.75 = 0.705 m up; knees' midpoint: (0, 0, (0.5 − 0.06)·0.75 = 0.33)
    np.testing.assert_allclose(tg.pos[:, 0], np.tile([0.0, 0.0, 0.705], (11, 1)), atol=1e-12)
    np.testing.assert_allclose(tg.pos[0, 3], [0.0, 0.0, 0.33], atol=1e-12)
    # left foot: y 0.1·0.75 + 0.05 offset (root heading 0) = 0.125, pinned at the robot's foot height 0.03
    np.testing.assert_allclose(tg.pos[:, 1], np.tile([0.0, 0.125, 0.03], (11, 1)), atol=1e-12)
    # stance weights × 5: position 50; orientation (2, 0.2, 2) × 5 × confidence 0.8 (the toe direction
    # (0.1, 0, −0.05) against up: sin² = 1 − 0.05²/0.0125 = 0.8) = (8, 0.8, 8); an un-oriented foot keeps 0
    np.testing.assert_allclose(tg.position_weight[0], [10.0, 50.0, 50.0, 1.0])
    np.testing.assert_allclose(tg.orientation_weight[0, 1], [8.0, 0.8, 8.0])
    np.testing.assert_allclose(tg.orientation_weight[0, 2], [0.0, 0.0, 0.0])
    # the flat stance foot faces +x: identity rotation
    np.testing.assert_allclose(tg.rot[0, 1], np.eye(3), atol=1e-12)


def test_moving_feet_are_not_pinned() -> None:
    cfg = map_from_dict(the_map())
    robot = RobotGeometry(leg_length_m=0.6, foot_z_m=0.03)
    tg = build_targets(standing(drift_x=1.0), cfg, robot)  # 1 m/s > the 0.35 m/s stance speed
    assert not tg.stance.any()
    # targets follow the source, scaled: x = 0.75 · t
    np.testing.assert_allclose(tg.pos[:, 1, 0], 0.75 * np.arange(11) / 10.0, atol=1e-12)
    # swing: orientation weights × 0.2 × confidence 0.8
    np.testing.assert_allclose(tg.orientation_weight[0, 1], np.array([2.0, 0.2, 2.0]) * 0.2 * 0.8)

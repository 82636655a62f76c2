"""The command-following figures of deploy.command_eval on hand-made trajectories: schedules, heading-frame
velocity per segment, travel, and the smoothness of the targets."""

from __future__ import annotations

import math

import numpy as np
import pytest

from g1stack.deploy.command_eval import Segment, default_schedule, parse_schedule, segment_figures
from g1stack.deploy.errors import DeployConfigError
from g1stack.deploy.target_smoothness import smoothness


def test_schedules() -> None:
    assert parse_schedule("0:0,0,0;5:0.5,0,0.2") == (Segment(0.0, (0.0, 0.0, 0.0)), Segment(5.0, (0.5, 0.0, 0.2)))
    assert default_schedule()[1] == Segment(5.0, (0.5, 0.0, 0.0))
    bad_schedules = {
        "1:0,0,0": "start at 0 s",
        "0:0,0,0;5:1,0,0;5:0,0,0": "must increase",
        "0:0,0": "START:VX,VY,WZ",
        "0:a,0,0": "START:VX,VY,WZ",
        "0:nan,0,0": "finite",
    }
    for bad, words in bad_schedules.items():
        with pytest.raises(DeployConfigError, match=words):
            parse_schedule(bad)


def test_velocity_is_measured_in_the_heading_frame_over_each_segments_second_half() -> None:
    # 0–4 s standing at the origin; 4–10 s walking at 0.4 m/s along world +y while facing +y (yaw 90°): that is
    # 0.4 m/s forward, 0 sideways, in the robot's heading frame.
    t = np.arange(0.0, 10.0, 0.02)
    pos = np.zeros((t.size, 3))
    moving = t >= 4.0
    pos[moving, 1] = 0.4 * (t[moving] - 4.0)
    half = math.sqrt(0.5)
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (t.size, 1))
    quat[moving] = [half, 0.0, 0.0, half]
    segments = parse_schedule("0:0,0,0;4:0.5,0,0")
    standing, walking = segment_figures(t, pos, quat, segments, end_s=10.0)
    np.testing.assert_allclose(standing["measured"], [0.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(walking["measured"], [0.4, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(walking["error"], [-0.1, 0.0, 0.0], atol=1e-9)
    assert walking["travel_m"] == pytest.approx(0.4 * (t[-1] - 4.0), rel=1e-9)
    assert standing["travel_m"] == pytest.approx(0.0, abs=1e-12) and (walking["start_s"], walking["end_s"]) == (4, 10)


def test_a_turn_is_a_yaw_rate() -> None:
    t = np.arange(0.0, 4.0, 0.02)
    yaw = 0.3 * t  # rad: 0.3 rad/s, through ±π without a jump (unwrapped)
    quat = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=1)
    (seg,) = segment_figures(t, np.zeros((t.size, 3)), quat, parse_schedule("0:0,0,0.3"), end_s=4.0)
    assert seg["measured"][2] == pytest.approx(0.3, rel=1e-9)


def test_smoothness_by_hand() -> None:
    dt = 0.02
    ticks = np.arange(500)
    slow = np.tile((0.1 * np.sin(2 * np.pi * 0.5 * ticks * dt))[:, None], (1, 3))  # 0.5 Hz: smooth
    buzz = slow + 0.01 * np.sin(2 * np.pi * 12.5 * ticks * dt)[:, None]  # + a 12.5 Hz buzz
    calm, noisy = smoothness(slow, dt), smoothness(buzz, dt)
    # per-tick differences: 2·0.01·sin(π·12.5·dt) = 0.01414 rad for the buzz, 2·0.1·sin(π·0.5·dt) = 0.00628 for the
    # sway; the energy above 5 Hz is the buzz's share: 0.01414² / (0.01414² + 0.00628²) = 0.835
    assert calm["share_above_5_hz"] < 0.01
    assert noisy["share_above_5_hz"] == pytest.approx(0.835, rel=0.01)
    assert calm["max_rad"] == pytest.approx(0.1 * 2 * np.pi * 0.5 * dt, rel=1e-3)  # the slope at the zero crossing
    assert noisy["mean_rad_per_tick"] > 2 * calm["mean_rad_per_tick"]
    assert smoothness(np.zeros((2, 3)), dt)["mean_rad_per_tick"] is None

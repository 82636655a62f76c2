"""The one joint ↔ motor map of the motor-bus backends (backends/joint_map.py): hand-worked numbers, the batched
JointMotorMap against its reference formulas, and every motor-bus backend converting through it."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from g1stack.contract import g1_robot_spec
from g1stack.hw_drivers.backends.can_mit import CanMitBackend, CanMitConfig
from g1stack.hw_drivers.backends.dynamixel import ServoConfig, ServoMap
from g1stack.hw_drivers.backends.joint_map import JointMotorMap, joint_to_motor, motor_to_joint
from g1stack.hw_drivers.backends.serial_gom8010 import RotorMap
from g1stack.hw_drivers.simulated.can_motors import g1_motor_table
from g1stack.hw_drivers.types import JointLimits


def test_by_hand() -> None:
    # s = −1, q₀ = 0.5 rad, g = 2: q 0.25, dq 1.5, tau −3, kp 20, kd 1 →
    #   p = −2·(0.25 − 0.5) = 0.5    v = −2·1.5 = −3    t = −(−3)/2 = 1.5    kp_m = 20/4 = 5    kd_m = 1/4 = 0.25
    m = JointMotorMap([-1.0], [0.5], [2.0])
    out = np.zeros((5, 1))
    m.command_to_motor(np.array([0.25]), np.array([1.5]), np.array([-3.0]), np.array([20.0]), np.array([1.0]), out)
    assert out[:, 0].tolist() == [0.5, -3.0, 1.5, 5.0, 0.25]
    q, dq, tau = np.zeros(1), np.zeros(1), np.zeros(1)
    m.state_to_joint(out[0], out[1], out[2], q, dq, tau)  # back: q = 0.5 − 0.5/2, dq = −(−3)/2, tau = −2·1.5
    assert (q[0], dq[0], tau[0]) == (0.25, 1.5, -3.0)
    lo, hi = m.range_to_motor(np.array([0.0]), np.array([1.0]))  # reversed: the joint's lower end is the motor's upper
    assert (lo[0], hi[0]) == (-1.0, 1.0)


_motor = st.tuples(st.sampled_from([1.0, -1.0]), st.floats(-1.0, 1.0), st.floats(0.05, 50.0))


@settings(max_examples=200, deadline=None)
@given(st.lists(_motor, min_size=1, max_size=6), st.data())
def test_batched_equals_the_reference_formulas(motors: list[tuple[float, float, float]], data: st.DataObject) -> None:
    d, q0, g = (np.array(c) for c in zip(*motors, strict=True))
    n = len(motors)
    values = st.lists(st.floats(-100.0, 100.0), min_size=n, max_size=n).map(np.array)
    q, dq, tau, kp, kd = (data.draw(values) for _ in range(5))
    m = JointMotorMap(d, q0, g)
    out = np.zeros((5, n))
    m.command_to_motor(q, dq, tau, kp, kd, out)
    p, v, kp_m, kd_m, t = joint_to_motor(q, dq, kp, kd, tau, direction=d, zero_offset=q0, gear_ratio=g)
    np.testing.assert_allclose(out, [p, v, t, kp_m, kd_m], rtol=1e-12, atol=1e-12)
    back = np.zeros((3, n))
    m.state_to_joint(out[0], out[1], out[2], back[0], back[1], back[2])
    ref = motor_to_joint(out[0], out[1], out[2], direction=d, zero_offset=q0, gear_ratio=g)
    np.testing.assert_allclose(back, ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(back, [q, dq, tau], rtol=1e-9, atol=1e-9)


def test_every_motor_bus_backend_maps_through_it() -> None:
    assert issubclass(RotorMap, JointMotorMap) and issubclass(ServoMap, JointMotorMap)
    # A Dynamixel's scale (joint units per servo rad) is the reciprocal gear ratio.
    servo = ServoMap.from_servos((ServoConfig("j", 1, "xl330-m288", direction=-1, zero_offset=0.1, scale=0.5),))
    assert servo.gear_ratio.tolist() == [2.0]
    assert servo.position(np.array([3072])).tolist() == pytest.approx([0.1 - 0.5 * np.pi / 2])
    names = ("left_knee_joint", "right_knee_joint")
    limits = JointLimits.from_robot_spec(g1_robot_spec(), names)
    backend = CanMitBackend(limits, CanMitConfig(motors=g1_motor_table(names), channel="joint-map-test"))
    backend._build_tables()  # the tables configure() builds, without opening the bus
    assert isinstance(backend.joint_map, JointMotorMap)
    assert backend.joint_map.direction.tolist() == [1.0, -1.0]
    assert backend.joint_map.gear_ratio.tolist() == [2.2, 2.2]

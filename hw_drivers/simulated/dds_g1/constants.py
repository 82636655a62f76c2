"""The simulated G1's fixed figures: what its motors report, how it may be held, its band, the pair's timing."""

from __future__ import annotations

from g1stack.hw_drivers.base import BackendTiming

MODULE = "g1stack.hw_drivers.simulated.dds_g1"

SIM_MOTOR_ERROR = 0x1
"""Error word a joint listed in ``faults.motor_error_joints`` reports (any nonzero word is an error on the G1; the
firmware's bit meanings are not in our references)."""
SIM_MOTOR_TEMPERATURE_C = 38
"""Motor temperatures the peer reports, °C (a warm motor; constant)."""
SIM_MOTOR_VOLTAGE_V = 54.0
"""Supply voltage the peer reports, V (the G1's nominal battery voltage, 13-cell Li-ion)."""
JOINT_SPACE_LINK_INERTIA = 0.05
"""kg·m² added to each motor's armature in the JointSpacePlant fallback (a rough link inertia)."""

HOLDS = ("none", "band", "fixed")
"""How the peer's robot is held: free on the floor, in Unitree's elastic band, or pinned on a stand (mujoco_plant)."""

GRAVITY = 9.81
"""m/s², the magnitude of the physics settings' gravity (sim.physics.PhysicsSettings)."""

BAND_BODY = "torso_link"
"""Where the served robot's band hooks: the torso, as Unitree's simulator hooks its G1 (mujoco_plant.BandConfig.body).
The peer's motors are passive until a LowCmd_ arrives, and a passive G1 hanging from its pelvis tips over its own
upper body (measured: 166° in 4 s; from the torso 10°)."""

SIM_TIMING = BackendTiming(read_timeout_s=0.02, stale_after_s=0.1, damping_kd=2.0)
"""Backend timing of the simulated pair. The robot publishes every 2 ms from its own CPU; the peer publishes from
a Python process sharing two cores with the test, where a 5–20 ms scheduling hiccup is routine. A 20 ms read
timeout and 100 ms staleness keep such hiccups from reading as faults while every fault case stays far above them."""


MAX_DOMAIN_ID = 232
"""Largest DDS domain id (the RTPS port mapping's limit; the backend refuses larger ones too)."""

"""A simulated G1 on DDS: a separate process that speaks rt/lowstate and rt/lowcmd like the robot, over loopback.

The peer (``g1stack sim serve --transport dds``, or ``python -m g1stack.hw_drivers.simulated.dds_g1 --domain D``)
runs a plant — the MuJoCo G1 of :mod:`g1stack.hw_drivers.mujoco_plant`, built exactly as the sim backend builds it
(model, 5 ms physics steps, solver settings, band), or :class:`~g1stack.hw_drivers.plant.JointSpacePlant` without
MuJoCo — in real time (a PlantRunner thread steps the physics at wall-clock speed; LowState_ samples its latest
state at the robot's 500 Hz), and:

- publishes LowState_ at ``--rate`` Hz (500): tick = ms since the peer started, mode_machine of its variant, the
  pelvis IMU (quaternion, gyro, specific force, rpy), per motor q/dq/tau_est from the plant, the last commanded mode,
  temperatures, voltage, error bits, the wireless-remote bytes (``remote_input``: a file, console lines or the
  parent), and the CRC;
- takes every LowCmd_ from rt/lowcmd, turns it back into the C struct, checks its CRC and mode_machine — a bad CRC
  or another robot's mode_machine is ignored silently, as the robot does, and only counted — and applies each motor
  slot's law to the plant (``plant.set_motor_command``; a disabled slot, mode 0, is a free shaft). Every joint of
  the variant is driven from its slot, as on the robot: slots a backend leaves disabled go limp.

Holding the robot (``--hold``): ``fixed`` pins the pelvis on a stand (the default for tests: bus checks with the feet
in the air), ``band`` hangs it in Unitree's elastic band (released by ``--release-band-after S``, the console's
``band off`` or ``DdsG1Device.set_band``), ``none`` leaves it free on the floor: a controller must balance it.

It is a separate process because that is what the robot is: the DDS traffic really crosses a process boundary
(discovery, matching, loss of a peer), and the peer's real-time loop does not compete with the test for the GIL.

The parent side, :class:`DdsG1Device`, starts the process and talks to it over a control channel: JSON lines on the
child's stdin (requests) and on a duplicate of its original stdout (replies; the child's own stdout is redirected
to stderr, so a stray print can never corrupt the channel). ``device.faults`` is a :class:`RemoteFaultConfig`: an
attribute assignment (``faults.drop_rate = 1.0``) is sent to the peer and acknowledged before it returns.
``device.received`` is a :class:`RemoteCommandLog`: every read of its fields (``within``, ``count``, ``enabled``,
``non_finite``…) fetches the peer's log; after the peer is gone it keeps the last snapshot. ``device.plant`` is a
read-only :class:`RemotePlant` view of the peer's plant. The peer exits when its stdin closes (the parent died or
stopped it) or its parent process changes; ``stop()`` ends it within a second.

Modules: ``constants`` (the simulated G1's figures), ``peer`` (G1Peer, the robot side), ``control`` (its stdin
control loops), ``cli`` (options, ``serve``, ``main``; ``__main__`` runs it), ``pelvis_log`` (the pelvis recorder),
``mirrors`` (parent-side views of the peer's faults, log and plant), ``device`` (DdsG1Device), ``pair``
(``simulated_pair``).
"""

from g1stack.hw_drivers.simulated.dds_g1.cli import add_peer_arguments, check_peer_arguments, main, serve
from g1stack.hw_drivers.simulated.dds_g1.constants import (
    BAND_BODY,
    GRAVITY,
    HOLDS,
    JOINT_SPACE_LINK_INERTIA,
    MAX_DOMAIN_ID,
    MODULE,
    SIM_MOTOR_ERROR,
    SIM_MOTOR_TEMPERATURE_C,
    SIM_MOTOR_VOLTAGE_V,
    SIM_TIMING,
)
from g1stack.hw_drivers.simulated.dds_g1.device import DdsG1Device
from g1stack.hw_drivers.simulated.dds_g1.mirrors import RemoteCommandLog, RemoteFaultConfig, RemotePlant
from g1stack.hw_drivers.simulated.dds_g1.pair import simulated_pair
from g1stack.hw_drivers.simulated.dds_g1.peer import G1Peer
from g1stack.hw_drivers.simulated.dds_g1.pelvis_log import PelvisRecorder

__all__ = [
    "BAND_BODY",
    "GRAVITY",
    "HOLDS",
    "JOINT_SPACE_LINK_INERTIA",
    "MAX_DOMAIN_ID",
    "MODULE",
    "SIM_MOTOR_ERROR",
    "SIM_MOTOR_TEMPERATURE_C",
    "SIM_MOTOR_VOLTAGE_V",
    "SIM_TIMING",
    "DdsG1Device",
    "G1Peer",
    "PelvisRecorder",
    "RemoteCommandLog",
    "RemoteFaultConfig",
    "RemotePlant",
    "add_peer_arguments",
    "check_peer_arguments",
    "main",
    "serve",
    "simulated_pair",
]

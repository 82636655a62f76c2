"""The serial backend: Unitree GO-M8010-6 motors on RS-485 ports, through pyserial.

Wire (``g1stack.hw_drivers.codecs.gom8010``, docs/protocols.md §2): half duplex, 4 Mbaud 8N1. The host sends one
17-byte command to one motor id (0–14) and that motor answers one 16-byte reply; then the next motor. Up to 15
motors share a port; a robot uses several ports.

Threads and buffers. One worker thread per port runs the half-duplex exchange (command frame out, wait for its
reply, next motor), so the ports of a robot run concurrently — the GIL is released while a worker waits on its
port, which is most of an exchange. The exchanges are not free-running: a *cycle* (every motor of every port,
once) is requested by the control loop:

- ``write()`` converts the command to rotor units into a staging buffer, copies it under a lock into the command
  buffer the workers read (double-buffered), requests a cycle and returns without waiting for the bus. Commands
  written faster than the bus can carry them coalesce: a worker always sends the newest command.
- ``read()`` waits (at most ``timing.read_timeout_s``) for the cycle in flight — or, if nothing was requested
  since the previous read, for a query cycle it requests itself (the latest command re-sent when active, a BRAKE
  query while inactive) — and copies the workers' latest replies (written into a preallocated array under a lock)
  into the RobotState. A joint whose exchange has not delivered a new reply by then is TIMEOUT.

So a reply answers the command of the same exchange: after ``write(); read()`` the state is the one the motors
measured when that command reached them (in a lock-step simulation: before the plant was advanced).

Joint ↔ rotor: everything on the bus is rotor side; the mapping (direction, zero offset, gear ratio) and the gains'
r² are in :mod:`.rotor_map`, on the JointMotorMap all motor-bus backends share (``backends/joint_map.py``).

Faults: a reply missing after ``reply_timeout_s`` → TIMEOUT; a bad CRC → CRC (``health.crc_errors``); a truncated
reply or bytes that are neither a reply nor the echo of our command → MALFORMED (``health.malformed_frames``); the
port failing (unplugged adapter) → DISCONNECTED, and the worker reopens it every ``reopen_interval_s``. The reply's
MError → ``state.motor_error``; its temperature → ``state.temperature`` (OVER_TEMPERATURE above
``max_temperature_c``). The protocol has no tick: a motor in FOC whose position, speed and torque readings stay
bit-identical for ``frozen_replies`` replies (a hung firmware repeating itself) gets its ``joint_stamp`` set back to
when they stopped changing, so it turns STALE once that is ``stale_after_s`` ago.
An RS-485 adapter that echoes the transmitted bytes is handled: a frame equal to the command just sent is skipped
(the codec's reply decoder refuses the ``FE EE`` header in any case).

Modules: ``config`` (the profile's options: ports, motors), ``rotor_map`` (joint ↔ rotor, the codec's bounds),
``worker`` (one port's thread and its counters), ``backend`` (GoM8010Backend: buffers, cycles, lifecycle, faults).
"""

from g1stack.hw_drivers.backends.serial_gom8010.backend import GoM8010Backend
from g1stack.hw_drivers.backends.serial_gom8010.config import (
    MAX_MOTORS_PER_PORT,
    GoM8010Options,
    MotorConfig,
    PortConfig,
)
from g1stack.hw_drivers.backends.serial_gom8010.rotor_map import RotorMap, fit_limits
from g1stack.hw_drivers.backends.serial_gom8010.worker import PortStats

__all__ = [
    "MAX_MOTORS_PER_PORT",
    "GoM8010Backend",
    "GoM8010Options",
    "MotorConfig",
    "PortConfig",
    "PortStats",
    "RotorMap",
    "fit_limits",
]

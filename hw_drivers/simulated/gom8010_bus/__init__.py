"""Simulated GO-M8010-6 motors on RS-485 ports: a raw pseudo-terminal per port, shafts driven by a Plant.

Each port is a pty pair (``os.openpty`` + ``tty.setraw`` on the slave). The backend opens the slave — through a
stable symlink, as a ``/dev/serial/by-id/…`` link would be — with pyserial; the device thread reads the master
fds with ``select``, decodes 17-byte command frames with the codec, and answers each command addressed to
one of its ids with a 16-byte reply, as the motor firmware does:

- **FOC** (mode 1) commands are converted rotor → joint side with the motor's mounting (direction, zero offset,
  gear ratio; the formulas are in ``backends/serial_gom8010/rotor_map.py``) and handed to the plant, which applies
  the motor law at every physics step; they are recorded in ``received`` and enable the joint.
- **BRAKE** (mode 0) stops the driver: zero torque (a free shaft here; the real motor's braking is not modelled)
  and disables the joint in ``received``. CALIBRATE (2) is answered but not simulated.
- **Replies** carry the plant's joint state, rotor side, at the moment the command arrived, the motor's current
  mode, a temperature and MError. A real motor's speed estimate and current-based torque are noisy; ``noise_lsb``
  (Gaussian, in quanta of each field: 0.0245 rad/s and 1/256 N·m rotor side) makes them so here, which is what
  lets the backend tell a live motor from a frozen one. The position field is left exact.
- **Broadcast** (id 15) commands reach every motor of the port; nobody answers. Unknown ids get no answer.
- **Bootloader** (the id change of Unitree's motor tool; the frames are in the codec's docstring): a mode-7 command
  (``go.ENTER_BOOT_MODE``, to id 15 or to the motor's id) puts the motor into its bootloader: the driver stops
  (zero torque) and the motor ignores control frames (no reply) until it leaves. In the bootloader, ``FB 01 arg BB``
  gives the motor whose id is arg's low nibble (15: every motor) the id of its high nibble and echoes the 4 bytes;
  ``FB 04 id BB`` or ``FB 03 id BB`` returns that motor to motor mode (BRAKE, answering again). A motor in motor
  mode ignores bootloader frames. ``no_bootloader_joints``: motors whose firmware treats mode 7 as BRAKE and never
  enters the bootloader (so an id change gets no echo). Received bootloader frames go to ``raw_rx``, echoes to
  ``raw_tx``; a change that would give two motors of a port one id is not modelled (left undone, noted in
  ``errors``).

Faults (``device.faults``, shared by every port; change them at any time):

- ``drop_rate``: the command still reaches the motor, the reply is lost.
- ``corrupt_crc_rate``: the reply's CRC is flipped.
- ``delay_s``: the reply is sent that long after the command, without blocking later commands.
- ``stale``: every motor repeats the bytes of its last reply (a hung firmware).
- ``stuck_joints``: a frozen encoder; position and speed stay where they were, the torque reading lives on.
- ``disconnected``: the cable is cut; commands are lost, nothing answers.
- ``disconnected_buses``: the same on those ports only (indices in port order); the others answer on.
- ``motor_error_joints``: MError ``motor_error_code`` in the replies.

Beyond FaultConfig: ``echo_tx`` echoes every received byte back first, as a half-duplex adapter that hears its own
transmitter does; ``unplug(port)`` / ``replug(port)`` remove the pty and its link and bring a new one (the adapter
unplugged: the backend's port fails with EIO and must be reopened); ``tamper`` lets a test rewrite or drop any reply.

Modules: ``motor`` (one motor: mounting, firmware state, its own joint ↔ rotor), ``bus`` (GoM8010Bus: the ptys and
the device thread), ``pair`` (``simulated_pair``, ``pair_for_motors``, ``default_port_split``).
"""

from g1stack.hw_drivers.simulated.gom8010_bus.bus import GoM8010Bus, Tamper
from g1stack.hw_drivers.simulated.gom8010_bus.motor import SPEED_LSB, TORQUE_LSB
from g1stack.hw_drivers.simulated.gom8010_bus.pair import default_port_split, pair_for_motors, simulated_pair

__all__ = [
    "SPEED_LSB",
    "TORQUE_LSB",
    "GoM8010Bus",
    "Tamper",
    "default_port_split",
    "pair_for_motors",
    "simulated_pair",
]

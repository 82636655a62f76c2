"""A simulated Dynamixel bus: X-series servos behind a raw pseudo-terminal, for the unmodified dynamixel_sdk.

The bus is ``os.openpty()`` with the slave in raw mode (``tty.setraw``): the backend opens the slave's path with
``PortHandler`` exactly as it opens /dev/ttyUSB0, and one emulator thread on the master fd parses the SDK's
instruction packets (codecs.dynamixel) and answers with status packets. Implemented instructions: Ping (also
broadcast), Read, Write, Sync Read, Sync Write (no reply) and Reboot; anything else addressed to a servo gets an
Instruction error. Each servo has a 256-byte X-series control table with the real access rules (read-only items,
EEPROM locked while Torque_Enable is 1, Goal_Position within the position limits, ID ≤ 252, Baud_Rate a known
code). A Write to the ID register (7) is answered from the old ID and the servo answers to the new one from then
on; with ``baud_check`` a servo hears only packets sent at the rate of its Baud_Rate register (8), so a Write
there moves it to another rate, as on a real bus (the setup tools' tests use both).

Physics: each servo's firmware position loop is modelled as a PD on its plant joint, saturating at the model's
stall torque ``SERVO_SATURATION_RAD`` from the goal and critically damped for ``SERVO_LINK_INERTIA``; torque off
is a free shaft. Present values come from the plant when a Read or Sync Read asks for them; Realtime_Tick is the
servo's own millisecond clock (wall time, like a real servo: it runs whether or not the test steps the plant).

Faults (``device.faults``, applied per status packet): ``drop_rate`` (no status packet), ``corrupt_crc_rate``
(inverted CRC), ``delay_s`` (the packet is sent that much later, in order, like a USB adapter holding it),
``stale`` (present values and the tick stop updating), ``stuck_joints`` (Present_Position/Velocity freeze),
``disconnected`` (nothing is received or sent), ``motor_error_joints`` (Hardware_Error_Status overload bit and the
alert bit in every status packet; a real servo would also shut down until rebooted, this one keeps driving).

Modules: ``servo`` (one servo's control table and loop figures), ``bus`` (DynamixelBus: the pty, the emulator
thread, instructions and faults), ``pair`` (``simulated_pair``, the default hand servos).
"""

from g1stack.hw_drivers.simulated.dynamixel_bus.bus import DynamixelBus
from g1stack.hw_drivers.simulated.dynamixel_bus.pair import (
    DEX3_STYLE_JOINTS,
    G1_JOINT_MODEL,
    SIM_READ_TIMEOUT_S,
    default_servos,
    simulated_pair,
)
from g1stack.hw_drivers.simulated.dynamixel_bus.servo import (
    SERVO_FRICTION,
    SERVO_LINK_INERTIA,
    SERVO_SATURATION_RAD,
    SimServo,
)

__all__ = [
    "DEX3_STYLE_JOINTS",
    "G1_JOINT_MODEL",
    "SERVO_FRICTION",
    "SERVO_LINK_INERTIA",
    "SERVO_SATURATION_RAD",
    "SIM_READ_TIMEOUT_S",
    "DynamixelBus",
    "SimServo",
    "default_servos",
    "simulated_pair",
]

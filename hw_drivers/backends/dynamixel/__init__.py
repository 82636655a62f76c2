"""Dynamixel X-series servos (Protocol 2.0) on one serial bus, through the unmodified ROBOTIS dynamixel_sdk.

For hands and grippers: joints outside the G1 RobotSpec, declared in the profile's ``extra_joints``.

Bus traffic per control cycle (SDK calls, one packet each way):

- ``write``: one GroupSyncWrite of Goal_Position (116, 4 bytes) to every servo; no servo answers. Torque_Enable
  (64, 1 byte) is sync-written only when a joint changes between passive and driven (see below).
- ``read``: one Sync Read of the 16 bytes 120..135 — Realtime_Tick(120, 2), Moving(122), Moving_Status(123),
  Present_PWM(124, 2), Present_Current(126, 2), Present_Velocity(128, 4), Present_Position(132, 4) — which every
  servo answers with its own status packet. The tick is the servo's millisecond clock: a reply whose tick stops
  advancing is a frozen firmware repeating itself (STALE), which the data alone cannot tell from a still joint.
- every ``slow_poll_s`` (and at once when a servo raises its alert bit): Sync Reads of 64..70 (Torque_Enable …
  Hardware_Error_Status) and of Present_Temperature (146).

The replies are collected with the SDK's ``PacketHandler.rxPacket`` one packet at a time rather than with
``GroupSyncRead.rxPacket``, because the latter gives up at the first missing servo, discards every status error
byte (so the alert bit is lost), and its per-id ``readRx`` swallows the replies of the servos after a silent one.
Before each packet the backend sleeps in ``select()`` on the port until bytes arrive: the SDK's own wait is a busy
loop on a timeout=0 port that holds a core (and the GIL) for the whole round trip.

Commands. A Dynamixel is a position servo with its own PID (Position P/I/D gains in its control table); the
JointCommand's gains cannot be applied per cycle, so they select a behaviour per joint instead:

- ``kp > 0``: track ``q`` — Goal_Position = q. The magnitudes of kp and kd are ignored; ``dq`` and ``tau`` too.
- ``kp == 0 and kd > 0`` (the HAL's damping command): hold — Goal_Position follows the last measured position
  (clamped into the limits), so the servo resists fast motion but yields to a sustained push. This is what
  deactivate(), a rejected (NaN) command and the deploy layer's damping fallback get.
- ``kp == 0 and kd == 0`` (JointCommand.zeros, "passive"): Torque_Enable = 0 — the servo goes limp.

Torque is enabled for every servo at activate() (after each goal has been set to the present position, so nothing
moves) and disabled at deactivate(): a servo has no damping mode, so torque-off *is* its safe state.

Joint ↔ servo: ``q_joint = direction · scale · θ_servo + zero_offset``, θ_servo in rad from the centre tick 2048
(4096 ticks per turn); :mod:`.servo_map`, on the JointMotorMap all motor-bus backends share (``backends/joint_map.py``).

Units (e-Manual X-series control tables): Present_Velocity 0.229 rev/min per unit; Present_Current per model
(2.69 mA for XM430/XM540, 1 mA for XL330); torque is estimated as current × (stall torque / stall current) at the
rated voltage — a linear estimate, poor at low currents where friction and no-load current dominate.

Modules: ``control_table`` (addresses, units, error bits, servo models), ``config`` (the profile's options),
``servo_map`` (joint ↔ servo units), ``backend`` (DynamixelBackend: SDK exchanges, lifecycle, write, read, poll).
"""

from g1stack.hw_drivers.backends.dynamixel.backend import CONFIGURE_TRIES, TICK_STALE_S, DynamixelBackend
from g1stack.hw_drivers.backends.dynamixel.config import DynamixelConfig, ServoConfig
from g1stack.hw_drivers.backends.dynamixel.control_table import (
    ADDR_BAUD_RATE,
    ADDR_CURRENT_LIMIT,
    ADDR_DRIVE_MODE,
    ADDR_FIRMWARE_VERSION,
    ADDR_GOAL_POSITION,
    ADDR_HARDWARE_ERROR_STATUS,
    ADDR_ID,
    ADDR_LED,
    ADDR_MAX_POSITION_LIMIT,
    ADDR_MIN_POSITION_LIMIT,
    ADDR_MODEL_NUMBER,
    ADDR_OPERATING_MODE,
    ADDR_PRESENT_CURRENT,
    ADDR_PRESENT_POSITION,
    ADDR_PRESENT_TEMPERATURE,
    ADDR_PRESENT_VELOCITY,
    ADDR_REALTIME_TICK,
    ADDR_RETURN_DELAY_TIME,
    ADDR_SHUTDOWN,
    ADDR_STATUS_RETURN_LEVEL,
    ADDR_TEMPERATURE_LIMIT,
    ADDR_TORQUE_ENABLE,
    ADDR_VELOCITY_LIMIT,
    CENTRE_TICK,
    EEPROM_END,
    FAST_BLOCK_ADDR,
    FAST_BLOCK_DTYPE,
    FAST_BLOCK_LEN,
    HW_ERROR_ELECTRICAL_SHOCK,
    HW_ERROR_INPUT_VOLTAGE,
    HW_ERROR_MOTOR_ENCODER,
    HW_ERROR_OVERHEATING,
    HW_ERROR_OVERLOAD,
    MODEL_BY_NUMBER,
    MOTOR_ERROR_ALERT,
    MOTOR_ERROR_TORQUE_LOST,
    OPERATING_MODE_POSITION,
    RAD_PER_TICK,
    RAD_S_PER_VELOCITY_UNIT,
    SDK_BAUD_RATES,
    STATUS_BLOCK_ADDR,
    STATUS_BLOCK_LEN,
    STATUS_RETURN_ALL,
    TICK_WRAP,
    TICKS_PER_REV,
    VELOCITY_UNIT_RPM,
    X_SERIES_MODELS,
    ServoModel,
    describe_hardware_error,
)
from g1stack.hw_drivers.backends.dynamixel.servo_map import ServoMap

__all__ = [
    "ADDR_BAUD_RATE",
    "ADDR_CURRENT_LIMIT",
    "ADDR_DRIVE_MODE",
    "ADDR_FIRMWARE_VERSION",
    "ADDR_GOAL_POSITION",
    "ADDR_HARDWARE_ERROR_STATUS",
    "ADDR_ID",
    "ADDR_LED",
    "ADDR_MAX_POSITION_LIMIT",
    "ADDR_MIN_POSITION_LIMIT",
    "ADDR_MODEL_NUMBER",
    "ADDR_OPERATING_MODE",
    "ADDR_PRESENT_CURRENT",
    "ADDR_PRESENT_POSITION",
    "ADDR_PRESENT_TEMPERATURE",
    "ADDR_PRESENT_VELOCITY",
    "ADDR_REALTIME_TICK",
    "ADDR_RETURN_DELAY_TIME",
    "ADDR_SHUTDOWN",
    "ADDR_STATUS_RETURN_LEVEL",
    "ADDR_TEMPERATURE_LIMIT",
    "ADDR_TORQUE_ENABLE",
    "ADDR_VELOCITY_LIMIT",
    "CENTRE_TICK",
    "CONFIGURE_TRIES",
    "EEPROM_END",
    "FAST_BLOCK_ADDR",
    "FAST_BLOCK_DTYPE",
    "FAST_BLOCK_LEN",
    "HW_ERROR_ELECTRICAL_SHOCK",
    "HW_ERROR_INPUT_VOLTAGE",
    "HW_ERROR_MOTOR_ENCODER",
    "HW_ERROR_OVERHEATING",
    "HW_ERROR_OVERLOAD",
    "MODEL_BY_NUMBER",
    "MOTOR_ERROR_ALERT",
    "MOTOR_ERROR_TORQUE_LOST",
    "OPERATING_MODE_POSITION",
    "RAD_PER_TICK",
    "RAD_S_PER_VELOCITY_UNIT",
    "SDK_BAUD_RATES",
    "STATUS_BLOCK_ADDR",
    "STATUS_BLOCK_LEN",
    "STATUS_RETURN_ALL",
    "TICKS_PER_REV",
    "TICK_STALE_S",
    "TICK_WRAP",
    "VELOCITY_UNIT_RPM",
    "X_SERIES_MODELS",
    "DynamixelBackend",
    "DynamixelConfig",
    "ServoConfig",
    "ServoMap",
    "ServoModel",
    "describe_hardware_error",
]

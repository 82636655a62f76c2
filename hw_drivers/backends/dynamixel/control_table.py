"""The X-series control table (Protocol 2.0) and the servo models: addresses, units, the per-cycle read block,
error bits and the SDK's baud rates; facts from the ROBOTIS e-Manual, no I/O."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# -- X-series control table (Protocol 2.0; identical on XL330, XM430, XM540, e-Manual "Control Table") -------------

ADDR_MODEL_NUMBER = 0  # 2 bytes, R
ADDR_FIRMWARE_VERSION = 6  # 1, R
ADDR_ID = 7  # 1, EEPROM
ADDR_BAUD_RATE = 8  # 1, EEPROM: 0=9600, 1=57600, 2=115200, 3=1M, 4=2M, 5=3M, 6=4M
ADDR_RETURN_DELAY_TIME = 9  # 1, EEPROM, 2 µs per unit (factory 250 = 500 µs)
ADDR_DRIVE_MODE = 10  # 1, EEPROM
ADDR_OPERATING_MODE = 11  # 1, EEPROM
ADDR_TEMPERATURE_LIMIT = 31  # 1, EEPROM, °C
ADDR_CURRENT_LIMIT = 38  # 2, EEPROM, current units
ADDR_VELOCITY_LIMIT = 44  # 4, EEPROM, 0.229 rev/min
ADDR_MAX_POSITION_LIMIT = 48  # 4, EEPROM, ticks
ADDR_MIN_POSITION_LIMIT = 52  # 4, EEPROM, ticks
ADDR_SHUTDOWN = 63  # 1, EEPROM: which Hardware_Error_Status bits turn the torque off
EEPROM_END = 64
"""Addresses below this are EEPROM: writable only while Torque_Enable is 0."""
ADDR_TORQUE_ENABLE = 64  # 1
ADDR_LED = 65  # 1
ADDR_STATUS_RETURN_LEVEL = 68  # 1: 0 = answer Ping only, 1 = also Read, 2 = everything
ADDR_HARDWARE_ERROR_STATUS = 70  # 1, R
ADDR_GOAL_POSITION = 116  # 4, ticks
ADDR_REALTIME_TICK = 120  # 2, R, ms, wraps at 32767
ADDR_PRESENT_CURRENT = 126  # 2, R, signed, current units
ADDR_PRESENT_VELOCITY = 128  # 4, R, signed, 0.229 rev/min
ADDR_PRESENT_POSITION = 132  # 4, R, signed, ticks
ADDR_PRESENT_TEMPERATURE = 146  # 1, R, °C

OPERATING_MODE_POSITION = 3
"""Position control, one turn (Goal_Position within Min/Max_Position_Limit). The only mode this backend drives."""
STATUS_RETURN_ALL = 2

FAST_BLOCK_ADDR, FAST_BLOCK_LEN = ADDR_REALTIME_TICK, 16
"""The per-cycle Sync Read: 120..135."""
FAST_BLOCK_DTYPE = np.dtype(
    [("tick", "<u2"), ("moving", "u1"), ("moving_status", "u1"), ("pwm", "<i2"), ("current", "<i2"),
     ("velocity", "<i4"), ("position", "<i4")]
)  # fmt: skip
STATUS_BLOCK_ADDR, STATUS_BLOCK_LEN = ADDR_TORQUE_ENABLE, 7
"""The slow-poll Sync Read: Torque_Enable(64) … Hardware_Error_Status(70)."""

TICKS_PER_REV = 4096
CENTRE_TICK = 2048
RAD_PER_TICK = 2.0 * math.pi / TICKS_PER_REV
VELOCITY_UNIT_RPM = 0.229
RAD_S_PER_VELOCITY_UNIT = VELOCITY_UNIT_RPM * 2.0 * math.pi / 60.0
TICK_WRAP = 32768
"""Realtime_Tick counts 0..32767 ms."""

# Hardware_Error_Status (70) bits (e-Manual "Shutdown(63)"): the low byte of RobotState.motor_error.
HW_ERROR_INPUT_VOLTAGE = 0x01
HW_ERROR_OVERHEATING = 0x04
HW_ERROR_MOTOR_ENCODER = 0x08
HW_ERROR_ELECTRICAL_SHOCK = 0x10
HW_ERROR_OVERLOAD = 0x20
# Bits this backend adds above the servo's own byte.
MOTOR_ERROR_ALERT = 0x100
"""The servo's status packets carry the alert bit (0x80); the low byte holds Hardware_Error_Status once polled."""
MOTOR_ERROR_TORQUE_LOST = 0x200
"""A poll found Torque_Enable = 0 on a servo that should be driven (it rebooted: brown-out, or a shutdown)."""

SDK_BAUD_RATES = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000, 921600, 1000000, 1152000,
                  2000000, 2500000, 3000000, 3500000, 4000000)  # fmt: skip
"""The rates ``PortHandler.setBaudRate`` accepts (dynamixel_sdk 4.1.0 ``getCFlagBaud``); any other returns False."""


@dataclass(frozen=True)
class ServoModel:
    """Facts of one X-series model. Source: the model's e-Manual page (``source``), specifications and control
    table; stall figures at the recommended voltage."""

    name: str
    model_number: int
    """Model_Number (address 0)."""
    current_unit_a: float
    """A per unit of Present_Current / Goal_Current / Current_Limit."""
    stall_torque_nm: float
    stall_current_a: float
    rated_voltage_v: float
    no_load_speed_rpm: float
    source: str

    @property
    def torque_per_amp(self) -> float:
        """Output-shaft N·m per A, estimated as stall torque / stall current."""
        return self.stall_torque_nm / self.stall_current_a

    @property
    def torque_per_unit(self) -> float:
        """Output-shaft N·m per Present_Current unit (linear estimate)."""
        return self.current_unit_a * self.torque_per_amp

    @property
    def no_load_speed_rad_s(self) -> float:
        return self.no_load_speed_rpm * 2.0 * math.pi / 60.0


X_SERIES_MODELS: dict[str, ServoModel] = {
    m.name: m
    for m in (
        # 4.1 N·m at 12 V, 2.3 A; 46 rev/min; Present_Current 2.69 mA.
        ServoModel("xm430-w350", 1020, 2.69e-3, 4.1, 2.3, 12.0, 46.0, "https://emanual.robotis.com/docs/en/dxl/x/xm430-w350/"),
        # 10.6 N·m at 12 V, 4.4 A (2.409 N·m/A); 30 rev/min; 2.69 mA.
        ServoModel("xm540-w270", 1120, 2.69e-3, 10.6, 4.4, 12.0, 30.0, "https://emanual.robotis.com/docs/en/dxl/x/xm540-w270/"),
        # 0.52 N·m at 5 V, 1.47 A; 103 rev/min; 1 mA.
        ServoModel("xl330-m288", 1200, 1.0e-3, 0.52, 1.47, 5.0, 103.0, "https://emanual.robotis.com/docs/en/dxl/x/xl330-m288/"),
        # 0.215 N·m at 5 V, 1.47 A; 383 rev/min; 1 mA.
        ServoModel("xl330-m077", 1190, 1.0e-3, 0.215, 1.47, 5.0, 383.0, "https://emanual.robotis.com/docs/en/dxl/x/xl330-m077/"),
    )
}  # fmt: skip
MODEL_BY_NUMBER = {m.model_number: m for m in X_SERIES_MODELS.values()}


def describe_hardware_error(bits: int) -> str:
    """Hardware_Error_Status bits in words (e-Manual, Shutdown(63))."""
    names = [(HW_ERROR_INPUT_VOLTAGE, "input voltage"), (HW_ERROR_OVERHEATING, "overheating"),
             (HW_ERROR_MOTOR_ENCODER, "motor encoder"), (HW_ERROR_ELECTRICAL_SHOCK, "electrical shock"),
             (HW_ERROR_OVERLOAD, "overload")]  # fmt: skip
    found = [name for bit, name in names if bits & bit]
    return ", ".join(found) if found else "unknown bits"

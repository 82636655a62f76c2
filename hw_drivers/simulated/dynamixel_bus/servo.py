"""One simulated X-series servo: its 256-byte control table (factory values, access rules) and the figures of
the simulated firmware's position loop."""

from __future__ import annotations

from dataclasses import dataclass, field

from g1stack.hw_drivers.backends import dynamixel as dxl

TABLE_SIZE = 256
"""Control-table bytes simulated per servo (the XM series has indirect data up to 661; not simulated)."""
READ_ONLY = frozenset(range(0, 7)) | {69, 70} | frozenset(range(120, 148))
"""Model number/information, firmware, Registered_Instruction, Hardware_Error_Status and the Present values."""
OPERATING_MODES = frozenset({0, 1, 3, 4, 5, 16})
BAUD_CODES = {9600: 0, 57600: 1, 115200: 2, 1_000_000: 3, 2_000_000: 4, 3_000_000: 5, 4_000_000: 6}
FIRMWARE_VERSION = 46
AMBIENT_C = 32

SERVO_SATURATION_RAD = 0.1
"""The simulated position loop reaches stall torque at this goal error, rad (servo side)."""
SERVO_LINK_INERTIA = 1e-3
"""kg·m² of a finger link behind its servo: the default plant's inertia and the inertia the loop is damped for."""
SERVO_FRICTION = 0.01
"""Viscous friction of the default plant, N·m·s/rad."""


@dataclass(eq=False)
class SimServo:
    """One simulated servo: its control table and where it sits in the plant and the command log."""

    config: dxl.ServoConfig
    model: dxl.ServoModel
    log_index: int
    table: bytearray = field(default_factory=lambda: bytearray(TABLE_SIZE))

    @property
    def id(self) -> int:
        """The ID the servo answers to: its ID register (7), which a Write may change (EEPROM, torque off)."""
        return self.table[dxl.ADDR_ID]

    def u8(self, address: int) -> int:
        return self.table[address]

    def i32(self, address: int) -> int:
        return int.from_bytes(self.table[address : address + 4], "little", signed=True)

    def put(self, address: int, value: int, size: int) -> None:
        self.table[address : address + size] = int(value).to_bytes(size, "little", signed=value < 0)

    @property
    def torque_on(self) -> bool:
        return self.table[dxl.ADDR_TORQUE_ENABLE] == 1

    def factory_table(self, baudrate: int) -> None:
        m = self.model
        self.put(dxl.ADDR_MODEL_NUMBER, m.model_number, 2)
        self.put(dxl.ADDR_FIRMWARE_VERSION, FIRMWARE_VERSION, 1)
        self.put(dxl.ADDR_ID, self.config.id, 1)
        self.put(dxl.ADDR_BAUD_RATE, BAUD_CODES.get(baudrate, 3), 1)
        self.put(dxl.ADDR_RETURN_DELAY_TIME, 0, 1)  # 0, as a deployment should set it (factory: 250 = 500 µs)
        self.put(dxl.ADDR_OPERATING_MODE, dxl.OPERATING_MODE_POSITION, 1)
        self.put(12, 255, 1)  # Secondary (Shadow) ID: none
        self.put(13, 2, 1)  # Protocol Type 2.0
        self.put(24, 10, 4)  # Moving Threshold, 0.229 rev/min
        self.put(dxl.ADDR_TEMPERATURE_LIMIT, 70 if m.current_unit_a == 1e-3 else 80, 1)
        self.put(32, round(m.rated_voltage_v * 14), 2)  # Max/Min Voltage Limit, 0.1 V
        self.put(34, round(m.rated_voltage_v * 7), 2)
        self.put(36, 885, 2)  # PWM Limit
        self.put(dxl.ADDR_CURRENT_LIMIT, min(2047, round(m.stall_current_a / m.current_unit_a)), 2)
        self.put(dxl.ADDR_VELOCITY_LIMIT, round(m.no_load_speed_rpm / dxl.VELOCITY_UNIT_RPM), 4)
        self.put(dxl.ADDR_MAX_POSITION_LIMIT, 4095, 4)
        self.put(dxl.ADDR_MIN_POSITION_LIMIT, 0, 4)
        self.put(dxl.ADDR_SHUTDOWN, 52, 1)  # overheating, electrical shock, overload
        self.put(dxl.ADDR_STATUS_RETURN_LEVEL, dxl.STATUS_RETURN_ALL, 1)
        self.put(84, 800, 2)  # Position P Gain (not used by the simulated loop; there to be read)
        self.put(dxl.ADDR_GOAL_POSITION, dxl.CENTRE_TICK, 4)
        self.put(dxl.ADDR_PRESENT_POSITION, dxl.CENTRE_TICK, 4)
        self.put(144, round(m.rated_voltage_v * 10), 2)  # Present Input Voltage, 0.1 V
        self.put(dxl.ADDR_PRESENT_TEMPERATURE, AMBIENT_C, 1)

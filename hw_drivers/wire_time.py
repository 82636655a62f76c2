"""Wire time of one control cycle, from a backend's hardware profile: the floor no host can go below.

One cycle is one ``write()`` + ``read()`` of every joint. Per bus, the time its frames occupy the wire:

- **CAN** (``can``): per motor, the 8-byte MIT command and the motor's reply (6 bytes plain, 8 bytes AK / Damiao:
  ``REPLY_LENGTH`` of its reply layout), each :func:`frame_bits` long, at the profile's ``bitrate``. Stuff bits are
  not counted (up to ~20 % more), nor the motors' turnaround.
- **RS-485** (``serial``): per motor on a port, the 17-byte command and the 16-byte reply at the port's
  ``baudrate``, 10 bits a byte (8N1), half duplex. The motors' turnaround is not counted.
- **Dynamixel** (``dynamixel``): one Sync Write of Goal_Position (4 bytes per servo, 14 + 5 n bytes), one Sync Read
  instruction of the per-cycle block (14 + n bytes) and one status packet per servo (11 + 16 bytes), at the
  profile's ``baudrate``, 10 bits a byte. Byte stuffing and Return_Delay_Time (0 on a tuned bus; factory 500 µs
  per servo) are not counted.
- **composite**: each part's buses.

:func:`cycle_wire_time_us` is the cycle's floor: the busiest bus when the buses run in parallel, their sum when a
backend runs them one after the other (``parallel_ports: false``, a composite with ``parallel: false``; a sequential
composite of CAN parts still sends to every bus before it reads any, so there the busiest bus is the tighter floor).
"""

from __future__ import annotations

from g1stack.hw_drivers.base import HardwareBackend
from g1stack.hw_drivers.types import HardwareError

BITS_PER_BYTE_8N1 = 10
"""Start bit, 8 data bits, stop bit."""
DXL_SYNC_OVERHEAD = 14
"""Bytes of a Protocol 2.0 Sync instruction besides its per-servo data: header 4, id 1, length 2, instruction 1,
address 2, data length 2, CRC 2."""
DXL_STATUS_OVERHEAD = 11
"""Bytes of a Protocol 2.0 status packet besides its data: header 4, id 1, length 2, instruction 1, error 1,
CRC 2."""
DXL_GOAL_BYTES = 4
"""Goal_Position, written every cycle."""


def frame_bits(dlc: int) -> int:
    """Bits of a classic-CAN data frame with an 11-bit id and ``dlc`` data bytes, interframe space included, stuff
    bits not: SOF 1 + id 11 + RTR/IDE/r0 3 + DLC 4 + data 8·dlc + CRC 15 + delimiters/ACK/EOF 1+2+7 + IFS 3."""
    return 47 + 8 * dlc


def bus_wire_times_us(backend: HardwareBackend) -> list[tuple[str, int, float]]:
    """Per bus of ``backend`` (in ``buses()`` order): (label, motors, µs its frames occupy the wire per cycle)."""
    from g1stack.hw_drivers.backends.can_mit import REPLY_LENGTH, CanMitBackend, resolve_layout
    from g1stack.hw_drivers.backends.composite import CompositeBackend
    from g1stack.hw_drivers.backends.dynamixel import FAST_BLOCK_LEN, DynamixelBackend
    from g1stack.hw_drivers.backends.serial_gom8010 import GoM8010Backend
    from g1stack.hw_drivers.codecs import gom8010
    from g1stack.hw_drivers.codecs import mit_can as mit

    if isinstance(backend, CompositeBackend):
        return [row for part in backend.parts for row in bus_wire_times_us(part)]
    if isinstance(backend, CanMitBackend):
        can = backend.config
        bits = sum(
            frame_bits(mit.COMMAND_SIZE) + frame_bits(REPLY_LENGTH[resolve_layout(m, mit.motor_ranges(m.model))])
            for m in can.motors
        )
        return [(f"can:{can.channel}", len(can.motors), bits / can.bitrate * 1e6)]
    if isinstance(backend, GoM8010Backend):
        per_motor = (gom8010.COMMAND_SIZE + gom8010.REPLY_SIZE) * BITS_PER_BYTE_8N1
        return [
            (f"serial:{p.device}", len(p.motors), len(p.motors) * per_motor / p.baudrate * 1e6)
            for p in backend.options.ports
        ]
    if isinstance(backend, DynamixelBackend):
        dxl = backend.config
        n = len(dxl.servos)
        sync_write = DXL_SYNC_OVERHEAD + n * (1 + DXL_GOAL_BYTES)
        sync_read = DXL_SYNC_OVERHEAD + n + n * (DXL_STATUS_OVERHEAD + FAST_BLOCK_LEN)
        label = backend.buses()[0][0]
        return [(label, n, (sync_write + sync_read) * BITS_PER_BYTE_8N1 / dxl.baudrate * 1e6)]
    raise HardwareError(f"wire time: no wire model for {type(backend).__name__}")


def runs_buses_in_parallel(backend: HardwareBackend) -> bool:
    """Whether ``backend``'s buses run at once (a cycle waits for the busiest) or one after the other."""
    from g1stack.hw_drivers.backends.composite import CompositeBackend
    from g1stack.hw_drivers.backends.serial_gom8010 import GoM8010Backend

    if isinstance(backend, CompositeBackend):
        return backend.parallel and all(runs_buses_in_parallel(p) for p in backend.parts)
    if isinstance(backend, GoM8010Backend):
        return backend.options.parallel_ports
    return True


def cycle_wire_time_us(backend: HardwareBackend) -> float:
    """The wire-time floor of one cycle of ``backend``, µs: busiest bus in parallel, sum in sequence."""
    times = [t for _, _, t in bus_wire_times_us(backend)]
    return max(times) if runs_buses_in_parallel(backend) else sum(times)


__all__ = ["bus_wire_times_us", "cycle_wire_time_us", "frame_bits", "runs_buses_in_parallel"]

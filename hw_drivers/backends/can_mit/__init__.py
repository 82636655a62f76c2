"""CAN backend: MIT-protocol motors (bgkatz firmware, CubeMars AK, Damiao DM) over python-can.

One command frame per motor per ``write()``; every motor answers every frame with one reply, and ``read()``
collects those replies from the bus receive queue (one receive path: no Notifier thread). Frames are built and
parsed by :mod:`g1stack.hw_drivers.codecs.mit_can`; this module owns the joint ↔ motor mapping, the bus, the
per-motor bookkeeping and the fault detection.

Joint ↔ motor, per motor (d = direction ±1, q0 = zero_offset rad joint side, g = gear_ratio motor turns per joint
turn; τ_joint = d·g·τ_motor follows from power balance, τ·ω equal on both sides; the formulas are the JointMotorMap's
of ``backends/joint_map.py``, shared with the serial and Dynamixel backends)::

    p_m  = d·(q − q0)·g          q   = d·p_m/g + q0
    v_m  = d·dq·g                dq  = d·v_m/g
    t_m  = d·tau/g               tau = d·g·t_m
    kp_m = kp/g²                 kd_m = kd/g²

The gains: the motor applies t_m = kp_m·(p*_m − p_m) = kp_m·d·g·(q* − q); on the joint that is
τ = d·g·t_m = kp_m·g²·(q* − q), so kp_joint = g²·kp_motor (and kd likewise, with v_m = d·g·dq).

Detection on replies. MIT frames carry no checksum of their own (CAN's 15-bit CRC guards the wire and the
controller drops bad frames, which python-can may report as error frames: counted in ``health.crc_errors``).
What the backend can detect: a reply on an unexpected (arbitration id, byte-0 id) pair (``malformed_frames``,
unattributed; that motor then times out), a wrong length for the motor's layout, a position code at the edge of
the motor's range (saturated: the true position is unknown), a position outside the joint's limits by more than
``position_margin`` (a corrupted field or a wrong zero offset), byte-identical repeats of the previous reply
(a frozen motor, ``stale_on_repeat``) and missing replies (TIMEOUT). What it cannot detect: a corrupted value that
still lands in the plausible range, or a reply that answers an earlier command (the protocol has no sequence
number: a reply that misses its read is discarded if it is still queued when the next command goes out, but one
that arrives during the next read is indistinguishable from the answer to the next command, so a motor that
answers consistently late shows TIMEOUT when the delay starts and then a state that lags by the delay; counting
frames cannot help, since "delayed" and "one reply lost" look alike without a sequence number).

Modules: ``config`` (the profile's options: bus, motors, layouts), ``addressing`` (reply layouts and the reply-key
table), ``backend`` (CanMitBackend: tables, lifecycle, write, read and fault detection).
"""

from g1stack.hw_drivers.backends.can_mit.addressing import reply_id_byte, reply_keys, resolve_layout
from g1stack.hw_drivers.backends.can_mit.backend import CanMitBackend
from g1stack.hw_drivers.backends.can_mit.config import (
    AK_TEMP_RANGE,
    DAMIAO_ENABLED,
    DAMIAO_FAULT_MIN,
    MAX_STANDARD_ID,
    MOTOR_DISABLED_WHILE_ACTIVE,
    REPLY_LAYOUTS,
    REPLY_LENGTH,
    CanMitConfig,
    MotorConfig,
)
from g1stack.hw_drivers.backends.joint_map import joint_to_motor, motor_to_joint

__all__ = [
    "AK_TEMP_RANGE",
    "DAMIAO_ENABLED",
    "DAMIAO_FAULT_MIN",
    "MAX_STANDARD_ID",
    "MOTOR_DISABLED_WHILE_ACTIVE",
    "REPLY_LAYOUTS",
    "REPLY_LENGTH",
    "CanMitBackend",
    "CanMitConfig",
    "MotorConfig",
    "joint_to_motor",
    "motor_to_joint",
    "reply_id_byte",
    "reply_keys",
    "resolve_layout",
]

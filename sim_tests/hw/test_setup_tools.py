"""The motor-bus set-up tools (`g1stack hw scan|set-id|set-baud|calibrate`) against the simulated devices.

Dynamixel: the simulated X-series bus on a pty, with ``baud_check`` (a servo hears only its Baud_Rate register's
rate) so that scans across rates and set-baud behave as on a real bus. GO-M8010-6: simulated motors on ptys. CAN:
simulated MIT motors on python-can's virtual bus. Every refusal's message is asserted, and that nothing was
written (servo registers, the profile's bytes) or sent.
"""

from __future__ import annotations

import json
import textwrap
from collections.abc import Iterator
from pathlib import Path

import pytest
from dynamixel_sdk import COMM_SUCCESS, PacketHandler, PortHandler

from g1stack.cli import main
from g1stack.hw_drivers.backends import dynamixel as dxl
from g1stack.hw_drivers.backends.serial_gom8010 import MotorConfig
from g1stack.hw_drivers.codecs import gom8010 as go
from g1stack.hw_drivers.plant import JointSpacePlant
from g1stack.hw_drivers.profile import load_profile
from g1stack.hw_drivers.setup import ids, scan
from g1stack.hw_drivers.setup.calibrate import PlantHand, calibrate_profile
from g1stack.hw_drivers.simulated.can_motors import simulated_pair as can_pair
from g1stack.hw_drivers.simulated.dynamixel_bus import DynamixelBus
from g1stack.hw_drivers.simulated.dynamixel_bus import simulated_pair as dynamixel_pair
from g1stack.hw_drivers.simulated.gom8010_bus import GoM8010Bus
from g1stack.hw_drivers.simulated.pair import SimPair
from g1stack.hw_drivers.types import HardwareError

DXL_IDS = (1, 2, 3, 4, 5, 6, 7, 11, 12, 13, 14, 15, 16, 17)
FAST = 4_000_000


def error_of(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    """Run the CLI, expect the one-line refusal (exit 2), return its message."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "g1stack: error: " in err, err
    return err.split("g1stack: error: ", 1)[1].strip()


# -- Dynamixel ----------------------------------------------------------------------------------------------------


@pytest.fixture
def dxl_bus() -> Iterator[DynamixelBus]:
    pair = dynamixel_pair(baud_check=True)
    try:
        yield pair.device
    finally:
        pair.close()
    assert pair.device.stats["handler_errors"] == 0, pair.device.last_error


def registers(bus: DynamixelBus, address: int) -> dict[str, int]:
    return {s.config.joint: s.u8(address) for s in bus.servos}


def sdk_write1(bus: DynamixelBus, servo_id: int, address: int, value: int) -> None:
    port = PortHandler(bus.port)
    assert port.setBaudRate(FAST)
    try:
        assert PacketHandler(2.0).write1ByteTxRx(port, servo_id, address, value)[0] == COMM_SUCCESS
    finally:
        port.closePort()


def test_scan_dynamixel_finds_every_servo_at_its_rate_only(dxl_bus, capsys) -> None:
    argv = ["hw", "scan", "--bus", "dynamixel", "--port", dxl_bus.port, "--baud", "57600", "--baud", "4000000"]
    assert main([*argv, "--json"]) == 0
    captured = capsys.readouterr()
    found = json.loads(captured.out)["found"]
    assert [f["id"] for f in found] == list(DXL_IDS)
    assert {(f["model"], f["baudrate"]) for f in found} == {("xl330-m288", FAST)}
    assert "[1/2]" in captured.err and "0 servo(s) at 57600 baud" in captured.err  # the progress lines


def test_scan_dynamixel_where_nothing_answers_is_refused(dxl_bus, capsys) -> None:
    message = error_of(capsys, ["hw", "scan", "--bus", "dynamixel", "--port", dxl_bus.port, "--baud", "57600"])
    assert message.startswith(f"dynamixel: no servo answered a broadcast ping on {dxl_bus.port} at 57600 baud")


def test_set_id_moves_the_servo_to_its_new_id(dxl_bus, capsys) -> None:
    sdk_write1(dxl_bus, 3, dxl.ADDR_TORQUE_ENABLE, 1)  # torque on: set-id must turn it off before the EEPROM write
    argv = ["hw", "set-id", "--bus", "dynamixel", "--port", dxl_bus.port, "--baud", str(FAST), "--id", "3"]
    assert main([*argv, "--new-id", "30"]) == 0
    assert capsys.readouterr().out.strip() == f"{dxl_bus.port}: xl330-m288 id 3 → id 30 (confirmed by ping)"
    servo = next(s for s in dxl_bus.servos if s.config.joint == "left_hand_thumb_2_joint")
    assert servo.u8(dxl.ADDR_ID) == 30 and not servo.torque_on
    assert [f.id for f in scan.scan_dynamixel(dxl_bus.port, [FAST])] == sorted({*DXL_IDS} - {3} | {30})


def test_an_id_write_is_answered_from_the_old_id_byte_for_byte(dxl_bus) -> None:
    """Write(ID = 30) to servo 3: the status packet comes from id 3; the servo answers to 30 from then on; at another
    rate (baud_check) it hears nothing."""
    import serial

    from g1stack.hw_drivers.codecs import dynamixel as proto

    def exchange(packet: bytes, baudrate: int = FAST) -> bytes:
        with serial.Serial(dxl_bus.port, baudrate=baudrate, timeout=0.2) as ser:
            ser.write(packet)
            return ser.read(11 if packet[7] == proto.Instruction.WRITE else 14)

    write = proto.encode_instruction(3, proto.Instruction.WRITE, bytes([dxl.ADDR_ID, 0, 30]))
    assert write == bytes.fromhex("ff ff fd 00 03 06 00 03 07 00 1e") + write[-2:]
    assert exchange(write) == proto.encode_status(3, proto.StatusError.NONE)
    ping_30 = proto.encode_instruction(30, proto.Instruction.PING)
    assert exchange(ping_30) == proto.encode_status(30, 0, bytes([0xB0, 0x04, 46]))  # model 1200, firmware 46
    assert exchange(ping_30, 57600) == b""
    bad = proto.encode_instruction(30, proto.Instruction.WRITE, bytes([dxl.ADDR_ID, 0, 253]))
    assert exchange(bad) == proto.encode_status(30, proto.StatusError.DATA_RANGE)


def test_set_id_refusals_write_nothing(dxl_bus, capsys) -> None:
    sdk_write1(dxl_bus, 3, dxl.ADDR_TORQUE_ENABLE, 1)
    before_ids, before_torque = registers(dxl_bus, dxl.ADDR_ID), registers(dxl_bus, dxl.ADDR_TORQUE_ENABLE)
    base = ["hw", "set-id", "--bus", "dynamixel", "--port", dxl_bus.port, "--baud", str(FAST)]
    assert error_of(capsys, [*base, "--id", "3", "--new-id", "1"]) == (
        f"dynamixel: id 1 is already taken on {dxl_bus.port} by a xl330-m288; nothing was written (two servos with "
        "one id garble each other's replies: choose a free id)"
    )
    assert error_of(capsys, [*base, "--id", "9", "--new-id", "20"]) == (
        f"dynamixel: no servo answers at id 9 on {dxl_bus.port} at {FAST} baud; nothing was written "
        "(`g1stack hw scan --bus dynamixel` lists the ids and rates that answer)"
    )
    assert error_of(capsys, [*base, "--id", "3", "--new-id", "253"]) == (
        "dynamixel: id 253 outside 0–252 (253–255 are reserved; 254 is broadcast)"
    )
    assert error_of(capsys, [*base.copy()[:-2], "--baud", "57600", "--id", "3", "--new-id", "20"]).startswith(
        f"dynamixel: no servo answers at id 3 on {dxl_bus.port} at 57600 baud"
    )
    assert registers(dxl_bus, dxl.ADDR_ID) == before_ids
    assert registers(dxl_bus, dxl.ADDR_TORQUE_ENABLE) == before_torque  # not even the torque was touched


def test_set_baud_moves_the_servo_to_its_new_rate(dxl_bus, capsys) -> None:
    argv = ["hw", "set-baud", "--bus", "dynamixel", "--port", dxl_bus.port, "--baud", str(FAST), "--id", "5"]
    assert main([*argv, "--new-baud", "1000000"]) == 0
    assert (
        capsys.readouterr().out.strip() == f"{dxl_bus.port}: xl330-m288 4000000 baud → 1000000 baud (confirmed by ping)"
    )
    assert [(f.id, f.baudrate) for f in scan.scan_dynamixel(dxl_bus.port, [1_000_000])] == [(5, 1_000_000)]
    assert 5 not in [f.id for f in scan.scan_dynamixel(dxl_bus.port, [FAST])]


def test_set_baud_refusals_write_nothing(dxl_bus, capsys) -> None:
    before = registers(dxl_bus, dxl.ADDR_BAUD_RATE)
    base = ["hw", "set-baud", "--bus", "dynamixel", "--port", dxl_bus.port, "--baud", str(FAST)]
    assert error_of(capsys, [*base, "--id", "5", "--new-baud", "250000"]) == (
        "dynamixel: 250000 baud has no Baud_Rate code; X-series rates: 9600, 57600, 115200, 1000000, 2000000, "
        "3000000, 4000000"
    )
    assert error_of(capsys, [*base, "--id", "8", "--new-baud", "57600"]).startswith(
        f"dynamixel: no servo answers at id 8 on {dxl_bus.port} at {FAST} baud; nothing was written"
    )
    assert registers(dxl_bus, dxl.ADDR_BAUD_RATE) == before


# -- GO-M8010-6 ---------------------------------------------------------------------------------------------------

GO_JOINTS = ("left_hip_pitch_joint", "left_hip_roll_joint", "left_knee_joint")


@pytest.fixture
def go_bus() -> Iterator[GoM8010Bus]:
    plant = JointSpacePlant(GO_JOINTS)
    bus = GoM8010Bus(plant, [[MotorConfig(joint=n, id=k * 2, zero_offset=0.0) for k, n in enumerate(GO_JOINTS)]],
                     record_raw=256)  # fmt: skip
    bus.start()
    try:
        yield bus
    finally:
        bus.stop()
    assert bus.errors == []


def test_scan_gom8010_finds_the_motors_and_leaves_them_braked(go_bus, capsys) -> None:
    argv = ["hw", "scan", "--bus", "gom8010", "--port", go_bus.paths[0], "--ids", "0-6", "--json"]
    assert main(argv) == 0
    captured = capsys.readouterr()
    found = json.loads(captured.out)["found"]
    assert [(f["id"], f["model"]) for f in found] == [(0, "GO-M8010-6"), (2, "GO-M8010-6"), (4, "GO-M8010-6")]
    assert all(f["detail"].startswith("mode BRAKE, 35 °C") for f in found)
    assert "[7/7]" in captured.err
    assert not go_bus.received.enabled.any()  # BRAKE only: no motor was driven


def test_scan_gom8010_where_nothing_answers_is_refused(go_bus, capsys) -> None:
    go_bus.faults.disconnected = True
    message = error_of(capsys, ["hw", "scan", "--bus", "gom8010", "--port", go_bus.paths[0], "--ids", "0-2"])
    assert message == (
        f"gom8010: no motor answered on {go_bus.paths[0]} (ids 0–2, 4000000 baud). Check the motors' power, the "
        "RS-485 A/B wiring and that the adapter is the one on this bus"
    )


def test_gom8010_set_baud_is_refused_without_sending(go_bus, capsys) -> None:
    argv = ["hw", "set-baud", "--bus", "gom8010", "--port", go_bus.paths[0], "--id", "0", "--new-baud", "1000000"]
    assert error_of(capsys, argv) == (
        "gom8010: set-baud cannot be done over the bus: its link runs at a fixed 4,000,000 baud (8N1) and no frame of "
        "its protocol changes that; nothing was sent"
    )
    assert list(go_bus.raw_rx) == []  # not one frame reached the bus


GO_IDS = {0: GO_JOINTS[0], 2: GO_JOINTS[1], 4: GO_JOINTS[2]}
ENTER_BOOT = bytes.fromhex("FE EE 7F 00 00 00 00 00 00 00 00 00 00 00 00 6F 9A")  # mode 7 to id 15 (codec tests)
LEAVE_BOOT = [bytes((0xFB, op, i, 0xBB)) for i in range(15) for op in (0x04, 0x03)]  # swmotor, ids 0–14


def go_set_id(bus: GoM8010Bus, old: int, new: int, lines: list[str] | None = None) -> ids.Change:
    """set-id on the simulated bus, its waits shortened (the bus answers at once) and its timeouts lengthened (the
    device is a Python thread on a shared machine)."""
    return ids.gom8010_set_id(bus.paths[0], old, new, boot_wait_s=0.02, echo_timeout_s=0.2, scan_timeout_s=0.05,
                              progress=(lines if lines is not None else []).append)  # fmt: skip


def go_scan(bus: GoM8010Bus) -> list[int]:
    return [f.id for f in scan.scan_gom8010(bus.paths[0], timeout_s=0.05)]


def not_scan_frames(bus: GoM8010Bus) -> list[bytes]:
    """Every frame the bus received other than the scans' BRAKE probes (mode 0, zeros, to ids 0–14)."""
    probes = {go.encode_command(i, go.GoMode.BRAKE, q=0, dq=0, tau=0, kp=0, kd=0).frame for i in range(15)}
    return [frame for _port, frame in bus.raw_rx if frame not in probes]


def test_gom8010_set_id_moves_the_motor_through_its_bootloader(go_bus) -> None:
    assert go_scan(go_bus) == [0, 2, 4]
    go_bus.raw_rx.clear()
    lines: list[str] = []
    change = go_set_id(go_bus, 2, 7, lines)
    port = go_bus.paths[0]
    assert change.line() == f"{port}: GO-M8010-6 id 2 → id 7 (confirmed by scan)"
    assert go_bus.motor_ids() == {0: GO_JOINTS[0], 4: GO_JOINTS[2], 7: GO_JOINTS[1]}  # the same motor, its new id
    assert go_bus.in_bootloader() == []
    # Byte for byte, between the two scans: enter (mode 7 to id 15), FB 01 (7 << 4 | 2 = 0x72) BB, swmotor × 15.
    assert not_scan_frames(go_bus) == [ENTER_BOOT, bytes.fromhex("FB 01 72 BB"), *LEAVE_BOOT]
    assert sum(len(f) == 17 for _p, f in go_bus.raw_rx) == 1 + 15 + 15  # enter, and one scan before and after
    assert bytes.fromhex("FB 01 72 BB") in [f for _p, f in go_bus.raw_tx]  # the motor's echo
    assert go_scan(go_bus) == [0, 4, 7]
    assert [line.split(":")[0] for line in lines] == [f"[{k}/5] {port}" for k in range(1, 6)]
    assert "change id 2 → 7" in lines[2]
    assert not go_bus.received.enabled.any()  # brake probes and the bootloader only: no motor was driven


@pytest.mark.parametrize(("old", "new", "scanned", "expected"), [
    (0, 4, True, "gom8010: id 4 is already taken on {port}; no bootloader frame was sent (two motors with one id "
     "garble each other's replies: choose a free id)"),
    (5, 6, True, "gom8010: no motor answers at id 5 on {port} (ids that answer: [0, 2, 4]); no bootloader frame was "
     "sent (`g1stack hw scan --bus gom8010` lists the ids that answer)"),
    (16, 3, False, "gom8010: id 16 outside 0–14 (15 is the broadcast id); nothing was sent"),
    (2, -1, False, "gom8010: new id -1 outside 0–14 (15 is the broadcast id); nothing was sent"),
    (2, 2, False, "gom8010: the motor already has id 2; nothing to do"),
    (15, 3, False, "gom8010: id 15 is the broadcast id: a change from 15 would give every motor on the bus the new "
     "id (Unitree's tool warns: use with caution); connect the one motor and give its id; nothing was sent"),
    (2, 15, False, "gom8010: new id 15 is the broadcast id: a change from 15 would give every motor on the bus the "
     "new id (Unitree's tool warns: use with caution); connect the one motor and give its id; nothing was sent"),
])  # fmt: skip
def test_gom8010_set_id_refusals_change_nothing(go_bus, old, new, scanned, expected) -> None:
    with pytest.raises(HardwareError) as info:
        go_set_id(go_bus, old, new)
    assert str(info.value) == expected.format(port=go_bus.paths[0])
    assert go_bus.motor_ids() == GO_IDS and go_bus.in_bootloader() == []
    assert not_scan_frames(go_bus) == []  # no bootloader frame, ever
    assert len(go_bus.raw_rx) == (15 if scanned else 0)  # the checks that need the bus scanned it, once


def test_gom8010_set_id_without_an_echo_fails_and_leaves_no_motor_in_its_bootloader(go_bus) -> None:
    go_bus.no_bootloader_joints = {GO_JOINTS[1]}  # id 2 treats mode 7 as BRAKE: it never hears the id change
    with pytest.raises(HardwareError) as info:
        go_set_id(go_bus, 2, 7)
    assert str(info.value) == (
        f"gom8010: set-id 2 → 7 on {go_bus.paths[0]} failed at step 3/5 (change id): the motor at id 2 did not echo "
        "fb 01 72 bb within 200 ms (no motor in its bootloader has that id); the leave-bootloader frames were sent to "
        "ids 0–14 (`g1stack hw scan --bus gom8010` shows the ids now)"
    )
    assert not_scan_frames(go_bus) == [ENTER_BOOT, bytes.fromhex("FB 01 72 BB"), *LEAVE_BOOT]
    assert go_bus.in_bootloader() == [] and go_bus.motor_ids() == GO_IDS
    assert go_scan(go_bus) == [0, 2, 4]  # every motor answers again


@pytest.mark.parametrize("bootloader", [True, False])
def test_gom8010_set_id_through_an_adapter_that_hears_itself(bootloader) -> None:
    """A half-duplex adapter hands back each frame it sends: its copy of FB 01 … BB is not the motor's echo."""
    plant = JointSpacePlant(GO_JOINTS[:2])
    bus = GoM8010Bus(plant, [[MotorConfig(joint=GO_JOINTS[0], id=1), MotorConfig(joint=GO_JOINTS[1], id=3)]],
                     echo_tx=True, record_raw=256)  # fmt: skip
    bus.no_bootloader_joints = set() if bootloader else {GO_JOINTS[0]}
    bus.start()
    try:
        if bootloader:
            assert go_set_id(bus, 1, 9).after == "id 9"
            assert bus.motor_ids() == {3: GO_JOINTS[1], 9: GO_JOINTS[0]}
        else:
            with pytest.raises(
                HardwareError, match=r"failed at step 3/5 \(change id\): the motor at id 1 did not echo"
            ):
                go_set_id(bus, 1, 9)
            assert bus.motor_ids() == {1: GO_JOINTS[0], 3: GO_JOINTS[1]}
        assert bus.in_bootloader() == []
    finally:
        bus.stop()
    assert bus.errors == []


def test_gom8010_bootloader_motors_ignore_control_frames(go_bus) -> None:
    """The simulated firmware: after mode 7 to id 15 no motor answers or moves; FB 01 echoes from the bootloader
    only; swmotor brings each motor back."""
    import serial

    change = bytes.fromhex("FB 01 54 BB")  # 4 → 5
    foc = go.encode_command(0, go.GoMode.FOC, q=1.0, dq=0.0, tau=0.5, kp=1.0, kd=0.1).frame
    with serial.Serial(go_bus.paths[0], baudrate=FAST, timeout=0.2) as ser:
        ser.write(change)  # in motor mode: ignored
        assert ser.read(4) == b""
        ser.write(ENTER_BOOT)
        ser.write(foc)
        assert ser.read(16) == b""  # no reply to a control frame
        assert go_bus.in_bootloader() == [0, 2, 4] and not go_bus.received.enabled.any()
        ser.write(change)
        assert ser.read(4) == change
        for frame in LEAVE_BOOT[:2] + LEAVE_BOOT[8:12]:  # ids 0, 4, 5
            ser.write(frame)
        ser.write(foc)
        assert len(ser.read(16)) == 16  # id 0 is back in motor mode and answers
    assert go_bus.in_bootloader() == [2]
    assert go_bus.motor_ids() == {0: GO_JOINTS[0], 2: GO_JOINTS[1], 5: GO_JOINTS[2]}
    assert go_bus.received.enabled[0]
    assert go_bus.bad_frames == 0


# -- CAN ----------------------------------------------------------------------------------------------------------

CAN_JOINTS = ("left_knee_joint", "left_ankle_pitch_joint", "left_wrist_pitch_joint")  # AK10-9, DM8009, DM4310


@pytest.fixture
def can_motors() -> Iterator[SimPair]:
    pair = can_pair(joint_names=CAN_JOINTS, plant=JointSpacePlant(CAN_JOINTS))
    try:
        yield pair
    finally:
        pair.close()
    assert pair.device.errors == []


def test_scan_can_finds_the_motors_without_enabling_them(can_motors, capsys) -> None:
    channel = can_motors.notes["channel"]
    argv = ["hw", "scan", "--bus", "can", "--interface", "virtual", "--port", channel, "--ids", "1-24", "--json"]
    assert main(argv) == 0
    found = json.loads(capsys.readouterr().out)["found"]
    # can_id = G1 joint index + 1: knee 4, ankle pitch 5, wrist pitch 21; AK replies on the host id, Damiao on 0x80+id
    assert [(f["id"], f["detail"]) for f in found] == [
        (4, "replies on id 0x000"), (5, "replies on id 0x085"), (21, "replies on id 0x095")]  # fmt: skip
    assert found[2]["model"] == "Damiao (ERR|ID byte)"  # id 21's reply byte 0 is ERR<<4 | (21 & 0xF)
    assert not can_motors.device.enabled.any()


def test_scan_can_where_nothing_answers_is_refused(can_motors, capsys) -> None:
    channel = can_motors.notes["channel"]
    argv = ["hw", "scan", "--bus", "can", "--interface", "virtual", "--port", channel, "--ids", "40-42"]
    assert error_of(capsys, argv) == (
        f"can: no motor answered on virtual channel {channel!r} (ids 40–42). Check the motors' power, the bitrate "
        "(`ip -details link show`), the 120 Ω termination and CAN-H/CAN-L wiring"
    )


def test_scan_ids_must_parse(capsys) -> None:
    argv = ["hw", "scan", "--bus", "can", "--interface", "virtual", "--port", "x", "--ids", "5-1"]
    assert error_of(capsys, argv) == "--ids '5-1': expected ids and ranges like 1-7,11,0x20"
    with pytest.raises(HardwareError, match=r"ids \[15\] outside 0–14"):
        scan.scan_gom8010("/dev/null", [15])


# -- calibrate ----------------------------------------------------------------------------------------------------

HAND = ("left_hand_thumb_1_joint", "left_hand_index_0_joint")
MOUNTED = {HAND[0]: 0.3, HAND[1]: -0.2}
"""Where the simulated servos really sit: the zero offsets calibration must find."""


@pytest.fixture
def hand_bus() -> Iterator[SimPair]:
    servos = [
        {"joint": HAND[0], "id": 1, "model": "xl330-m288", "zero_offset": MOUNTED[HAND[0]]},
        {"joint": HAND[1], "id": 2, "model": "xl330-m288", "direction": -1, "zero_offset": MOUNTED[HAND[1]]},
    ]
    pair = dynamixel_pair(joint_names=HAND, servos=servos)
    try:
        yield pair
    finally:
        pair.close()


def hand_profile(tmp_path: Path, port: str) -> Path:
    path = tmp_path / "hands.yaml"
    path.write_text(
        textwrap.dedent(f"""\
        # two fingers of a hand (a comment the calibration must keep)
        backend: dynamixel
        joints: [{HAND[0]}, {HAND[1]}]
        extra_joints:
          {HAND[0]}: {{lower: -0.7243, upper: 1.0472, velocity: 10.8, effort: 0.52}}   # from the URDF
          {HAND[1]}: {{lower: -1.5708, upper: 0.0, velocity: 10.8, effort: 0.52}}
        timing: {{read_timeout_s: 0.02}}
        options:
          device: {port}
          baudrate: 4000000
          servos:
            - {{joint: {HAND[0]}, id: 1, model: xl330-m288, direction: 1, zero_offset: 0.0}}
            - {{joint: {HAND[1]}, id: 2, model: xl330-m288, direction: -1, zero_offset: 0.0}}
        """)
    )
    return path


def sweeping_hand(pair: SimPair, lo_hi: dict[str, tuple[float, float]] | None = None) -> PlantHand:
    return PlantHand(pair.plant, zero=dict.fromkeys(HAND, 0.0),
                     sweep_to=lo_hi or {HAND[0]: (-0.6, 0.9), HAND[1]: (-1.4, -0.1)})  # fmt: skip


def test_calibrate_writes_zero_offsets_and_ranges_in_place(hand_bus, tmp_path) -> None:
    path = hand_profile(tmp_path, hand_bus.notes["port"])
    before = path.read_text()
    result = calibrate_profile(path, sweeping_hand(hand_bus))
    tick = dxl.RAD_PER_TICK
    by_joint = {r.joint: r for r in result.joints}
    for joint, offset in MOUNTED.items():
        assert by_joint[joint].new_offset == pytest.approx(offset, abs=tick)
    assert by_joint[HAND[0]].lower == pytest.approx(-0.6, abs=tick) and by_joint[HAND[0]].upper == pytest.approx(
        0.9, abs=tick
    )
    assert by_joint[HAND[1]].lower == pytest.approx(-1.4, abs=tick) and by_joint[HAND[1]].upper == pytest.approx(
        0.0, abs=tick
    )
    assert result.written and result.kept_layout
    after = path.read_text()
    assert "# two fingers of a hand" in after and "# from the URDF" in after  # comments kept
    changed = [line for line in result.diff.splitlines() if line.startswith(("-", "+")) and line[1:2] not in "-+"]
    assert len(changed) == 8  # 2 extra_joints lines and 2 servo lines, each - and +
    profile = load_profile(path)
    assert profile.limits.lower[0] == pytest.approx(-0.6, abs=tick)
    servos = {s["joint"]: s for s in profile.options["servos"]}
    assert servos[HAND[0]]["zero_offset"] == pytest.approx(0.3, abs=tick)
    assert before != after


def test_calibrated_profile_reads_the_true_angle(hand_bus, tmp_path) -> None:
    """After calibration the backend reports the plant's angle (the joint's true position)."""
    from g1stack.hw_drivers.registry import open_backend

    path = hand_profile(tmp_path, hand_bus.notes["port"])
    calibrate_profile(path, sweeping_hand(hand_bus))
    hand = sweeping_hand(hand_bus)
    hand._set(HAND[0], 0.5)
    hand._set(HAND[1], -0.7)
    backend = open_backend(str(path))
    try:
        backend.configure()
        assert backend.read().q == pytest.approx([0.5, -0.7], abs=2 * dxl.RAD_PER_TICK)
    finally:
        backend.close()


def test_calibrate_dry_run_shows_the_diff_and_writes_nothing(hand_bus, tmp_path) -> None:
    path = hand_profile(tmp_path, hand_bus.notes["port"])
    before = path.read_bytes()
    result = calibrate_profile(path, sweeping_hand(hand_bus), dry_run=True)
    assert not result.written and path.read_bytes() == before
    assert f"--- {path} (now)" in result.diff and "+    - {joint: left_hand_thumb_1_joint" in result.diff
    assert calibrate_profile(path, sweeping_hand(hand_bus), confirm=lambda diff: False).written is False
    assert path.read_bytes() == before


def test_calibrate_refuses_a_joint_that_barely_moved(hand_bus, tmp_path) -> None:
    path = hand_profile(tmp_path, hand_bus.notes["port"])
    before = path.read_bytes()
    still = sweeping_hand(hand_bus, {HAND[0]: (0.0, 0.01), HAND[1]: (-1.4, -0.1)})
    with pytest.raises(HardwareError) as info:
        calibrate_profile(path, still)
    assert str(info.value).startswith(f"calibrate: nothing was written: {HAND[0]} barely moved (range 0.01") and str(
        info.value
    ).endswith("rad < 0.05): move it to both ends of its range")
    assert path.read_bytes() == before


def test_calibrate_refuses_a_profile_that_does_not_parse(tmp_path, capsys) -> None:
    path = tmp_path / "broken.yaml"
    path.write_text("backend: dynamixel\noptions: {servos: [\n")
    before = path.read_bytes()
    message = error_of(capsys, ["hw", "calibrate", "--profile", str(path), "--yes"])
    assert message.startswith(f"profile {path} is not valid YAML: ")
    assert path.read_bytes() == before
    sim = tmp_path / "sim.yaml"
    sim.write_text("backend: sim\n")
    assert error_of(capsys, ["hw", "calibrate", "--profile", str(sim)]) == (
        f"calibrate: {sim} is a 'sim' profile; calibrate edits the motor table of a dynamixel, serial, can profile"
    )


def test_calibrate_refuses_a_bus_that_does_not_answer(hand_bus, tmp_path, capsys) -> None:
    path = hand_profile(tmp_path, hand_bus.notes["port"])
    before = path.read_bytes()
    hand_bus.device.faults.disconnected = True
    message = error_of(capsys, ["hw", "calibrate", "--profile", str(path), "--yes"])
    assert message.startswith(
        f"dynamixel: on {hand_bus.notes['port']} at 4000000 baud: servo id 1 ({HAND[0]}) does not answer a ping"
    ), message
    assert path.read_bytes() == before


def test_calibrate_from_the_command_line_with_a_person_at_the_keyboard(hand_bus, tmp_path, capsys, monkeypatch) -> None:
    """The interactive path: each prompt is answered by moving the simulated joints, as a person would."""
    import time

    hand = sweeping_hand(hand_bus)
    prompts = []

    def person(prompt: str) -> str:
        prompts.append(prompt)
        joint = prompt.split(":", 1)[0]
        if "zero pose" in prompt:
            hand._set(joint, 0.0)
        elif "both ends" in prompt:  # runs while the tool reads every 20 ms
            for q in (*hand.sweep_to[joint], 0.0):
                hand._set(joint, q)
                time.sleep(0.25)
        return "y"

    monkeypatch.setattr("builtins.input", person)
    path = hand_profile(tmp_path, hand_bus.notes["port"])
    assert main(["hw", "calibrate", "--profile", str(path), "--joints", HAND[0]]) == 0
    out = capsys.readouterr().out
    assert prompts == [
        f"{HAND[0]}: hold it at its zero pose (+0.000 rad in the robot model), then press Enter. ",
        f"{HAND[0]}: move it slowly to both ends of its range, then press Enter. ",
        f"Write these changes to {path}? [y/N] ",
    ]
    assert f"--- {path} (now)" in out and out.rstrip().endswith(f"{path}: written")
    servos = {s["joint"]: s for s in load_profile(path).options["servos"]}
    assert servos[HAND[0]]["zero_offset"] == pytest.approx(0.3, abs=dxl.RAD_PER_TICK)
    assert servos[HAND[1]]["zero_offset"] == 0.0  # not asked for
    assert load_profile(path).limits.upper[0] == pytest.approx(0.9, abs=dxl.RAD_PER_TICK)


# GO-M8010-6 profile with G1 joints: the robot model's limits stay, the sweep is checked against them.


def go_profile(tmp_path: Path, bus: GoM8010Bus) -> Path:
    motors = "\n".join(f"        - {{joint: {n}, id: {2 * k}, direction: 1, zero_offset: 0.0, gear_ratio: 6.33}}"
                       for k, n in enumerate(GO_JOINTS))  # fmt: skip
    path = tmp_path / "legs.yaml"
    path.write_text(
        f"backend: serial\njoints: [{', '.join(GO_JOINTS)}]\ntiming: {{read_timeout_s: 0.05}}\noptions:\n"
        f"  reply_timeout_s: 0.02\n  ports:\n    - device: {bus.paths[0]}\n      motors:\n{motors}\n"
    )
    return path


def test_calibrate_gom8010_offsets_and_the_model_limit_refusal(go_bus, tmp_path) -> None:
    path = go_profile(tmp_path, go_bus)
    # The motors are mounted at zero_offset 0 in the simulation; the user's zero pose is the plant at +0.2 rad on
    # every joint (a joint 0.2 rad off), so the calibrated offsets are -0.2 (rotor side quantum ~3e-5 rad).
    zero = dict.fromkeys(GO_JOINTS, 0.2)
    sweep = {"left_hip_pitch_joint": (-0.5, 0.8), "left_hip_roll_joint": (-0.3, 0.4), "left_knee_joint": (0.2, 2.0)}
    result = calibrate_profile(path, PlantHand(go_bus.plant, zero=zero, sweep_to=sweep, steps=5))
    assert [r.new_offset for r in result.joints] == pytest.approx([-0.2] * 3, abs=1e-3)
    assert result.joints[2].lower == pytest.approx(0.0, abs=1e-3) and result.joints[2].upper == pytest.approx(
        1.8, abs=1e-3
    )
    assert "extra_joints" not in path.read_text()  # G1 joints keep the model's limits
    assert "zero_offset: -0.2," in path.read_text()
    # The knee (limits -0.087…2.88 rad) taken to -0.4: past its limit, refused, the profile stays as it was.
    before = path.read_bytes()
    sweep["left_knee_joint"] = (-0.2, 1.0)
    with pytest.raises(HardwareError) as info:
        calibrate_profile(
            path, PlantHand(go_bus.plant, zero=zero, sweep_to=sweep, steps=5), joints=("left_knee_joint",)
        )
    assert str(info.value).startswith(
        "calibrate: nothing was written: left_knee_joint moved past its limit: measured [-0.4000, +0.8000] rad, the "
        "robot model allows [-0.0873, +2.8798] (± 0.05); check the motor's direction and the zero pose"
    ), info.value
    assert path.read_bytes() == before
    assert not go_bus.received.enabled.any()  # calibrate never enables a motor


def test_calibrate_can_motor_offsets(can_motors, tmp_path) -> None:
    """A CAN profile's options.motors entries get their zero_offset; the model joints' ranges are checked only."""
    rows = "\n".join(
        f"    - {{joint: {m.joint}, can_id: {m.can_id}, model: {m.model}, direction: {m.direction:+d}, "
        f"zero_offset: 0.0, gear_ratio: {m.gear_ratio}, reply_id: {m.reply_id if m.reply_id is not None else 'null'}}}"
        for m in can_motors.notes["motors"]
    )
    path = tmp_path / "can.yaml"
    # 50 ms to answer: the simulated motors' thread shares two cores with the rest of the suite, and what is
    # tested here is the offsets, not the bus timing (15 ms missed the first reply now and then under load).
    path.write_text(
        f"backend: can\njoints: [{', '.join(CAN_JOINTS)}]\ntiming: {{read_timeout_s: 0.05}}\noptions:\n"
        f"  interface: virtual\n  channel: {can_motors.notes['channel']}\n  motors:\n{rows}\n"
    )
    zero = {"left_knee_joint": 0.5, "left_ankle_pitch_joint": -0.1, "left_wrist_pitch_joint": 0.05}
    sweep = {
        "left_knee_joint": (0.4, 2.0),
        "left_ankle_pitch_joint": (-0.5, 0.3),
        "left_wrist_pitch_joint": (-1.0, 1.0),
    }
    result = calibrate_profile(path, PlantHand(can_motors.plant, zero=zero, sweep_to=sweep, steps=5))
    assert [r.new_offset for r in result.joints] == pytest.approx([-z for z in zero.values()], abs=2e-3)
    assert [m["zero_offset"] for m in load_profile(path).options["motors"]] == pytest.approx(
        [-z for z in zero.values()], abs=2e-3
    )
    assert not can_motors.device.enabled.any()  # configured, polled, never in motor mode


def test_gom8010_set_id_from_the_command_line(go_bus, capsys) -> None:
    # The command's own waits (2 s in the bootloader, as Unitree's tool waits): the one end-to-end run of them.
    port = go_bus.paths[0]
    code = main(["hw", "set-id", "--bus", "gom8010", "--port", port, "--id", "4", "--new-id", "9"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert captured.out.strip().endswith(f"{port}: GO-M8010-6 id 4 → id 9 (confirmed by scan)")
    assert go_bus.motor_ids() == {0: GO_JOINTS[0], 2: GO_JOINTS[1], 9: GO_JOINTS[2]}
    assert go_bus.in_bootloader() == []
    assert error_of(capsys, ["hw", "set-id", "--bus", "gom8010", "--port", port, "--id", "2", "--new-id", "0"]) == (
        f"gom8010: id 0 is already taken on {port}; no bootloader frame was sent (two motors with one id garble "
        "each other's replies: choose a free id)"
    )

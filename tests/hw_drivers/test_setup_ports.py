"""`g1stack hw find-port` (listing, diff, refusals) and the in-place profile edit the calibration writes with."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from g1stack.cli import main
from g1stack.hw_drivers.setup import ports
from g1stack.hw_drivers.setup.profile_edit import Edit, apply_edits
from g1stack.hw_drivers.types import HardwareError

BY_ID = "/dev/serial/by-id/usb-FTDI_USB__-__Serial_Converter_FT4TCT2M-if00-port0"
BEFORE = f"serial /dev/ttyS0\nserial /dev/ttyUSB0 {BY_ID}\nserial /dev/ttyACM0\ncan can0\n"


def listing(tmp_path: Path, name: str, text: str) -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def error_of(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    assert main(argv) == 2
    return capsys.readouterr().err.split("g1stack: error: ", 1)[1].strip()


def test_find_port_names_the_port_that_disappeared(tmp_path, capsys) -> None:
    after = BEFORE.replace(f"serial /dev/ttyUSB0 {BY_ID}\n", "")
    argv = ["hw", "find-port", "--before", listing(tmp_path, "b", BEFORE), "--after", listing(tmp_path, "a", after)]
    assert main(argv) == 0
    assert capsys.readouterr().out.strip() == (
        f"The device's port is /dev/ttyUSB0 (serial, disappeared). Its stable name, for a profile: {BY_ID}\n"
        "Plug it back in."
    )
    assert main([*argv, "--json"]) == 0
    answer = json.loads(capsys.readouterr().out)
    assert answer == {
        "kind": "serial",
        "name": "/dev/ttyUSB0",
        "aliases": [BY_ID],
        "change": "disappeared",
        "use": BY_ID,
    }


def test_find_port_names_a_can_interface_that_appeared(tmp_path, capsys) -> None:
    after = BEFORE + "can can1\n"
    argv = ["hw", "find-port", "--before", listing(tmp_path, "b", BEFORE), "--after", listing(tmp_path, "a", after)]
    assert main(argv) == 0
    assert capsys.readouterr().out.strip() == "The device's port is can1 (can, appeared)."


def test_find_port_refusals(tmp_path, capsys) -> None:
    b = listing(tmp_path, "b", BEFORE)
    assert error_of(capsys, ["hw", "find-port", "--before", b, "--after", b]) == (
        "find-port: no port appeared or disappeared between the two listings. Was the device already unplugged, or "
        "is its driver missing (see `dmesg | tail`; CAN adapters need `ip link` set up)?"
    )
    several = listing(tmp_path, "a", BEFORE.replace("serial /dev/ttyACM0\n", "") + "can can1\n")
    assert error_of(capsys, ["hw", "find-port", "--before", b, "--after", several]) == (
        "find-port: 2 ports changed (/dev/ttyACM0 (disappeared), can1 (appeared)); change one device at a time and "
        "try again"
    )
    bad = listing(tmp_path, "bad", "usb /dev/ttyUSB0\n")
    assert error_of(capsys, ["hw", "find-port", "--before", b, "--after", bad]) == (
        f"{bad}:1: expected 'serial NAME [ALIAS …]' or 'can NAME' (as `g1stack hw find-port --list` prints), got "
        "'usb /dev/ttyUSB0'"
    )
    assert error_of(capsys, ["hw", "find-port", "--before", b]) == (
        "find-port: --before and --after go together (two listings to compare)"
    )
    missing = str(tmp_path / "nope")
    assert error_of(capsys, ["hw", "find-port", "--before", b, "--after", missing]) == (
        f"find-port: listing {missing} does not exist (write one with `g1stack hw find-port --list`)"
    )


def test_find_port_interactive_asks_then_diffs() -> None:
    snapshots = iter([ports.parse_listing(BEFORE, "b"), ports.parse_listing(BEFORE.replace("can can0\n", ""), "a")])
    asked, said = [], []
    port, how = ports.find_port_interactive(snapshot=lambda: next(snapshots), ask=asked.append, say=said.append,
                                            settle_s=0.0)  # fmt: skip
    assert (port.name, how) == ("can0", "disappeared")
    assert asked == ["Unplug the device's USB cable (or plug it in, if it is out), then press Enter. "]
    assert said == ["4 port(s) now: can0, /dev/ttyACM0, /dev/ttyS0, /dev/ttyUSB0"]


def test_listing_round_trips_and_can_ports_come_from_sysfs(tmp_path) -> None:
    parsed = ports.parse_listing(BEFORE + "# a comment\n\n", "x")
    assert ports.parse_listing("\n".join(p.line() for p in parsed), "y") == parsed
    for name, kind in (("can0", "280"), ("eth0", "1"), ("vcan0", "280")):
        (tmp_path / name).mkdir()
        (tmp_path / name / "type").write_text(kind + "\n")
    assert [p.name for p in ports.can_ports(tmp_path)] == ["can0", "vcan0"]
    assert main(["hw", "find-port", "--list"]) == 0  # this machine's ports: whatever they are, listed without error


# -- profile_edit -------------------------------------------------------------------------------------------------

PROFILE = """\
backend: serial   # a comment
options:
  ports:
    - device: /dev/ttyUSB0
      motors:
        - {joint: left_knee_joint, id: 3, direction: 1, zero_offset: 0.0, gear_ratio: 6.33}
        - {joint: left_hip_pitch_joint, id: 0, direction: -1, gear_ratio: 6.33}
"""


def test_apply_edits_changes_only_the_numbers_on_their_lines() -> None:
    result = apply_edits(PROFILE, [Edit(("motor", "left_knee_joint"), "zero_offset", -0.12345),
                                   Edit(("motor", "left_hip_pitch_joint"), "zero_offset", 0.5)], "p")  # fmt: skip
    assert result.kept_layout
    assert result.text == PROFILE.replace("zero_offset: 0.0,", "zero_offset: -0.1235,").replace(
        "direction: -1, gear_ratio: 6.33}", "direction: -1, gear_ratio: 6.33, zero_offset: 0.5}"
    )


def test_apply_edits_falls_back_to_a_full_dump_for_other_layouts() -> None:
    block = "backend: dynamixel\noptions:\n  servos:\n    - joint: a_joint\n      id: 1\n      zero_offset: 0.0\n"
    result = apply_edits(block, [Edit(("motor", "a_joint"), "zero_offset", 0.25)], "p")
    assert not result.kept_layout
    assert yaml.safe_load(result.text)["options"]["servos"][0]["zero_offset"] == 0.25
    with pytest.raises(HardwareError, match="p is not valid YAML"):
        apply_edits("a: [", [], "p")

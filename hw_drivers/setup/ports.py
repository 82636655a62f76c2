"""``g1stack hw find-port``: which serial or CAN port a device appears on, by unplugging it (LeRobot's way).

List the ports, ask the user to unplug (or plug in) the device, list them again, and diff. Serial ports are the
USB/ACM/UART ttys pyserial's ``comports()`` finds, each with its ``/dev/serial/by-id/…`` aliases (one device is one
port, whichever names it has; the by-id name survives re-plugging and is the one to put in a profile). CAN ports are
the network interfaces of type ARPHRD_CAN (280) in /sys/class/net (can0, vcan0, slcan0 …).

A listing is one port a line, ``KIND NAME [ALIAS …]`` (what ``find-port --list`` prints), so the diff can also be
taken from two saved listings (``--before FILE --after FILE``) without anyone at the keyboard.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from g1stack.hw_drivers.types import HardwareError

ARPHRD_CAN = 280
"""/sys/class/net/IFACE/type of a CAN interface (linux/if_arp.h)."""
BY_ID = Path("/dev/serial/by-id")


@dataclass(frozen=True, order=True)
class Port:
    """One port: ``kind`` "serial" or "can", its ``name`` (device path or interface) and other names for it."""

    kind: str
    name: str
    aliases: tuple[str, ...] = ()
    description: str = ""

    def line(self) -> str:
        """The listing line: ``KIND NAME [ALIAS …]``."""
        return " ".join((self.kind, self.name, *self.aliases))

    @property
    def best_name(self) -> str:
        """The name to put in a profile: the stable by-id alias when there is one."""
        return next((a for a in self.aliases if a.startswith(str(BY_ID))), self.name)


def serial_ports() -> list[Port]:
    """The serial ports present now (pyserial's comports, with their /dev/serial/by-id aliases)."""
    from serial.tools import list_ports

    aliases: dict[str, list[str]] = {}
    if BY_ID.is_dir():
        for link in sorted(BY_ID.iterdir()):
            aliases.setdefault(os.path.realpath(link), []).append(str(link))
    ports = []
    for info in list_ports.comports():
        real = os.path.realpath(info.device)
        ports.append(Port("serial", info.device, tuple(aliases.get(real, ())), info.description or ""))
    return ports


def can_ports(net: Path = Path("/sys/class/net")) -> list[Port]:
    """The CAN network interfaces present now (type ARPHRD_CAN), up or down."""
    ports = []
    if net.is_dir():
        for iface in sorted(net.iterdir()):
            try:
                kind = int((iface / "type").read_text().strip())
            except (OSError, ValueError):
                continue
            if kind == ARPHRD_CAN:
                ports.append(Port("can", iface.name))
    return ports


def list_ports() -> list[Port]:
    """Every serial and CAN port present now, sorted."""
    return sorted(serial_ports() + can_ports())


def parse_listing(text: str, where: str) -> list[Port]:
    """Ports from a listing (``KIND NAME [ALIAS …]`` per line; ``#`` comments and blank lines ignored)."""
    ports = []
    for number, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        words = line.split()
        if words[0] not in ("serial", "can") or len(words) < 2:
            raise HardwareError(
                f"{where}:{number}: expected 'serial NAME [ALIAS …]' or 'can NAME' (as `g1stack hw find-port --list`"
                f" prints), got {raw.strip()!r}"
            )
        ports.append(Port(words[0], words[1], tuple(words[2:])))
    return sorted(ports)


def read_listing(path: str | os.PathLike[str]) -> list[Port]:
    p = Path(path)
    if not p.is_file():
        raise HardwareError(f"find-port: listing {p} does not exist (write one with `g1stack hw find-port --list`)")
    return parse_listing(p.read_text(), str(p))


@dataclass(frozen=True)
class PortChange:
    """What differs between two listings."""

    removed: tuple[Port, ...]
    added: tuple[Port, ...]

    def the_port(self) -> tuple[Port, str]:
        """The one port that changed and how ("disappeared" or "appeared"); HardwareError if none or several."""
        changes = [(p, "disappeared") for p in self.removed] + [(p, "appeared") for p in self.added]
        if not changes:
            raise HardwareError(
                "find-port: no port appeared or disappeared between the two listings. Was the device already "
                "unplugged, or is its driver missing (see `dmesg | tail`; CAN adapters need `ip link` set up)?"
            )
        if len(changes) > 1:
            listed = ", ".join(f"{p.name} ({how})" for p, how in changes)
            raise HardwareError(
                f"find-port: {len(changes)} ports changed ({listed}); change one device at a time and try again"
            )
        return changes[0]


def diff_ports(before: list[Port], after: list[Port]) -> PortChange:
    """Ports in ``before`` but not ``after`` (removed) and the reverse (added), compared by kind and name."""
    key_before = {(p.kind, p.name): p for p in before}
    key_after = {(p.kind, p.name): p for p in after}
    removed = tuple(sorted(p for k, p in key_before.items() if k not in key_after))
    added = tuple(sorted(p for k, p in key_after.items() if k not in key_before))
    return PortChange(removed, added)


def find_port_interactive(
    *,
    snapshot: Callable[[], list[Port]] = list_ports,
    ask: Callable[[str], str] = input,
    say: Callable[[str], None] = print,
    settle_s: float = 0.5,
) -> tuple[Port, str]:
    """List, ask the user to unplug (or plug in) the device, list again, and name the one port that changed."""
    before = snapshot()
    say(f"{len(before)} port(s) now: " + (", ".join(p.name for p in before) or "none"))
    ask("Unplug the device's USB cable (or plug it in, if it is out), then press Enter. ")
    time.sleep(settle_s)  # the kernel removes the tty and its by-id link a moment after the cable
    port, how = diff_ports(before, snapshot()).the_port()
    return port, how


def describe(port: Port, how: str) -> str:
    """The answer, in words."""
    text = f"The device's port is {port.name} ({port.kind}, {how})."
    if port.best_name != port.name:
        text += f" Its stable name, for a profile: {port.best_name}"
    if how == "disappeared":
        text += "\nPlug it back in."
    return text

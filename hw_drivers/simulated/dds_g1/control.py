"""The peer's control loops on its stdin: the JSON control channel of DdsG1Device, and the server's console."""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from typing import Any

from g1stack.hw_drivers.simulated.dds_g1.peer import G1Peer
from g1stack.hw_drivers.types import HardwareError


def _stdio_control(proto_out: Any) -> Callable[[G1Peer], None]:
    """The control loop: a JSON request per line on stdin, a JSON reply per line on ``proto_out``; EOF stops."""

    def loop(peer: G1Peer) -> None:
        for line in sys.stdin:
            line = line.strip()
            if not line:
                continue
            try:
                reply = peer.handle(json.loads(line))
            except Exception as exc:  # a bad request must not kill the robot
                reply = {"ok": False, "error": repr(exc)}
            proto_out.write(json.dumps(reply) + "\n")
            proto_out.flush()
        peer.stop()  # stdin closed: the parent is gone or done with us

    return loop


def _console_control(peer: G1Peer) -> None:
    """The server's console: one command per line on stdin (remote_input.CONSOLE_HELP); EOF leaves it running."""
    from g1stack.hw_drivers.simulated.remote_input import CONSOLE_HELP, PRESS_S, RemoteInputError

    for line in sys.stdin:
        words = line.split()
        if not words:
            continue
        verb, rest = words[0].lower(), words[1:]
        try:
            if verb in ("quit", "exit", "q"):
                peer.stop()
                return
            elif verb == "help":
                print(CONSOLE_HELP, file=sys.stderr, flush=True)
            elif verb == "press" and 1 <= len(rest) <= 2:
                peer.remote.press(rest[0], float(rest[1]) if len(rest) == 2 else PRESS_S)
            elif verb == "hold" and len(rest) == 1:
                peer.remote.hold(rest[0])
            elif verb == "release" and not rest:
                peer.remote.release()
            elif verb == "stick" and len(rest) == 2:
                peer.remote.stick(rest[0], float(rest[1]))
            elif verb == "band" and len(rest) == 1 and rest[0] in ("on", "off"):
                peer.set_band(rest[0] == "on")
            elif verb == "status" and not rest:
                pelvis = peer.pelvis()
                with peer._lock:
                    stats = dict(peer.stats)
                height = "n/a" if pelvis["height"] is None else f"{pelvis['height']:.3f} m"
                tilt = "n/a" if pelvis["tilt_deg"] is None else f"{pelvis['tilt_deg']:.1f}°"
                band = peer.plant.band_enabled if peer.hold == "band" else None
                print(f"t {peer.plant.time:.2f} s  pelvis {height}  tilt {tilt}  hold {peer.hold}"
                      f"{'' if band is None else ' (band on)' if band else ' (band released)'}  "
                      f"LowState_ {stats['lowstate_published']}  LowCmd_ applied {stats['lowcmd_applied']}"
                      f" (crc rejected {stats['lowcmd_crc_rejected']})", file=sys.stderr, flush=True)  # fmt: skip
            else:
                print(f"? {line.strip()!r}; `help` lists the commands", file=sys.stderr, flush=True)
        except (RemoteInputError, HardwareError, ValueError) as exc:
            print(f"refused: {exc}", file=sys.stderr, flush=True)

"""Feeds a :class:`~g1stack.sim.view.recording.Recording` from a running deploy daemon, on its own thread.

It asks the daemon's control socket for ``view`` (deploy.view_feed: the rows since its last call) at ``rate_hz``
on one persistent connection, and for ``view-info`` at the start and whenever another policy is loaded. Everything
runs in the view's process: the daemon only copies a few rows per request on its control thread, never on the
policy tick or the command writer. A daemon that is not there yet, or goes away, is waited for; the view says so.
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import numpy as np

from g1stack.sampler import SamplerThread
from g1stack.sim.view.recording import Recording, ViewEvent


def _array(values: Any, width: int | None = None) -> np.ndarray:
    """JSON lists with null → float64 arrays with NaN."""
    array = np.array(values if values is not None else [], dtype=object)
    out = np.where(array == None, np.nan, array).astype(np.float64)  # noqa: E711 - elementwise None test
    return out.reshape(-1, width) if width is not None else out


def event_text(event: dict[str, Any]) -> tuple[str, str]:
    """(kind, one line) of a daemon event dict."""
    kind = str(event.get("kind", "event"))
    if kind == "transition":
        text = f"{event.get('source')} → {event.get('target')} ({event.get('op')} by {event.get('cause')})"
        if event.get("reason"):
            text += f": {event['reason']}"
    elif kind == "safety":
        text = f"safety {event.get('trigger')} ({event.get('action')}): {event.get('reason', '')}"
    else:
        text = f"{kind}: {event.get('reason', '')}"
    return kind, text


class DaemonFeed(SamplerThread):
    """Polls the daemon at ``socket_path`` (None: the default socket) into :attr:`recording` (made at the first
    ``view-info``: its joints are the daemon's backend joints). :attr:`status` says what it is doing, for the view."""

    def __init__(self, socket_path: str | Path | None = None, *, rate_hz: float = 30.0, capacity: int = 30_000) -> None:
        from g1stack.deploy.control_api import ControlClient

        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        super().__init__(1.0 / float(rate_hz), "view-daemon-feed")
        self.client = ControlClient(socket_path, timeout=2.0)
        self.capacity = int(capacity)
        self.recording: Recording | None = None
        self.info: dict[str, Any] | None = None
        self.state = "—"
        """The daemon's mode now (its name)."""
        self.status = f"connecting to {self.client.socket_path}"
        self.polls = 0
        """``view`` replies received."""
        self.ready = threading.Event()
        """Set once the recording exists and holds a row."""
        self._reference: np.ndarray | None = None
        self._sha: str | None = None
        self._next = -1
        self._events_seen = 0

    def stop(self, timeout_s: float = 2.0) -> None:
        super().stop(timeout_s)
        self.client.close()

    def sample(self) -> bool:
        """One poll; a daemon that does not answer is retried after 0.5 s, for as long as the feed runs."""
        from g1stack.deploy.control_api import ControlError

        try:
            self.poll_once()
        except ControlError as exc:
            self.status = f"waiting for the daemon: {exc}"
            self.client.close()
            self._stop.wait(0.5)
        return True

    def _load_info(self) -> None:
        info = self.client.call("view-info")
        if not info.get("ok"):
            raise RuntimeError(f"view-info refused: {info.get('error')}")
        names = tuple(info["joint_names"])
        if self.recording is None or self.recording.joint_names != names:
            self.recording = Recording(names, names, capacity=self.capacity)
        self._reference = None
        reference = info.get("reference")
        if reference:
            index = {n: k for k, n in enumerate(reference["joint_names"])}
            table = _array(reference["joint_pos"], len(reference["joint_names"]))
            backend_order = np.full((table.shape[0], len(names)), np.nan)
            for k, name in enumerate(names):
                if name in index:
                    backend_order[:, k] = table[:, index[name]]
            self._reference = backend_order
        self.info = info
        self._sha = info.get("policy_sha256")

    def poll_once(self) -> int:
        """One ``view`` request; appends its rows. Returns the number of rows added."""
        if self.info is None:
            self._load_info()
        reply = self.client.call("view", since=self._next, events_since=self._events_seen)
        if not reply.get("ok"):
            raise RuntimeError(f"view refused: {reply.get('error')}")
        if reply.get("policy_sha256") != self._sha:
            self._load_info()
        self.state = str(reply.get("state"))
        self.polls += 1
        rows = reply.get("rows")
        self._next = int(reply.get("next", self._next))
        rec = self.recording
        assert rec is not None
        added = 0
        if rows and reply.get("count"):
            from g1stack.deploy.view_feed import decode_rows

            arrays = decode_rows(rows, int(reply["count"]), len(rec.joint_names))
            t, q, quat, cmd = arrays["t"], arrays["q"], arrays["imu_quat"], arrays["cmd_q"]
            base = reply.get("base")
            base_pos = _array(base["pos"]) if base else None
            base_quat = _array(base["quat"]) if base else None
            for k in range(t.size):  # a handful of rows per reply (2 at 50 Hz polled at 30 Hz)
                frame = int(arrays["ref_frame"][k])
                ref = self._reference[min(frame, len(self._reference) - 1)] if (
                    self._reference is not None and frame >= 0) else None  # fmt: skip
                # The simulator's pelvis is sampled once per reply: all its rows (~20 ms apart) share it.
                rec.append(
                    float(t[k]),
                    _mode_name(arrays["mode"][k]),
                    q[k],
                    base_quat if base_quat is not None else quat[k],
                    root_pos=base_pos,
                    cmd_q=cmd[k],
                    ref_q=ref,
                )
                added += 1
        count = int(reply.get("event_count", 0))
        for event in reply.get("events", []):
            if int(event.get("index", -1)) >= self._events_seen:
                kind, text = event_text(event)
                rec.add_event(ViewEvent(float(event.get("time") or 0.0), kind, text))
        self._events_seen = count
        if len(rec):
            self.ready.set()
        self.status = f"live: {self.client.socket_path}"
        return added


def _mode_name(value: Any) -> str:
    from g1stack.deploy.state_machine import Mode

    try:
        return Mode(int(value)).name
    except ValueError:
        return str(value)

"""The daemon's control API: JSON lines on a local Unix socket (mode 0600, in a 0700 folder; never a network port).

One request per line, one reply per line, both JSON objects. A request names its ``op`` and may carry an ``id``
that the reply echoes::

    → {"op": "status"}
    ← {"ok": true, "op": "status", "state": "STAND", "latency_us": {...}, ...}
    → {"op": "load-policy", "path": "/home/me/walk.onnx", "id": 7}
    ← {"ok": false, "op": "load-policy", "id": 7, "error": "load-policy is refused in STAND: …"}

=================  ====================================  ==============================================
op                 arguments                             does
=================  ====================================  ==============================================
``status``         —                                     mode, policy, per-stage latency (median/p99),
                                                         overruns, safety events, backend health
``stand``          —                                     → STAND (from PASSIVE, DAMP, RUN)
``run``            —                                     → RUN (from a completed STAND, policy loaded)
``stop``           —                                     → DAMP
``damp``           —                                     → DAMP (same as stop)
``passive``        —                                     → PASSIVE (from DAMP: zero torque)
``estop``          —                                     → ESTOP, latched
``reset``          —                                     ESTOP → DAMP
``load-policy``    ``path``                              load, check and swap in a policy (DAMP/PASSIVE)
``set-command``    ``velocity: [vx, vy, wz]``            velocity command (m/s, m/s, rad/s), clipped to
                   or ``motion: NAME``                   run.max_velocity; or restart the policy's motion
                                                         from its first frame (other names are refused:
                                                         a policy tracks the one motion it names)
``view``           ``since``, ``events_since``           rows and events since the previous reply (view_feed)
``view-info``      —                                     joint names, period, the policy's reference clip
``ping``           —                                     {"ok": true}
=================  ====================================  ==============================================

Anything else — a line that is not JSON, not an object, without ``op``, an unknown ``op``, wrong argument types,
a line longer than ``max_line_bytes`` (that connection is then closed) — gets ``{"ok": false, "error": …}`` and
the daemon carries on. Only the daemon's own user (or root) may connect (the socket's mode, and the peer's uid
checked with SO_PEERCRED).
"""

from __future__ import annotations

import contextlib
import errno
import json
import logging
import os
import socket
import stat
import struct
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from g1stack.contract.dataclass_io import json_safe
from g1stack.contract.errors import G1StackError

log = logging.getLogger(__name__)

OPS: tuple[str, ...] = (
    "status",
    "stand",
    "run",
    "stop",
    "damp",
    "passive",
    "estop",
    "reset",
    "load-policy",
    "set-command",
    "view",
    "view-info",
    "ping",
)
"""Every op the API knows."""

MAX_CLIENTS = 8
"""Concurrent connections served for every op; beyond them only the reserved slots are left."""
RESERVED_SLOTS = 2
"""Connections kept beyond MAX_CLIENTS for the ops that make the robot safe (``SAFE_OPS``): eight idle or busy
clients can never lock out an ``estop``. A reserved connection gets one request, within ``RESERVED_TIMEOUT_S``."""
RESERVED_TIMEOUT_S = 1.0
"""How long a connection in a reserved slot may take to send its request, s."""
SAFE_OPS: frozenset[str] = frozenset({"estop", "stop", "damp", "ping"})
"""Ops served on a reserved slot (``ping`` so a client can tell the daemon is alive)."""
SUN_PATH_MAX = 107
"""Longest Unix socket path Linux accepts, bytes."""


class ControlError(G1StackError):
    """A control-API client problem: no daemon listening, a bad reply, a timeout."""


class DaemonNotRunning(ControlError):
    """Nothing listens on the control socket."""


def default_socket_path() -> Path:
    """``$XDG_RUNTIME_DIR/g1stack/deploy.sock`` when that folder exists, else ``/tmp/g1stack-<uid>/deploy.sock``."""
    runtime = os.environ.get("XDG_RUNTIME_DIR")
    if runtime and Path(runtime).is_dir():
        return Path(runtime) / "g1stack" / "deploy.sock"
    return Path(f"/tmp/g1stack-{os.getuid()}") / "deploy.sock"


def _error(message: str, request: dict[str, Any] | None = None) -> dict[str, Any]:
    reply: dict[str, Any] = {"ok": False, "error": message}
    if isinstance(request, dict):
        if isinstance(request.get("op"), str):
            reply["op"] = request["op"]
        if "id" in request:
            reply["id"] = request["id"]
    return reply


def parse_request(line: bytes) -> tuple[dict[str, Any] | None, dict[str, Any] | None]:
    """(request, None) for a well-formed line, (None, error reply) otherwise. Checks only the envelope."""
    try:
        text = line.decode("utf-8")
    except UnicodeDecodeError as exc:
        return None, _error(f"request is not UTF-8 text ({exc.reason} at byte {exc.start})")
    text = text.strip()
    if not text:
        return None, None  # blank lines are ignored
    try:
        request = json.loads(text)
    except json.JSONDecodeError as exc:
        return None, _error(f"request is not JSON: {exc.msg} (line {exc.lineno} column {exc.colno})")
    except RecursionError:
        return None, _error("request is not JSON: nested too deeply")
    if not isinstance(request, dict):
        return None, _error(f"a request is a JSON object with an 'op', got {type(request).__name__}")
    op = request.get("op")
    if not isinstance(op, str):
        return None, _error("request has no 'op' string", request)
    if op not in OPS:
        return None, _error(f"unknown op {op!r}; known: {', '.join(OPS)}", request)
    return request, None


class ControlServer:
    """Serves the control API on ``path``: an accept thread and a thread per connection.

    ``handler(request) -> reply`` does the work (the daemon); whatever it raises becomes an error reply.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        handler: Callable[[dict[str, Any]], dict[str, Any]],
        *,
        max_line_bytes: int,
        idle_timeout_s: float = 30.0,
    ) -> None:
        self.path = Path(path)
        self.handler = handler
        self.max_line_bytes = int(max_line_bytes)
        self.idle_timeout_s = float(idle_timeout_s)
        """A connection that sends nothing for this long is closed, s (a client that forgot its socket)."""
        self._reserved: set[socket.socket] = set()
        self.idle_closed = 0
        """Connections closed for being idle."""
        self._sock: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._clients: set[socket.socket] = set()
        self._lock = threading.Lock()
        self.requests = 0
        """Requests answered (good or bad)."""
        self.bad_requests = 0
        """Requests answered with an envelope error (not JSON, unknown op, too long…)."""

    def start(self) -> ControlServer:
        path = self.path
        if len(os.fsencode(path)) > SUN_PATH_MAX:
            raise ControlError(f"control socket path is too long for a Unix socket ({len(str(path))} > 107): {path}")
        folder = path.parent
        folder.mkdir(parents=True, exist_ok=True, mode=0o700)
        info = folder.stat()
        if folder == default_socket_path().parent:
            # Our own folder: in /tmp anyone could have created it first to catch the socket.
            if info.st_uid != os.getuid():
                raise ControlError(
                    f"control socket folder {folder} belongs to uid {info.st_uid}, not to us ({os.getuid()})"
                )
            if stat.S_IMODE(info.st_mode) & 0o077:
                os.chmod(folder, 0o700)
        elif stat.S_IMODE(info.st_mode) & 0o022:
            log.warning("control socket folder %s is writable by others; the socket itself is mode 0600", folder)
        if path.exists() or path.is_symlink():
            if _listening(path):
                raise ControlError(f"another deploy daemon is already listening on {path}")
            path.unlink()  # a stale socket left by a daemon that died
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        old = os.umask(0o177)  # the socket is created 0600: no window in which others could connect
        try:
            sock.bind(str(path))
        finally:
            os.umask(old)
        os.chmod(path, 0o600)
        sock.listen(MAX_CLIENTS + RESERVED_SLOTS)
        sock.settimeout(0.2)
        self._sock = sock
        self._thread = threading.Thread(target=self._accept_loop, name="deploy-control", daemon=True)
        self._thread.start()
        log.info("control API listening on %s (mode 0600)", path)
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        with self._lock:
            for client in list(self._clients | self._reserved):
                with contextlib.suppress(OSError):
                    client.shutdown(socket.SHUT_RDWR)
                with contextlib.suppress(OSError):
                    client.close()
            self._clients.clear()
            self._reserved.clear()
        if self._sock is not None:
            with contextlib.suppress(OSError):
                self._sock.close()
            self._sock = None
            with contextlib.suppress(OSError):
                self.path.unlink()

    def _accept_loop(self) -> None:
        assert self._sock is not None
        while not self._stop.is_set():
            try:
                conn, _ = self._sock.accept()
            except TimeoutError:
                continue
            except OSError:
                if self._stop.is_set():
                    return
                continue
            if not _peer_allowed(conn):
                _send(conn, _error("permission denied: only the daemon's user may control it"))
                conn.close()
                continue
            with self._lock:
                reserved = refused = False
                if len(self._clients) < MAX_CLIENTS:
                    self._clients.add(conn)
                elif len(self._reserved) < RESERVED_SLOTS:
                    self._reserved.add(conn)
                    reserved = True
                else:
                    refused = True
            if refused:
                _send(conn, _error(f"too many control connections (max {MAX_CLIENTS} + {RESERVED_SLOTS} reserved)"))
                conn.close()
                continue
            threading.Thread(
                target=self._serve, args=(conn, reserved), name="deploy-control-client", daemon=True
            ).start()

    def _serve(self, conn: socket.socket, reserved: bool = False) -> None:
        conn.settimeout(0.2)
        buffer = bytearray()
        idle_limit = RESERVED_TIMEOUT_S if reserved else self.idle_timeout_s
        last = time.monotonic()
        try:
            while not self._stop.is_set():
                try:
                    chunk = conn.recv(65536)
                except TimeoutError:
                    if time.monotonic() - last > idle_limit:
                        self.idle_closed += 1
                        self._reply(conn, _error(f"idle for {idle_limit:g} s: connection closed"))
                        return
                    continue
                except OSError:
                    return
                if not chunk:
                    return
                last = time.monotonic()
                buffer += chunk
                while True:
                    end = buffer.find(b"\n")
                    if end < 0:
                        break
                    line = bytes(buffer[:end])
                    del buffer[: end + 1]
                    if len(line) > self.max_line_bytes:
                        self._reply(conn, _error(f"request line too long ({len(line)} > {self.max_line_bytes} bytes)"))
                        self.bad_requests += 1
                        return
                    if not self._answer(conn, line, reserved):
                        return
                    if reserved and line.strip():
                        return  # a reserved slot serves one request, then frees itself
                if len(buffer) > self.max_line_bytes:
                    self.bad_requests += 1
                    self._reply(conn, _error(f"request line too long (over {self.max_line_bytes} bytes, no newline)"))
                    return
        finally:
            with self._lock:
                self._clients.discard(conn)
                self._reserved.discard(conn)
            with contextlib.suppress(OSError):
                conn.close()

    def _answer(self, conn: socket.socket, line: bytes, reserved: bool = False) -> bool:
        received = time.monotonic()
        request, error = parse_request(line)
        if error is not None:
            self.bad_requests += 1
            return self._reply(conn, error)
        if request is None:
            return True
        if reserved and request["op"] not in SAFE_OPS:
            self.bad_requests += 1
            return self._reply(
                conn,
                _error(
                    f"every control connection is busy ({MAX_CLIENTS}); this reserved one serves only "
                    f"{', '.join(sorted(SAFE_OPS))}",
                    request,
                ),
            )
        request.pop("expires_at", None)  # set here only, from timeout_s and the time the line arrived
        timeout = request.get("timeout_s")
        if timeout is not None:
            # The client gives up after timeout_s: past that, acting on the request would surprise its sender.
            if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or not timeout > 0:
                self.bad_requests += 1
                return self._reply(conn, _error("'timeout_s' must be a positive number of seconds", request))
            request["expires_at"] = received + float(timeout)
        try:
            reply = self.handler(request)
        except Exception as exc:  # the handler's bug must not take the API down
            log.exception("control request %r failed", request.get("op"))
            reply = _error(f"internal error: {type(exc).__name__}: {exc}", request)
        reply.setdefault("op", request["op"])
        if "id" in request:
            reply["id"] = request["id"]
        return self._reply(conn, reply)

    def _reply(self, conn: socket.socket, reply: dict[str, Any]) -> bool:
        self.requests += 1
        return _send(conn, reply)


def _send(conn: socket.socket, reply: dict[str, Any]) -> bool:
    try:
        data = (json.dumps(reply, default=_jsonable, allow_nan=False) + "\n").encode()
    except ValueError:
        data = (json.dumps(json_safe(reply), default=_jsonable) + "\n").encode()  # NaN/Inf → null
    try:
        conn.settimeout(2.0)
        conn.sendall(data)
        conn.settimeout(0.5)
        return True
    except OSError:
        return False


def _jsonable(value: Any) -> Any:
    if hasattr(value, "tolist"):
        return value.tolist()
    if hasattr(value, "item"):
        return value.item()
    return str(value)


def _peer_uid(conn: socket.socket) -> int | None:
    """uid of the process at the other end (SO_PEERCRED); None where the OS has no such option. OSError if it fails."""
    option = getattr(socket, "SO_PEERCRED", None)
    if option is None:
        return None
    _pid, uid, _gid = struct.unpack("3i", conn.getsockopt(socket.SOL_SOCKET, option, struct.calcsize("3i")))
    return int(uid)


def _peer_allowed(conn: socket.socket) -> bool:
    """The connecting process runs as our uid, or as root (SO_PEERCRED; True where the OS has no such option)."""
    try:
        uid = _peer_uid(conn)
    except OSError:
        return False
    return uid is None or uid in (os.getuid(), 0)


def check_socket_owner(path: Path) -> None:
    """ControlError unless the socket at ``path`` (not followed if a link) and its folder belong to us or root.

    A missing path is left to ``connect`` (DaemonNotRunning with its message). In a shared /tmp anyone could
    have put a socket where ours is expected, to collect our commands or answer them.
    """
    allowed = (os.getuid(), 0)
    info = None
    for target in (path.parent, path):
        try:
            info = os.lstat(target)
        except FileNotFoundError:
            return
        except OSError as exc:
            raise ControlError(f"cannot inspect {target}: {exc}") from None
        if info.st_uid not in allowed:
            raise ControlError(
                f"{target} belongs to uid {info.st_uid}, not to us ({os.getuid()}) or root: refusing to talk to it"
            )
    if info is not None and not stat.S_ISSOCK(info.st_mode):
        raise DaemonNotRunning(f"no deploy daemon is listening: {path} is not a socket")


def _listening(path: Path) -> bool:
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    probe.settimeout(0.5)
    try:
        probe.connect(str(path))
        return True
    except OSError:
        return False
    finally:
        probe.close()


# -- client --------------------------------------------------------------------------------------------------------


def request(
    op: str, *, socket_path: str | os.PathLike[str] | None = None, timeout: float = 5.0, **args: Any
) -> dict[str, Any]:
    """Send one request (``{"op": op, "timeout_s": timeout, **args}``) and return the reply. Raises DaemonNotRunning
    when nothing listens on ``socket_path`` (default: ``default_socket_path()``), ControlError when the socket or the
    process serving it belongs to another user (neither ours nor root: someone else's daemon, or a trap).

    ``timeout_s`` tells the daemon when this client gives up: a request still queued then is dropped, never run late.
    """
    with ControlClient(socket_path, timeout=timeout) as client:
        return client.call(op, **args)


class ControlClient:
    """One connection to the daemon kept open for many requests (the live view polls ``view`` at ~30 Hz; a
    connection per request would cost a connect, an accept and a server thread each time).

    ``call`` connects on first use and again after the connection broke (the daemon closes one idle for
    ``idle_timeout_s``, 30 s); errors are those of :func:`request`.
    """

    def __init__(self, socket_path: str | os.PathLike[str] | None = None, *, timeout: float = 5.0) -> None:
        self.socket_path = Path(socket_path) if socket_path is not None else default_socket_path()
        self.timeout = float(timeout)
        """Seconds to wait for a connection and for each reply."""
        self._sock: socket.socket | None = None
        self._buffer = bytearray()

    def __enter__(self) -> ControlClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self._sock is not None:
            with contextlib.suppress(OSError):
                self._sock.close()
            self._sock = None
        self._buffer.clear()

    def _connect(self) -> socket.socket:
        sock_path = self.socket_path
        check_socket_owner(sock_path)
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        sock.settimeout(self.timeout)
        try:
            sock.connect(str(sock_path))
        except FileNotFoundError:
            sock.close()
            raise DaemonNotRunning(
                f"no deploy daemon is listening: {sock_path} does not exist (start one with `g1stack deploy`)"
            ) from None
        except ConnectionRefusedError:
            sock.close()
            raise DaemonNotRunning(
                f"no deploy daemon is listening on {sock_path} (a stale socket: the daemon exited)"
            ) from None
        except PermissionError:
            sock.close()
            raise ControlError(f"permission denied on {sock_path}: it belongs to another user") from None
        except OSError as exc:
            sock.close()
            if exc.errno in (errno.ENOTSOCK, errno.ECONNREFUSED):
                raise DaemonNotRunning(f"no deploy daemon is listening on {sock_path}") from None
            raise ControlError(f"cannot connect to {sock_path}: {exc}") from None
        peer = _peer_uid(sock)
        if peer is not None and peer not in (os.getuid(), 0):
            sock.close()
            raise ControlError(f"{sock_path} is served by a process of uid {peer}, not ours ({os.getuid()}) or root")
        return sock

    def _stale(self) -> bool:
        """True when the daemon closed our idle connection: it said so in a line nobody asked for, or hung up."""
        assert self._sock is not None
        if self._buffer:
            return True
        # Non-blocking for this one look: a socket with a timeout would wait that long for data to peek at.
        self._sock.setblocking(False)
        try:
            pending = self._sock.recv(1, socket.MSG_PEEK)
        except (BlockingIOError, InterruptedError):
            return False  # nothing to read: the connection is as we left it
        except OSError:
            return True
        finally:
            self._sock.settimeout(self.timeout)
        del pending  # an unasked-for line (the idle notice) or EOF: either way the connection is done
        return True

    def call(self, op: str, **args: Any) -> dict[str, Any]:
        """Send ``{"op": op, "timeout_s": …, **args}`` and return the daemon's reply (a dict)."""
        if self._sock is not None and self._stale():
            self.close()
        fresh = self._sock is None
        if self._sock is None:
            self._sock = self._connect()
        # A little under our own timeout: the reply must still have time to come back.
        line = (json.dumps({"op": op, "timeout_s": max(0.05, 0.9 * self.timeout), **args}) + "\n").encode()
        try:
            self._sock.sendall(line)
        except OSError:
            self.close()
            if fresh:
                raise ControlError(f"the daemon closed the connection before {op!r} was sent") from None
            return self.call(op, **args)  # an old connection the daemon had closed (idle): once more, anew
        buffer = self._buffer
        try:
            while b"\n" not in buffer:
                try:
                    chunk = self._sock.recv(65536)
                except TimeoutError:
                    raise ControlError(f"the daemon did not answer {op!r} within {self.timeout:g} s") from None
                if not chunk:
                    raise ControlError(f"the daemon closed the connection without answering {op!r}")
                buffer += chunk
        except ControlError:
            self.close()
            raise
        except OSError as exc:
            self.close()
            raise ControlError(f"the connection to the daemon broke during {op!r}: {exc}") from None
        end = buffer.index(b"\n")
        reply_line = bytes(buffer[:end])
        del buffer[: end + 1]
        try:
            reply = json.loads(reply_line)
        except json.JSONDecodeError as exc:
            raise ControlError(f"the daemon's reply is not JSON ({exc})") from None
        if not isinstance(reply, dict):
            raise ControlError(f"the daemon's reply is not a JSON object: {reply!r}")
        return reply

"""Simulated devices in their own process, so the backend's process pays only the host side of an exchange.

:func:`device_process_pair` starts a child process (multiprocessing, ``spawn``) that builds exactly the simulated
pair ``registry.simulated_pair(kind, …)`` (or ``composite.simulated_pair(…)`` for ``kind="composite"``) builds in
process — same motors, same seeds, same plant — keeps its device and plant, drops its backend, and sends back what
a backend in this process needs to reach the device. This process then builds that backend, with the same limits,
options and timing:

- **RS-485 (serial) and Dynamixel**: the ptys belong to the child (it holds both ends; its emulator threads read
  the masters), and the backend here opens the same slave paths (the GO-M8010 ports' stable symlinks) that the
  in-process pair's backend would;
- **CAN**: the motors answer on python-can's ``virtual`` bus inside the child, and for each channel the child runs a
  :class:`~g1stack.hw_drivers.simulated.socketcand_server.SocketcandServer` on 127.0.0.1 bridged to it. The backend
  here opens ``interface: socketcand`` with ``bus_options: {host: 127.0.0.1, port: …, tcp_tune: true}``, as a
  profile would for a real socketcand daemon. (python-can's ``udp_multicast`` crosses processes too, but it needs
  ``msgpack``, and on a machine with a default route its multicast group leaves through that route's interface, not
  ``lo``, unless ``IP_MULTICAST_IF`` is set on its private socket; socketcand is TCP to 127.0.0.1, and TCP
  delivers every frame in order, as a CAN bus does.)

The plant steps when this process asks (``pair.advance`` → ``pair.plant.step`` → one pipe round trip), so a run
stays lock-step: with the sensor noise off the replies match the in-process pair's bit for bit
(sim_tests/hw/test_device_process.py). ``pair.device`` forwards ``faults`` field assignments and ``received``
snapshots over the same pipe, ``pair.device.cpu_ns()`` gives the child's CPU time; ``pair.device.pid`` is the
child's. ``pair.close()`` closes the backend, then asks
the child to stop its device (closing its ptys, links and servers) and waits for it to exit (terminate after
``STOP_TIMEOUT_S``). The child also exits if this process goes away (the pipe breaks).
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import multiprocessing
import os
import pickle
import threading
import time
from multiprocessing.connection import Connection
from types import SimpleNamespace
from typing import Any, cast

import numpy as np

from g1stack.hw_drivers.base import HardwareBackend
from g1stack.hw_drivers.plant import Plant
from g1stack.hw_drivers.simulated.pair import SimPair, SimulatedDevice
from g1stack.hw_drivers.types import HardwareError

START_TIMEOUT_S = 120.0
"""How long the child may take to import MuJoCo and build its device, s."""
CALL_TIMEOUT_S = 10.0
"""How long one request to the child (a plant step, a snapshot) may take, s."""
STOP_TIMEOUT_S = 5.0
"""How long the child may take to stop before it is terminated, s."""


# -- the child ---------------------------------------------------------------------------------------------------


def _build_pair(kind: str, options: dict[str, Any]) -> SimPair:
    if kind == "composite":
        from g1stack.hw_drivers.backends import composite

        return composite.simulated_pair(**options)
    from g1stack.hw_drivers import registry

    return registry.simulated_pair(kind, **options)


def _recipe(backend: HardwareBackend, servers: list[Any]) -> tuple[Any, ...]:
    """What the parent needs to build ``backend`` again, reaching this process's device; starts the socketcand
    servers of its CAN buses (appended to ``servers``)."""
    from g1stack.hw_drivers.backends.can_mit import CanMitBackend
    from g1stack.hw_drivers.backends.composite import CompositeBackend
    from g1stack.hw_drivers.backends.dynamixel import DynamixelBackend
    from g1stack.hw_drivers.backends.serial_gom8010 import GoM8010Backend
    from g1stack.hw_drivers.simulated.socketcand_server import SocketcandServer

    if isinstance(backend, CompositeBackend):
        parts = [_recipe(p, servers) for p in backend.parts]
        opts = {"parallel": backend.parallel, "bus_lost_after_s": backend.bus_lost_after_s, "timing": backend.timing}
        return ("composite", parts, opts)
    if isinstance(backend, CanMitBackend):
        cfg = backend.config
        if cfg.interface != "virtual":
            raise HardwareError(f"device process: CAN on {cfg.interface!r}; the simulated motors are on 'virtual'")
        server = SocketcandServer(cfg.channel)
        server.start()
        servers.append(server)
        bus = {"host": server.host, "port": server.port, "tcp_tune": True}
        cfg = dataclasses.replace(cfg, interface="socketcand", bus_options={**cfg.bus_options, **bus})
        return ("leaf", CanMitBackend, backend.limits, cfg, backend.timing)
    if isinstance(backend, GoM8010Backend):
        return ("leaf", GoM8010Backend, backend.limits, backend.options, backend.timing)
    if isinstance(backend, DynamixelBackend):
        return ("leaf", DynamixelBackend, backend.limits, backend.config, backend.timing)
    raise HardwareError(f"device process: no out-of-process transport for {type(backend).__name__}")


def _snapshot(log: Any) -> SimpleNamespace:
    """A picklable copy of a CommandLog's figures."""
    return SimpleNamespace(
        joint_names=tuple(log.joint_names),
        count=int(log.count),
        non_finite=int(log.non_finite),
        enabled=np.array(log.enabled),
        last={k: np.array(v) for k, v in log.last.items()},
        min={k: np.array(v) for k, v in log.min.items()},
        max={k: np.array(v) for k, v in log.max.items()},
    )


def _picklable(notes: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for key, value in notes.items():
        try:
            pickle.dumps(value)
        except Exception:
            continue
        out[key] = value
    return out


def _serve(conn: Connection, kind: str, options: dict[str, Any]) -> None:
    """The child's main: build the pair, report, answer requests until told to stop or the pipe breaks."""
    pair: SimPair | None = None
    servers: list[Any] = []
    plant_cpu_ns = 0  # CPU time this process spent stepping the plant
    try:
        pair = _build_pair(kind, options)
        assert pair.plant is not None
        ready = {"recipe": _recipe(pair.backend, servers), "notes": _picklable(pair.notes), "dt": pair.plant.dt,
                 "settle_s": pair.settle_s, "pid": os.getpid()}  # fmt: skip
        conn.send(("ok", ready))
        while True:
            try:
                op, arg = conn.recv()
            except (EOFError, OSError):
                break  # the parent is gone
            if op == "stop":
                break
            try:
                if op == "step":
                    c0 = time.process_time_ns()
                    pair.plant.step(int(arg))
                    plant_cpu_ns += time.process_time_ns() - c0
                    conn.send(("ok", None))
                elif op == "cpu":
                    conn.send(("ok", (time.process_time_ns(), plant_cpu_ns)))
                elif op == "faults":
                    for name, value in arg.items():
                        setattr(pair.device.faults, name, value)
                    conn.send(("ok", None))
                elif op == "received":
                    conn.send(("ok", _snapshot(pair.device.received)))
                elif op == "errors":
                    errors = list(getattr(pair.device, "errors", [])) + [e for s in servers for e in s.errors]
                    conn.send(("ok", [repr(e) for e in errors]))
                else:
                    conn.send(("error", f"unknown request {op!r}"))
            except Exception as exc:
                conn.send(("error", f"{op}: {type(exc).__name__}: {exc}"))
    except BaseException as exc:
        with contextlib.suppress(OSError, ValueError):
            conn.send(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        for server in servers:
            server.stop()
        if pair is not None:
            pair.device.stop()
        with contextlib.suppress(OSError, ValueError):
            conn.send(("stopped", None))
        conn.close()


# -- this process's side -------------------------------------------------------------------------------------------


class _RemoteFaults:
    """``device.faults`` of the child: assigning a field assigns it there (reads give the last value assigned)."""

    def __init__(self, device: DeviceProcess) -> None:
        object.__setattr__(self, "_device", device)
        object.__setattr__(self, "_values", {})

    def __setattr__(self, name: str, value: Any) -> None:
        self._device.call("faults", {name: value})
        self._values[name] = value

    def __getattr__(self, name: str) -> Any:
        try:
            return self._values[name]
        except KeyError:
            raise AttributeError(f"{name}: read back only what was assigned here") from None


class _RemotePlant:
    """The child's plant as SimPair sees it: ``dt`` and ``step(n)``."""

    def __init__(self, device: DeviceProcess, dt: float) -> None:
        self._device, self.dt = device, dt

    def step(self, n: int) -> None:
        self._device.call("step", int(n))


class DeviceProcess:
    """The child process holding a simulated device and its plant (module docstring): :func:`device_process_pair`."""

    def __init__(self, kind: str, options: dict[str, Any]) -> None:
        ctx = multiprocessing.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._lock = threading.Lock()
        self.kind = kind
        self.process = ctx.Process(target=_serve, args=(child, kind, options), name=f"g1stack-device-{kind}")
        self.process.daemon = True
        self.process.start()
        child.close()
        self._stopped = False
        try:
            self.ready: dict[str, Any] = self.call(None, timeout=START_TIMEOUT_S)
        except BaseException:
            self.stop()
            raise
        self.faults = _RemoteFaults(self)

    @property
    def pid(self) -> int | None:
        return self.process.pid

    @property
    def received(self) -> SimpleNamespace:
        """A snapshot of the child device's CommandLog (count, last, min, max, enabled, non_finite)."""
        snapshot: SimpleNamespace = self.call("received")
        return snapshot

    def cpu_ns(self) -> tuple[int, int]:
        """The child's CPU time so far, ns: (all its threads, the part spent stepping the plant)."""
        return tuple(self.call("cpu"))

    def errors(self) -> list[str]:
        """The exceptions the child's device and server threads caught, as text."""
        errors: list[str] = self.call("errors")
        return errors

    def call(self, op: str | None, arg: Any = None, timeout: float = CALL_TIMEOUT_S) -> Any:
        """Send request ``op`` (None: only wait for the start report) and return the child's answer."""
        with self._lock:
            if self._stopped:
                raise HardwareError("device process: already stopped")
            if op is not None:
                self._conn.send((op, arg))
            if not self._conn.poll(timeout):
                raise HardwareError(f"device process ({self.kind}): no answer to {op or 'start'} within {timeout} s")
            try:
                status, value = self._conn.recv()
            except EOFError:
                raise HardwareError(f"device process ({self.kind}) exited (code {self.process.exitcode})") from None
        if status != "ok":
            raise HardwareError(f"device process ({self.kind}): {value}")
        return value

    def start(self) -> None:
        """Started at construction."""

    def stop(self) -> None:
        """Ask the child to stop its device and exit; terminate it if it has not after STOP_TIMEOUT_S. Idempotent."""
        with self._lock:
            if self._stopped:
                return
            self._stopped = True
            with contextlib.suppress(OSError, ValueError):
                self._conn.send(("stop", None))
        self.process.join(STOP_TIMEOUT_S)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(STOP_TIMEOUT_S)
        self._conn.close()


def _rebuild(recipe: tuple[Any, ...]) -> HardwareBackend:
    if recipe[0] == "composite":
        from g1stack.hw_drivers.backends.composite import CompositeBackend

        _, parts, opts = recipe
        return CompositeBackend([_rebuild(p) for p in parts], **opts)
    _, cls, limits, config, timing = recipe
    backend: HardwareBackend = cls(limits, config, timing=timing)
    return backend


def device_process_pair(kind: str, **options: Any) -> SimPair:
    """A SimPair whose backend is in this process and whose simulated device and plant are in a child process.

    Args:
        kind: a registered backend with a simulated pair (``can``, ``serial``, ``dynamixel``) or ``composite``.
        options: the keyword arguments of that ``simulated_pair`` (picklable; no ``plant``: the child builds its own).
    """
    if "plant" in options:
        raise HardwareError("device_process_pair: the plant lives in the device process; pass no plant")
    # python-can's socketcand client reads 1024 bytes at a time and warns at every frame a read cuts in two (29
    # replies are ~1.2 kB): routine, not a fault.
    logging.getLogger("can.interfaces.socketcand.socketcand").setLevel(logging.ERROR)
    device = DeviceProcess(kind, options)
    try:
        backend = _rebuild(device.ready["recipe"])
    except BaseException:
        device.stop()
        raise
    notes = {**device.ready["notes"], "device_process_pid": device.pid}
    # The device and plant here stand in for the child's: faults forwards assignments, received returns snapshots and
    # the plant only steps (all SimPair.advance needs), where SimPair's protocols describe the in-process objects.
    remote_device, remote_plant = cast(SimulatedDevice, device), cast(Plant, _RemotePlant(device, device.ready["dt"]))
    return SimPair(backend=backend, device=remote_device, plant=remote_plant, lock_step=True,
                   settle_s=device.ready["settle_s"], notes=notes)  # fmt: skip


__all__ = ["DeviceProcess", "device_process_pair"]

"""Cyclone DDS 0.10 participants for the G1 interface: network configuration, QoS, raw-bytes readers and writers.

Configuration. cyclonedds-python 0.10.2's DomainParticipant takes no configuration argument; the configuration of a
domain is fixed when the domain is created, either from the ``CYCLONEDDS_URI`` environment variable (process-wide,
read once) or explicitly with ``cyclonedds.domain.Domain(domain_id, config=xml)`` before the first participant of that
domain. We use the explicit ``Domain``: it keeps each backend's network settings its own, and tests never depend on
the environment. :class:`DdsSession` owns that Domain (shared, reference-counted, between sessions of one process on
the same domain id) and its participant, and deletes both explicitly on close instead of leaving it to the GC.

- :func:`loopback_config`: interface ``lo``, ``AllowMulticast`` false, unicast discovery to peer 127.0.0.1: nothing
  leaves the machine. Every test and the simulated G1 use it (on a test-unique domain id, :func:`unique_domain_id`).
- :func:`interface_config`: the robot's network interface (e.g. ``enp3s0``), multicast discovery as the robot does it.

QoS (:data:`STATE_READER_QOS`, :data:`COMMAND_WRITER_QOS`…): keep-last-1 everywhere (a control loop wants the newest
sample, never a backlog). Writers are reliable (a reliable writer matches both reliable and best-effort readers,
whatever the robot's side asks; with keep-last-1 it never blocks on a slow reader); the PC's rt/lowstate reader is
best-effort; the simulated robot's rt/lowcmd reader is reliable (:data:`ROBOT_COMMAND_READER_QOS`).

Raw bytes. The unitree_hg messages go through :class:`RawWriter` / :class:`RawReader` as CDR bytes produced by
:mod:`g1stack.hw_drivers.dds.types` (cyclonedds' pure-Python serialiser costs 0.2–0.5 ms per message). They call
cyclonedds' own C-layer functions ``ddspy_write`` / ``ddspy_take`` with those bytes — the very calls that
``DataWriter.write`` / ``DataReader.take`` make after serialising — and read the matched-endpoint statuses (which the
Python API of 0.10.2 does not expose) from libddsc with ctypes.
"""

from __future__ import annotations

import contextlib
import ctypes
import itertools
import os
import threading
import time
from collections.abc import Callable
from typing import ClassVar, TypeVar

from cyclonedds._clayer import ddspy_take, ddspy_write
from cyclonedds.core import Entity, GuardCondition, InstanceState, ReadCondition, SampleState, ViewState, WaitSet
from cyclonedds.domain import Domain, DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.internal import dds_c_t, load_cyclonedds
from cyclonedds.pub import DataWriter
from cyclonedds.qos import Policy, Qos
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from g1stack.hw_drivers.types import HardwareError

_E = TypeVar("_E", bound=Entity)

MAX_DOMAIN_ID = 232
"""Largest domain id whose RTPS ports (7400 + 250·id + …) fit in 16 bits."""

# -- configuration ------------------------------------------------------------------------------------------------


def _lease_xml(lease_s: float | None) -> str:
    return "" if lease_s is None else f"<LeaseDuration>{round(lease_s * 1000)}ms</LeaseDuration>"


def loopback_config(*, lease_s: float | None = None, max_participants: int = 9) -> str:
    """CycloneDDS XML keeping all traffic on 127.0.0.1: interface ``lo``, no multicast, unicast peer 127.0.0.1.

    ``lease_s``: how long other participants keep us after we vanish without saying goodbye (a killed process), s;
    None = Cyclone's 10 s. ``max_participants``: highest participant index probed by unicast discovery (≥ the number
    of participants per domain on this machine, minus one).
    """
    return (
        '<CycloneDDS xmlns="https://cdds.io/config"><Domain id="any">'
        '<General><Interfaces><NetworkInterface name="lo"/></Interfaces>'
        "<AllowMulticast>false</AllowMulticast></General>"
        "<Discovery><ParticipantIndex>auto</ParticipantIndex>"
        f"<MaxAutoParticipantIndex>{max_participants}</MaxAutoParticipantIndex>"
        '<Peers><Peer address="127.0.0.1"/></Peers>'
        f"{_lease_xml(lease_s)}</Discovery>"
        "</Domain></CycloneDDS>"
    )


def interface_config(interface: str, *, lease_s: float | None = None) -> str:
    """CycloneDDS XML for the robot network: bind to ``interface`` (e.g. ``enp3s0``), multicast discovery."""
    if not interface or any(c in interface for c in "<>&\"'"):
        raise HardwareError(f"DDS: {interface!r} is not a network interface name")
    if interface == "lo":
        return loopback_config(lease_s=lease_s)
    return (
        '<CycloneDDS xmlns="https://cdds.io/config"><Domain id="any">'
        f'<General><Interfaces><NetworkInterface name="{interface}"/></Interfaces></General>'
        f"<Discovery>{_lease_xml(lease_s)}</Discovery>"
        "</Domain></CycloneDDS>"
    )


_domain_counter = itertools.count()


def unique_domain_id(low: int = 100, high: int = 229) -> int:
    """A domain id in [low, high] that differs between calls and, very likely, between concurrent test processes.

    Each call advances a counter; the process id offsets it, so two pytest processes on one machine start apart.
    Different domain ids use different RTPS ports, so their participants never see each other.
    """
    span = high - low + 1
    return low + (os.getpid() * 37 + next(_domain_counter)) % span


# -- QoS ----------------------------------------------------------------------------------------------------------

STATE_READER_QOS = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(1))
"""Readers of streams (rt/lowstate on the PC, rt/lowcmd on the robot): the newest sample only."""
STATE_WRITER_QOS = Qos(Policy.Reliability.Reliable(duration(milliseconds=10)), Policy.History.KeepLast(1))
"""Writers of streams: reliable (matches any reader), keep-last-1 (never blocks behind a slow reader)."""
COMMAND_WRITER_QOS = STATE_WRITER_QOS
ROBOT_COMMAND_READER_QOS = Qos(Policy.Reliability.Reliable(duration(milliseconds=10)), Policy.History.KeepLast(1))
"""The simulated robot's rt/lowcmd reader: reliable, so the newest command is delivered even when it was written
before this reader had discovered the writer (best-effort readers drop samples of writers they do not know yet).
What the real robot's reader asks is not known; our reliable writer matches either."""

# -- matched-endpoint status (not in the 0.10.2 Python API) -------------------------------------------------------

_lib_lock = threading.Lock()
_lib: ctypes.CDLL | None = None


def _ddsc() -> ctypes.CDLL:
    global _lib
    with _lib_lock:
        if _lib is None:
            lib = load_cyclonedds()
            lib.dds_get_publication_matched_status.argtypes = [
                ctypes.c_int32, ctypes.POINTER(dds_c_t.publication_matched_status)]  # fmt: skip
            lib.dds_get_publication_matched_status.restype = ctypes.c_int32
            lib.dds_get_subscription_matched_status.argtypes = [
                ctypes.c_int32, ctypes.POINTER(dds_c_t.subscription_matched_status)]  # fmt: skip
            lib.dds_get_subscription_matched_status.restype = ctypes.c_int32
            _lib = lib
        return _lib


def _delete(entity: Entity | None) -> None:
    """Delete a DDS entity now (and forget it, so its ``__del__`` does nothing later)."""
    if entity is None:
        return
    with contextlib.suppress(Exception):  # deleting during teardown: nothing useful to do with an error
        entity.__del__()


# -- session ------------------------------------------------------------------------------------------------------

_domains_lock = threading.Lock()
_domains: dict[int, tuple[Domain, str, int]] = {}
"""domain id → (Domain, its XML, sessions using it): one Domain per id and process, as Cyclone requires."""


def _acquire_domain(domain_id: int, config: str) -> None:
    with _domains_lock:
        if domain_id in _domains:
            domain, existing, users = _domains[domain_id]
            if existing != config:
                raise HardwareError(
                    f"DDS domain {domain_id} is already open in this process with another network configuration"
                )
            _domains[domain_id] = (domain, existing, users + 1)
            return
        try:
            domain = Domain(domain_id, config=config)
        except Exception as exc:
            raise HardwareError(f"DDS: cannot create domain {domain_id}: {exc}") from None
        _domains[domain_id] = (domain, config, 1)


def _release_domain(domain_id: int) -> None:
    with _domains_lock:
        if domain_id not in _domains:
            return
        domain, config, users = _domains[domain_id]
        if users > 1:
            _domains[domain_id] = (domain, config, users - 1)
            return
        del _domains[domain_id]
    _delete(domain)


class DdsSession:
    """A participant on one domain with one network configuration; owns the entities made through it.

    ``close()`` deletes every entity it made, the participant, and the Domain when it was the last session on it.
    Stop threads that wait on its readers before closing.
    """

    def __init__(self, domain_id: int, config: str) -> None:
        if not 0 <= domain_id <= MAX_DOMAIN_ID:
            raise HardwareError(f"DDS domain id must be 0..{MAX_DOMAIN_ID}, got {domain_id}")
        self.domain_id = domain_id
        self.config = config
        _acquire_domain(domain_id, config)
        try:
            self.participant = DomainParticipant(domain_id)
        except Exception as exc:
            _release_domain(domain_id)
            raise HardwareError(f"DDS: cannot create a participant on domain {domain_id}: {exc}") from None
        self._entities: list[Entity] = []
        self._topics: dict[str, Topic[IdlStruct]] = {}
        self._closed = False

    def topic(self, name: str, data_type: type[IdlStruct]) -> Topic[IdlStruct]:
        """The topic ``name`` of ``data_type`` (made once per session)."""
        if name not in self._topics:
            self._topics[name] = self._own(Topic(self.participant, name, data_type))
        return self._topics[name]

    def _own(self, entity: _E) -> _E:
        self._entities.append(entity)
        return entity

    def writer(self, topic: str, data_type: type[IdlStruct], qos: Qos = STATE_WRITER_QOS) -> RawWriter:
        return RawWriter(self, self._own(DataWriter(self.participant, self.topic(topic, data_type), qos=qos)))

    def reader(self, topic: str, data_type: type[IdlStruct], qos: Qos = STATE_READER_QOS) -> RawReader:
        return RawReader(self, self._own(DataReader(self.participant, self.topic(topic, data_type), qos=qos)))

    def close(self) -> None:
        """Delete everything this session made (newest first), the participant and, if unused, the Domain."""
        if self._closed:
            return
        self._closed = True
        for entity in reversed(self._entities):
            _delete(entity)
        self._entities.clear()
        self._topics.clear()
        _delete(self.participant)
        _release_domain(self.domain_id)

    def __enter__(self) -> DdsSession:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


class _Endpoint:
    """What a raw writer and a raw reader share: how many endpoints of the other kind discovery has matched."""

    _MATCHED_STATUS: ClassVar[str]
    """The C library's ``dds_get_*_matched_status`` for this kind of endpoint."""

    def __init__(
        self, session: DdsSession, entity: DataWriter[IdlStruct] | DataReader[IdlStruct], status: ctypes.Structure
    ) -> None:
        self.session = session
        self.entity = entity
        self._ref = entity._ref
        self._status = status

    def matched(self) -> int:
        """Endpoints currently matched with this one (the readers of a writer, the writers of a reader)."""
        if getattr(_ddsc(), self._MATCHED_STATUS)(self._ref, ctypes.byref(self._status)) < 0:
            return 0
        return int(self._status.current_count)

    def wait_for_match(self, timeout_s: float, count: int = 1) -> bool:
        """Wait until ``count`` endpoints match (a writer's first samples are lost until discovery matches)."""
        return _poll(lambda: self.matched() >= count, timeout_s)


class RawWriter(_Endpoint):
    """Writes already-serialised CDR samples (header + payload, a multiple of 4 bytes) to one topic."""

    _MATCHED_STATUS = "dds_get_publication_matched_status"

    def __init__(self, session: DdsSession, writer: DataWriter[IdlStruct]) -> None:
        super().__init__(session, writer, dds_c_t.publication_matched_status())

    def write(self, sample: bytes | bytearray | memoryview) -> None:
        """Publish one sample; HardwareError if DDS refuses it."""
        ret = ddspy_write(self._ref, sample)
        if ret < 0:
            raise HardwareError(f"DDS write on {self.entity.topic.name} failed (return code {ret})")


class RawReader(_Endpoint):
    """Takes CDR samples (bytes, header included) from one topic; ``wait`` blocks until data or ``wake``."""

    _MATCHED_STATUS = "dds_get_subscription_matched_status"

    def __init__(self, session: DdsSession, reader: DataReader[IdlStruct]) -> None:
        super().__init__(session, reader, dds_c_t.subscription_matched_status())
        participant = session.participant
        mask = SampleState.NotRead | ViewState.Any | InstanceState.Any
        self._condition = session._own(ReadCondition(reader, mask))
        self._guard = session._own(GuardCondition(participant))
        self._waitset = session._own(WaitSet(participant))
        self._waitset.attach(self._condition)
        self._waitset.attach(self._guard)

    def take(self, max_samples: int = 16) -> list[bytes]:
        """Remove and return up to ``max_samples`` pending samples (valid data only), oldest first."""
        got = ddspy_take(self._ref, max_samples)
        if isinstance(got, int):
            raise HardwareError(f"DDS take on {self.entity.topic.name} failed (return code {got})")
        return [data for data, info in got if info.valid_data]

    def wait(self, timeout_s: float) -> None:
        """Block (GIL released) until a sample is pending, :meth:`wake` is called, or ``timeout_s`` passes."""
        self._waitset.wait(int(timeout_s * 1e9))
        if self._guard.read():
            self._guard.set(False)

    def wake(self) -> None:
        """Make a blocked :meth:`wait` return now (for shutting a reader thread down)."""
        self._guard.set(True)


def _poll(predicate: Callable[[], bool], timeout_s: float, period_s: float = 0.002) -> bool:
    """Poll ``predicate`` until it holds or ``timeout_s`` passes (discovery has no event we can wait on here)."""
    event = threading.Event()
    deadline = time.monotonic() + timeout_s
    while True:
        if predicate():
            return True
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return False
        event.wait(min(period_s, remaining))

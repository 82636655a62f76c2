"""``PolicyTick``: one policy period — requests, remote, policy, safety, mode command, publish, blackbox row.

The daemon's control logic, called by a ``Periodic`` at the policy's rate. It allocates nothing in steady state;
in RUN after the hand-over with no trigger on, the safety check and filter are one compiled call and so is the
blackbox row (the package docstring, ``g1stack.deploy.loop``). ``SafetyEvent`` is a trigger as the tick records it.
"""

from __future__ import annotations

import math
import queue
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from g1stack.deploy import kernels
from g1stack.deploy.inputs import RemoteChords
from g1stack.deploy.loop.mailboxes import CommandMailbox, StateMailbox
from g1stack.deploy.loop.packed import CommandRows
from g1stack.deploy.loop.requests import Request
from g1stack.deploy.loop.writer import CommandWriterLike
from g1stack.deploy.monitors import LoopMonitors
from g1stack.deploy.safety import TRIGGERS, SafetyAction, SafetyLayer, SafetyVerdict, Trigger
from g1stack.deploy.state_machine import Mode, StateMachine, Transition, TransitionRefused
from g1stack.deploy.telemetry import Blackbox, CommandKind
from g1stack.hw_drivers.types import JointCommand, RobotState

if TYPE_CHECKING:
    from g1stack.deploy.policy_runtime import PolicyRuntime

_TRIGGER_CODE = {t: i + 1 for i, t in enumerate(TRIGGERS)}
_TRIGGER_CODE[Trigger.NONE] = 0
_NO_TRIGGER = Trigger.NONE
_INT = tuple(range(8))
"""_INT[e]: the plain int of a small IntEnum member e (a tuple index, the cheapest conversion there is)."""
_KIND_OF_MODE = tuple(CommandKind(int(m)) for m in sorted(Mode))
"""CommandKind of each Mode, indexed by the mode's value (CommandKind(int(mode)) costs ~0.5 µs per tick)."""


@dataclass
class SafetyEvent:
    """A safety trigger as recorded (rising edge of a non-ok verdict)."""

    time: float
    trigger: str
    action: str
    reason: str
    mode: str
    """Mode when it fired."""
    acted: str
    """What the daemon did: ``DAMP``, ``ESTOP`` or ``none`` (already damping)."""

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


class PolicyTick:
    """One policy period: the daemon's control logic, called by a Periodic (``__call__(now, lateness)``).

    Args:
        runtime: a loaded PolicyRuntime (or None: no policy until one is loaded).
        safety: the SafetyLayer (backend joint order).
        machine: the StateMachine.
        states, commands: the mailboxes shared with the writer.
        writer: the CommandWriter, or a writer process's proxy (its watchdog flags are checked every tick).
        blackbox: the ring the tick writes.
        chords: wireless-remote chords (None: ignore the remote).
        on_event(kind, payload): called on transitions, safety events, watchdog trips and errors (rare; may
            allocate and log).
        startup: ``passive`` | ``damp`` | ``stand`` | ``run`` (the first tick's request).
        period_s: the policy period, s (telemetry marks ticks that woke more than a period late).
    """

    def __init__(
        self,
        *,
        runtime: PolicyRuntime | None,
        safety: SafetyLayer,
        machine: StateMachine,
        states: StateMailbox,
        commands: CommandMailbox,
        writer: CommandWriterLike | None,
        blackbox: Blackbox,
        chords: RemoteChords | None,
        on_event: Callable[[str, dict[str, Any]], None],
        startup: str = "passive",
        has_imu: bool = True,
        period_s: float = 0.02,
        monitors: LoopMonitors | None = None,
    ) -> None:
        self.runtime = runtime
        self.period_s = float(period_s)
        """The policy period, s."""
        self.safety = safety
        self.machine = machine
        self.states = states
        self.commands = commands
        self.writer = writer
        self.blackbox = blackbox
        self.chords = chords
        self.on_event = on_event
        if states.joint_names == tuple(machine.joint_names):
            self.state = states.reader_state(has_imu=has_imu)  # a PackedState's: read_into is one copy
        else:
            self.state = RobotState.allocate(machine.joint_names, has_imu=has_imu)
        """The tick's own copy of the latest state."""
        self._packed = states.reader if states.reader is not None and states.reader.state is self.state else None
        self._cmd_rows = CommandRows((5, len(machine.joint_names)))
        self.requests: queue.SimpleQueue[Request] = queue.SimpleQueue()
        self.velocity = np.zeros(3)
        """Commanded base velocity (vx m/s, vy m/s, yaw rate rad/s) given to policies that read velocity_command."""
        self.tick = 0
        self.safety_events: list[SafetyEvent] = []
        self.transitions: list[Transition] = []
        self._last_trigger = Trigger.NONE
        self._startup: str | None = startup
        self._auto_run = startup == "run"
        self.row_kernel = kernels.AVAILABLE
        """Write RUN rows of the blackbox with kernels.blackbox_row (False: numpy; the tests compare the two)."""
        self.expired_requests = 0
        """Requests dropped unrun: their sender had given up (timed out) before the tick reached them."""
        self.extra_handlers: dict[str, Callable[[Request, float], None]] = {}
        """Request ops handled by the daemon (load-policy swap, quit…): op → handler(request, now)."""
        self.monitors = monitors or LoopMonitors(safety.config, tuple(machine.joint_names), self.period_s)
        """The loop triggers (writer heartbeat, overrun rate, frozen encoder), checked every tick after the layer's."""

    # -- requests --------------------------------------------------------------------------------------------------

    def submit(self, request: Request) -> Request:
        """Queue a request for the next tick (thread-safe); wait on ``request.done``."""
        self.requests.put(request)
        return request

    def _transition(self, op: str, now: float, *, cause: str, reason: str = "") -> Transition | None:
        """Apply a transition request and its side effects. Raises TransitionRefused."""
        machine, state, runtime = self.machine, self.state, self.runtime
        source = machine.mode
        if op == "run" and runtime is None:
            raise TransitionRefused("run: no policy loaded (`ctl load-policy PATH` in DAMP)")
        machine.policy_ready = runtime is not None
        target = machine.check(op, now)
        if target is Mode.RUN and source is not Mode.RUN:
            assert runtime is not None  # only "run" enters RUN, refused above without a runtime
            # Warm the observation history with the current state before the first policy command counts.
            runtime.reset(state)
        transition = machine.request(op, now, state.q, cause=cause, reason=reason)
        if transition is not None:
            if target is Mode.STAND and source in (Mode.PASSIVE, Mode.DAMP):
                self.safety.reset(state)  # arming: the rate limit starts from the measured pose
                self.monitors.reset()
            self._record(transition)
        return transition

    def _force(self, target: Mode, now: float, *, op: str, cause: str, reason: str) -> Transition | None:
        transition = self.machine.force(target, now, op=op, cause=cause, reason=reason)
        if transition is not None:
            self._record(transition)
        return transition

    def _record(self, transition: Transition) -> None:
        self.transitions.append(transition)
        self.on_event("transition", transition.as_dict())

    def _handle_requests(self, now: float) -> None:
        while not self.requests.empty():
            try:
                request = self.requests.get_nowait()
            except queue.Empty:
                return
            if not request.take(time.monotonic()):
                self.expired_requests += 1
                continue
            try:
                handler = self.extra_handlers.get(request.op)
                if handler is not None:
                    handler(request, now)
                    continue
                if request.op == "set_velocity":
                    np.copyto(self.velocity, request.args["velocity"])
                    request.reply(ok=True, velocity=self.velocity.tolist())
                    continue
                reason = str(request.args.get("reason", ""))
                transition = self._transition(request.op, now, cause=request.cause, reason=reason)
                request.reply(ok=True, state=self.machine.mode.name, changed=transition is not None)
            except TransitionRefused as exc:
                request.reply(ok=False, error=str(exc), state=self.machine.mode.name)
            except Exception as exc:  # a bad request must not stop the loop
                request.reply(ok=False, error=f"{type(exc).__name__}: {exc}", state=self.machine.mode.name)

    # -- the tick --------------------------------------------------------------------------------------------------

    def __call__(self, now: float, lateness: float) -> None:
        clock = time.perf_counter
        t_start = clock()
        state, machine = self.state, self.machine
        states = self.states
        states.read_into(state)
        if not self.requests.empty():
            self._handle_requests(now)
        if self._startup is not None:
            self._startup_step(now)
        writer = self.writer
        if writer is not None:
            if writer.watchdog_tripped:
                self._force(Mode.DAMP, now, op="damp", cause="watchdog", reason=writer.watchdog_reason)
            elif writer.write_failing and machine.mode in (Mode.STAND, Mode.RUN):
                reason = f"the backend refused {writer.consecutive_write_failures} writes in a row"
                self._force(Mode.DAMP, now, op="damp", cause="watchdog", reason=reason)
                self.on_event("error", {"time": now, "reason": reason})
        chords = self.chords
        if chords is not None:
            op = chords.update(state.wireless_remote)
            if op is not None:
                self._remote(op, now)

        # Policy (RUN only): the observation history was warmed by runtime.reset when RUN was entered.
        runtime = self.runtime
        obs = action = policy_cmd = None
        t_obs = t_inf = 0.0
        if machine.mode is Mode.RUN:
            assert runtime is not None  # RUN is refused without a runtime (_transition)
            policy_cmd = runtime.step(state, self.velocity)
            obs, action = runtime.obs, runtime.raw_action
            timings = runtime.timings
            t_obs, t_inf = timings.obs_s, timings.inference_s + timings.decode_s
        t_policy = clock()

        # Safety: every tick, every mode; a trigger acts in this same tick. In RUN after the hand-over, with no
        # trigger on, the state machine will pass the policy's command through unchanged if nothing fires: the check
        # and the filter of that command are then one call (check_and_filter; its verdict is check()'s, and its
        # command filter()'s when the verdict is ok, None otherwise).
        safety = self.safety
        filtered = None
        if policy_cmd is not None and self._last_trigger is Trigger.NONE and machine.handed_over(now):
            packed = self._packed
            buffer = packed.buffer if packed is not None and states.read_packed else None
            verdict = safety.check_and_filter(state, obs, action, policy_cmd, now=now, packed=buffer)
            filtered = safety.filtered
        else:
            verdict = safety.check(state, obs, action, now=now)
        loop_verdict = self.monitors.check(state, now, writer.heartbeat if writer is not None else math.nan)
        if not loop_verdict.ok and (
            verdict.ok or loop_verdict.action > verdict.action or loop_verdict.trigger is Trigger.WRITER
        ):
            # A wedged writer explains the stale states that come with it: it is the reason reported.
            verdict, filtered = loop_verdict, None
        trigger = verdict.trigger
        if trigger is not self._last_trigger:
            self._last_trigger = trigger
            if not verdict.ok:
                self._safety_event(verdict, now)
        elif not verdict.ok and verdict.action is SafetyAction.ESTOP and machine.mode is not Mode.ESTOP:
            self._force(Mode.ESTOP, now, op="estop", cause="safety", reason=verdict.reason)
        elif not verdict.ok and machine.mode in (Mode.STAND, Mode.RUN):
            # A trigger that stays on (e.g. a fall) and someone re-armed meanwhile: damp again.
            self._force(Mode.DAMP, now, op="damp", cause="safety", reason=verdict.reason)

        mode = machine.mode
        if filtered is not None and mode is Mode.RUN:
            cmd = filtered  # what machine.command(now, policy_cmd) and safety.filter would have given
            machine.note_sent(cmd)
        else:
            if mode is not Mode.RUN:
                policy_cmd = None
            cmd = machine.command(now, policy_cmd)
            if mode is Mode.STAND or mode is Mode.RUN:
                cmd = safety.filter(cmd, state)
                machine.note_sent(cmd)
        t_safety = clock()

        self.commands.publish(cmd, _KIND_OF_MODE[mode], self.tick, now)
        self.monitors.note_command(cmd)
        if writer is not None and writer.watchdog_tripped and (mode is Mode.DAMP or mode is Mode.ESTOP):
            writer.acknowledge()  # the loop is back and sends damping itself

        bb = self.blackbox
        i = bb.next_row()
        block = self._cmd_rows(cmd)
        packed = self._packed
        ref_frame = runtime.tick - 1 if obs is not None and runtime is not None and runtime.motion is not None else -1
        seq = state.seq
        if (
            self.row_kernel
            and obs is not None
            and action is not None  # (set with obs)
            and block is not None
            and packed is not None
            and states.read_packed
            and type(seq) is int
            and type(now) is float
            and type(lateness) is float
            and bb.obs.shape[1] == obs.shape[1]
        ):
            # The whole row in one compiled call (RUN; the types it was compiled for). t_tick: the tick up to here.
            kernels.blackbox_row(bb.scalars, i, now, self.tick, _INT[mode], seq, now - state.timestamp,
                                 0 if trigger is _NO_TRIGGER else _TRIGGER_CODE[trigger], _INT[verdict.action],
                                 lateness, t_obs, t_inf, t_safety - t_policy, clock() - t_start,
                                 lateness > self.period_s, ref_frame, bb.wide, packed.buffer, block, bb.obs, obs,
                                 bb.action, action)  # fmt: skip
        else:
            self._record_arrays(i, cmd, block, obs, action)
            # The row's scalars in one write, in telemetry.SCALAR_FIELDS order. t_tick: the tick up to here.
            bb.scalars[i] = (
                now,
                self.tick,
                mode,
                seq,
                now - state.timestamp,
                0 if trigger is _NO_TRIGGER else _TRIGGER_CODE[trigger],  # (an Enum's hash is Python code)
                verdict.action,
                lateness,
                t_obs,
                t_inf,
                t_safety - t_policy,
                clock() - t_start,
                lateness > self.period_s,  # woke up after the next deadline had already passed
                ref_frame,
            )
        bb.commit()
        self.tick += 1
        # Overran: this tick ends after the next deadline (wake-up lateness + its own duration > one period).
        self.monitors.note_tick(lateness + (clock() - t_start) > self.period_s)

    def _record_arrays(
        self, i: int, cmd: JointCommand, block: np.ndarray | None, obs: np.ndarray | None, action: np.ndarray | None
    ) -> None:
        """Fill the array columns of blackbox row ``i`` (not committed); ``block``: ``cmd``'s (5, n) rows or None."""
        bb, state = self.blackbox, self.state
        packed = self._packed
        if packed is not None and self.states.read_packed:  # checked intact by this tick's read_into
            bb.state_rows[i] = packed.state_columns  # q, dq, imu_quat, imu_gyro in one copy
        else:
            np.copyto(bb.q[i], state.q)
            np.copyto(bb.dq[i], state.dq)
            np.copyto(bb.imu_quat[i], state.imu_quat)
            np.copyto(bb.imu_gyro[i], state.imu_gyro)
        if obs is not None and bb.obs.shape[1] == obs.shape[1]:
            bb.obs[i] = obs  # (1, D) into a (D,) row: numpy drops the leading 1
            bb.action[i] = action
        else:
            bb.obs[i].fill(np.nan)
            bb.action[i].fill(np.nan)
        if block is not None:
            bb.cmd_rows[i] = block  # the five command fields in one copy
        else:
            np.copyto(bb.cmd_q[i], cmd.q)
            np.copyto(bb.cmd_dq[i], cmd.dq)
            np.copyto(bb.cmd_kp[i], cmd.kp)
            np.copyto(bb.cmd_kd[i], cmd.kd)
            np.copyto(bb.cmd_tau[i], cmd.tau)

    def _safety_event(self, verdict: SafetyVerdict, now: float) -> None:
        machine = self.machine
        mode = machine.mode
        acted = "none"
        if verdict.action is SafetyAction.ESTOP:
            if self._force(Mode.ESTOP, now, op="estop", cause="safety", reason=verdict.reason) is not None:
                acted = "ESTOP"
        elif (
            mode in (Mode.STAND, Mode.RUN)
            and self._force(Mode.DAMP, now, op="damp", cause="safety", reason=verdict.reason) is not None
        ):
            acted = "DAMP"
        event = SafetyEvent(now, verdict.trigger.value, verdict.action.name, verdict.reason, mode.name, acted)
        self.safety_events.append(event)
        self.on_event("safety", event.as_dict())

    def _remote(self, op: str, now: float) -> None:
        try:
            self._transition(op, now, cause="remote")
        except TransitionRefused as exc:
            self.on_event("refused", {"time": now, "cause": "remote", "op": op, "reason": str(exc)})

    def _startup_step(self, now: float) -> None:
        """The startup sequence: the first tick asks for the configured mode; ``run`` waits for STAND to finish."""
        machine = self.machine
        if self._startup == "passive":
            self._startup = None
            return
        if self._startup in ("damp", "stand"):
            op, self._startup = self._startup, None
            self._try(op, now, "startup")
            return
        # run: stand first, then run as soon as the blend is complete (only while nobody changed the mode).
        if machine.mode is Mode.PASSIVE or machine.mode is Mode.DAMP:
            if self._auto_run and self.tick == 0:
                self._try("stand", now, "startup")
            else:
                self._startup = None  # someone (or a safety trigger) took the robot out of the sequence
        elif machine.mode is Mode.STAND and machine.stand_complete(now):
            self._startup = None
            self._try("run", now, "startup")
        elif machine.mode is not Mode.STAND:
            self._startup = None

    def _try(self, op: str, now: float, cause: str) -> None:
        try:
            self._transition(op, now, cause=cause)
        except TransitionRefused as exc:
            self.on_event("refused", {"time": now, "cause": cause, "op": op, "reason": str(exc)})

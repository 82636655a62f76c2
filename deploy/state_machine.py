"""The daemon's operating modes, their transitions, and the command each mode sends (pure logic, no threads).

::

              stand                         run (stand blend complete, policy loaded)
    PASSIVE ─────────┐                ┌───────────────────────┐
       │ damp        ▼      stand     │                       ▼
       └──────▶ DAMP ─────────────▶ STAND ◀───── stand ───── RUN
                 ▲ ▲  ◀── stop/damp ──┘                       │
                 │ └───────────────── stop/damp / safety ─────┘
                 │ reset
               ESTOP ◀── estop (from any mode; safety triggers configured ESTOP) ── latched until reset

=========  =================================================================================================
mode       command (every policy tick, backend joint order)
=========  =================================================================================================
PASSIVE    zero torque: kp = kd = 0, τ = 0 (the motors are free)
DAMP       the damping command: kp = 0, kd = ``damping_kd``, q*, dq*, τ = 0
STAND      from the command in force when STAND was entered (q*₀, kp₀, kd₀) to the default pose and the stand gains
           over ``stand_s``, α = clip((t − t₀) / stand_s, 0, 1), s = α²·(3 − 2α) (smoothstep: zero target
           velocity at both ends)::

               q*  = q*₀ + s·(q_default − q*₀)       where kp₀ = 0 (coming from DAMP/PASSIVE): q*₀ = measured q
               kp  = kp₀ + α·(kp_stand − kp₀)
               kd  = kd₀ + α·(kd_stand − kd₀)
               dq* = (1 − α)·dq*₀,  τ = (1 − α)·τ₀

           so the torque is continuous at the switch (every field as the tick before) and, from DAMP, starts at
           −kd·dq exactly as damping did.
RUN        the policy's command, blended in from the STAND command in force at entry over ``run_blend_s``:
           β = clip((t − t₀) / run_blend_s, 0, 1), every field ``(1 − β)·stand + β·policy``.
ESTOP      the damping command, latched: only ``reset`` leaves it (to DAMP).
=========  =================================================================================================

Leaving RUN for STAND starts the STAND blend from the last RUN command (torque-continuous again); leaving it for
DAMP or ESTOP is immediate (that is what a safety trigger asks for). ``run`` is refused unless the STAND blend is
complete and a policy is loaded; every refusal says why.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from g1stack.hw_drivers.types import JointCommand


class Mode(enum.IntEnum):
    """Operating mode; the value is what telemetry records."""

    PASSIVE = 0
    DAMP = 1
    STAND = 2
    RUN = 3
    ESTOP = 4


OPS: tuple[str, ...] = ("passive", "damp", "stop", "stand", "run", "estop", "reset")
"""Transition requests: ``stop`` is an alias of ``damp``."""

_TARGET = {
    "passive": Mode.PASSIVE,
    "damp": Mode.DAMP,
    "stop": Mode.DAMP,
    "stand": Mode.STAND,
    "run": Mode.RUN,
    "estop": Mode.ESTOP,
    "reset": Mode.DAMP,
}
_ALLOWED_FROM: dict[str, frozenset[Mode]] = {
    "passive": frozenset({Mode.PASSIVE, Mode.DAMP}),
    "damp": frozenset({Mode.PASSIVE, Mode.DAMP, Mode.STAND, Mode.RUN}),
    "stop": frozenset({Mode.PASSIVE, Mode.DAMP, Mode.STAND, Mode.RUN}),
    "stand": frozenset({Mode.PASSIVE, Mode.DAMP, Mode.STAND, Mode.RUN}),
    "run": frozenset({Mode.STAND, Mode.RUN}),
    "estop": frozenset(Mode),
    "reset": frozenset({Mode.ESTOP}),
}
_HINT = {
    "passive": "go to DAMP first",
    "damp": "ESTOP is latched: `reset` first",
    "stop": "ESTOP is latched: `reset` first",
    "stand": "ESTOP is latched: `reset` first",
    "run": "STAND first (run is only entered from a completed STAND)",
    "reset": "reset only leaves ESTOP",
}


def smoothstep(alpha: float) -> float:
    """α²·(3 − 2α) for α clipped to [0, 1]: 0 → 0, 0.5 → 0.5, 1 → 1, zero slope at both ends."""
    a = 0.0 if alpha < 0.0 else 1.0 if alpha > 1.0 else alpha
    return a * a * (3.0 - 2.0 * a)


class TransitionRefused(Exception):
    """A transition request that the current mode does not allow; ``str(exc)`` says why."""


@dataclass(frozen=True)
class Transition:
    """One mode change, as telemetry and the session log record it."""

    time: float
    """time.monotonic() of the tick that made it, s."""
    source: Mode
    target: Mode
    op: str
    """The request (one of OPS)."""
    cause: str
    """Who asked: ``api``, ``remote``, ``keyboard``, ``safety``, ``watchdog``, ``startup``, ``shutdown``, ``error``."""
    reason: str = ""
    """Why, in words (the safety trigger's reason, the client's request)."""

    def as_dict(self) -> dict[str, object]:
        return {
            "time": self.time,
            "source": self.source.name,
            "target": self.target.name,
            "op": self.op,
            "cause": self.cause,
            "reason": self.reason,
        }


class StateMachine:
    """Modes, transitions and the per-mode command (see the module docstring). Not thread-safe: one owner (the
    policy loop) calls ``request`` and ``command``; others read ``mode``.

    Args:
        joint_names: backend joint order of every array.
        default_q: STAND target pose, rad. Shape: (n,).
        stand_kp, stand_kd: STAND gains, N·m/rad and N·m·s/rad. Shape: (n,).
        damping_kd: kd of the DAMP / ESTOP command, N·m·s/rad (scalar or (n,)).
        stand_s: STAND interpolation time, s.
        run_blend_s: hand-over time into RUN, s.
    """

    def __init__(
        self,
        joint_names: tuple[str, ...],
        *,
        default_q: np.ndarray,
        stand_kp: np.ndarray,
        stand_kd: np.ndarray,
        damping_kd: float | np.ndarray,
        stand_s: float,
        run_blend_s: float,
    ) -> None:
        self.joint_names = tuple(joint_names)
        n = len(self.joint_names)
        self.default_q = np.array(default_q, dtype=np.float64).reshape(n)
        self.stand_kp = np.array(stand_kp, dtype=np.float64).reshape(n)
        self.stand_kd = np.array(stand_kd, dtype=np.float64).reshape(n)
        self.stand_s = float(stand_s)
        self.run_blend_s = float(run_blend_s)
        self.mode = Mode.PASSIVE
        """The current mode."""
        self.entered_at = float("-inf")
        """time.monotonic() when the current mode was entered, s."""
        self.policy_ready = False
        """Set by the owner: a policy is loaded (``run`` is refused otherwise)."""
        self._zero = JointCommand.zeros(self.joint_names)
        self._damping = JointCommand.damping(self.joint_names, np.broadcast_to(damping_kd, (n,)).astype(np.float64))
        self._out = JointCommand.zeros(self.joint_names)
        # The command last returned or sent (what the blends start from). A reference, not a copy: the buffer it names
        # is only rewritten by the next tick's command, after any transition of that tick has copied it.
        self._last: JointCommand = self._zero
        self._start = JointCommand.zeros(self.joint_names)  # blend start of STAND / RUN
        self._tmp = np.zeros(n)

    # -- queries ---------------------------------------------------------------------------------------------------

    def blend_progress(self, now: float) -> float:
        """α of the STAND blend or β of the RUN hand-over at ``now``, in [0, 1]; 1.0 in the other modes."""
        if self.mode is Mode.STAND:
            return self._progress(now, self.stand_s)
        if self.mode is Mode.RUN:
            return self._progress(now, self.run_blend_s)
        return 1.0

    def stand_complete(self, now: float) -> bool:
        """True in STAND once the interpolation has reached the default pose and the stand gains."""
        return self.mode is Mode.STAND and self._progress(now, self.stand_s) >= 1.0

    def handed_over(self, now: float) -> bool:
        """True in RUN once the hand-over is complete at ``now`` (s): ``command(now, policy_cmd)`` then returns
        ``policy_cmd`` itself, so the tick can filter the policy's command before asking for it."""
        if self.mode is not Mode.RUN:
            return False
        duration = self.run_blend_s
        return duration <= 0.0 or (now - self.entered_at) / duration >= 1.0

    def _progress(self, now: float, duration: float) -> float:
        if duration <= 0.0:
            return 1.0
        a = (now - self.entered_at) / duration
        return 0.0 if a < 0.0 else 1.0 if a > 1.0 else a

    def check(self, op: str, now: float) -> Mode:
        """The mode ``op`` would lead to from here; TransitionRefused (with the reason) if it is not allowed."""
        if op not in _TARGET:
            raise TransitionRefused(f"unknown transition {op!r}; known: {', '.join(OPS)}")
        if self.mode not in _ALLOWED_FROM[op]:
            raise TransitionRefused(f"{op} is not allowed from {self.mode.name}: {_HINT.get(op, '')}".rstrip(": "))
        if op == "run" and self.mode is Mode.STAND:
            if not self.policy_ready:
                raise TransitionRefused("run: no policy loaded (`ctl load-policy PATH` in DAMP)")
            if not self.stand_complete(now):
                left = (1.0 - self._progress(now, self.stand_s)) * self.stand_s
                raise TransitionRefused(f"run: STAND is still blending to the default pose ({left:.2f} s left)")
        return _TARGET[op]

    # -- transitions -----------------------------------------------------------------------------------------------

    def request(
        self, op: str, now: float, measured_q: np.ndarray, *, cause: str = "api", reason: str = ""
    ) -> Transition | None:
        """Apply ``op`` at time ``now`` (s); returns the Transition, or None when already there (no change).

        ``measured_q`` (rad, (n,)) is where STAND starts from for joints without position control. Raises
        TransitionRefused when the mode does not allow ``op``.
        """
        target = self.check(op, now)
        if target is self.mode:
            return None  # stand in STAND, run in RUN, damp in DAMP: nothing to restart
        source = self.mode
        if target is Mode.STAND:
            # Blend from what the motors were last told; targets of joints without kp from where they are.
            self._start.copy_from(self._last)
            np.copyto(self._start.q, measured_q, where=self._start.kp <= 0.0)
            np.copyto(self._start.q, measured_q, where=~np.isfinite(self._start.q))
        elif target is Mode.RUN:
            self._start.copy_from(self._last)
        self.mode = target
        self.entered_at = now
        return Transition(now, source, target, op, cause, reason)

    def force(self, target: Mode, now: float, *, op: str, cause: str, reason: str = "") -> Transition | None:
        """Go to DAMP or ESTOP whatever the mode (safety triggers, watchdog, shutdown); ESTOP stays ESTOP."""
        if target not in (Mode.DAMP, Mode.ESTOP):
            raise ValueError(f"force() only goes to DAMP or ESTOP, not {target.name}")
        if self.mode is target or (self.mode is Mode.ESTOP and target is Mode.DAMP):
            return None
        source, self.mode, self.entered_at = self.mode, target, now
        return Transition(now, source, target, op, cause, reason)

    # -- the command -----------------------------------------------------------------------------------------------

    def command(self, now: float, policy_cmd: JointCommand | None = None) -> JointCommand:
        """The command of the current mode at ``now`` (s): the machine's own buffer (overwritten by the next call),
        or, in RUN once the hand-over is complete, ``policy_cmd`` itself.

        ``policy_cmd``: the policy's command this tick (required in RUN). Allocates nothing.
        """
        mode = self.mode
        if mode is Mode.PASSIVE:
            out = self._zero
        elif mode is Mode.DAMP or mode is Mode.ESTOP:
            out = self._damping
        elif mode is Mode.STAND:
            out = self._out
            a = self._progress(now, self.stand_s)
            s = a * a * (3.0 - 2.0 * a)
            start, tmp = self._start, self._tmp
            np.subtract(self.default_q, start.q, out=tmp)
            np.multiply(tmp, s, out=tmp)
            np.add(start.q, tmp, out=out.q)
            np.subtract(self.stand_kp, start.kp, out=tmp)
            np.multiply(tmp, a, out=tmp)
            np.add(start.kp, tmp, out=out.kp)
            np.subtract(self.stand_kd, start.kd, out=tmp)
            np.multiply(tmp, a, out=tmp)
            np.add(start.kd, tmp, out=out.kd)
            np.multiply(start.dq, 1.0 - a, out=out.dq)
            np.multiply(start.tau, 1.0 - a, out=out.tau)
        else:  # RUN
            if policy_cmd is None:
                raise ValueError("RUN needs the policy's command")
            b = self._progress(now, self.run_blend_s)
            if b >= 1.0:
                out = policy_cmd  # hand-over complete: the policy's own buffer, no copy
            else:
                out = self._out
                start, tmp = self._start, self._tmp
                for src, base, dst in (
                    (policy_cmd.q, start.q, out.q),
                    (policy_cmd.dq, start.dq, out.dq),
                    (policy_cmd.kp, start.kp, out.kp),
                    (policy_cmd.kd, start.kd, out.kd),
                    (policy_cmd.tau, start.tau, out.tau),
                ):
                    np.subtract(src, base, out=tmp)
                    np.multiply(tmp, b, out=tmp)
                    np.add(base, tmp, out=dst)
        self._last = out
        return out

    def note_sent(self, cmd: JointCommand) -> None:
        """Tell the machine what actually left (after the safety filter): the next blend starts from it.

        Kept by reference: ``cmd``'s buffer must stay untouched until the next ``command`` call.
        """
        self._last = cmd

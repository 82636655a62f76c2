"""The daemon's control operations: the control API's requests (``handle``) and the ops the policy tick runs for it.

Two threads, kept apart by function:

- ``handle``, ``load_policy``, ``set_velocity``, ``select_motion`` run on the caller's thread (the control server's,
  a test's): they check and prepare (a policy is loaded and timed here, off the tick), then submit a request to the
  tick (``Daemon.request``) and return its reply;
- ``swap_policy``, ``restart_motion``, ``quit_daemon`` are the tick's ``extra_handlers``: they run at the start of a
  policy tick, between two periods, and only swap references (no loading, no allocation but the reply).
"""

from __future__ import annotations

import logging
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from g1stack.contract.errors import ContractMismatch
from g1stack.deploy import view_feed
from g1stack.deploy.admission import check_inference_time
from g1stack.deploy.daemon.building import timing_text
from g1stack.deploy.daemon.standing import stand_pose
from g1stack.deploy.errors import PolicyLoadError, PolicyTooSlow
from g1stack.deploy.loop import Request
from g1stack.deploy.state_machine import Mode

if TYPE_CHECKING:
    from g1stack.deploy.daemon.lifecycle import Daemon

log = logging.getLogger("g1stack.deploy.daemon")  # the package's name, as before it was a package (session logs)

# -- on the policy tick --------------------------------------------------------------------------------------------


def swap_policy(daemon: Daemon, req: Request, now: float) -> None:
    """Swap in ``req.args["runtime"]`` and its blackbox ``columns`` (DAMP or PASSIVE only)."""
    tick, machine, blackbox = daemon.tick, daemon.machine, daemon.blackbox
    assert tick is not None and machine is not None and blackbox is not None  # the tick runs: all three are built
    if machine.mode not in (Mode.DAMP, Mode.PASSIVE):
        req.reply(ok=False, error=f"load-policy is refused in {machine.mode.name}: stop (DAMP) first")
        return
    runtime = req.args["runtime"]
    obs, action = req.args["columns"]
    tick.runtime = runtime
    daemon.runtime = runtime
    machine.default_q[...] = stand_pose(daemon.robot, machine.joint_names, runtime)
    blackbox.install(obs, action)
    machine.policy_ready = True
    req.reply(ok=True, state=machine.mode.name, policy=runtime.summary())


def restart_motion(daemon: Daemon, req: Request, now: float) -> None:
    """Rewind the loaded policy's motion to its first frame (in RUN; otherwise RUN starts it there anyway)."""
    tick, machine = daemon.tick, daemon.machine
    assert tick is not None and machine is not None  # the tick runs: both are built
    if machine.mode == Mode.RUN and tick.runtime is not None:
        # What entering RUN does: rewind the reference to its first row, re-align its heading with the robot's
        # and refill the observation history (one-off allocations, as on every RUN entry).
        tick.runtime.reset(tick.state)
        req.reply(ok=True, state=machine.mode.name, restarted=True)
    else:
        req.reply(ok=True, state=machine.mode.name, restarted=False, note="the motion starts at its first frame on RUN")


def quit_daemon(daemon: Daemon, req: Request, now: float) -> None:
    """DAMP in this tick, then stop the daemon (``ctl quit``, the keyboard's quit)."""
    tick, machine = daemon.tick, daemon.machine
    assert tick is not None and machine is not None  # the tick runs: both are built
    tick._force(Mode.DAMP, now, op="damp", cause=req.cause, reason="quit")
    req.reply(ok=True, state=machine.mode.name)
    daemon.stop(f"quit ({req.cause})")


# -- on the caller's thread ----------------------------------------------------------------------------------------


def load_policy(daemon: Daemon, path: str | os.PathLike[str], *, sha256: str | None = None) -> dict[str, Any]:
    """Load, check and swap in a policy; refused unless in DAMP or PASSIVE (the contract checks run first, then
    the inference is timed against the period). ``sha256``: the file must have these bytes."""
    from g1stack.deploy.policy_runtime import PolicyRuntime

    if daemon.mode not in (Mode.DAMP, Mode.PASSIVE):
        return {"ok": False, "error": f"load-policy is refused in {daemon.mode.name}: stop (DAMP) first"}
    backend, blackbox = daemon.backend, daemon.blackbox
    if backend is None or blackbox is None:  # not started: what the swap request would answer
        return {"ok": False, "error": "the policy loop is not running"}
    try:
        runtime = PolicyRuntime.load(
            Path(path).expanduser(), backend_joint_names=backend.joint_names,
            backend_provides=backend.provides, robot=daemon.robot, control_dt=daemon.period_s,
            max_bytes=daemon.config.policy.max_bytes, expected_sha256=sha256,
        )  # fmt: skip
        timing = check_inference_time(runtime, daemon.period_s, daemon.config.policy.max_warmup_fraction)
    except PolicyTooSlow as exc:
        log.warning("load-policy %s refused: %s", path, exc)
        return {"ok": False, "error": str(exc), "refusal": "timing", "p99_ms": exc.p99_s * 1e3}
    except ContractMismatch as exc:
        log.warning("load-policy %s refused: %s", path, exc)
        return {"ok": False, "error": str(exc), "field": exc.field, "refusal": "contract"}
    except PolicyLoadError as exc:
        log.warning("load-policy %s refused: %s", path, exc)
        return {"ok": False, "error": str(exc), "refusal": "load"}
    columns = blackbox.policy_columns(runtime.spec.obs.dim, runtime.spec.action.num_actions)
    reply = daemon.request("swap_policy", runtime=runtime, columns=columns)
    if reply.get("ok"):
        log.info("policy loaded: %s; inference at load: %s", runtime.summary(), timing_text(timing))
    return reply


def set_velocity(daemon: Daemon, velocity: Any) -> dict[str, Any]:
    """``set-command velocity [vx, vy, wz]`` (m/s, m/s, rad/s), clipped to ``run.max_velocity``."""
    try:
        v = np.asarray(velocity, dtype=np.float64).reshape(3)
    except (TypeError, ValueError):
        return {"ok": False, "error": f"velocity must be [vx, vy, wz] numbers, got {velocity!r}"}
    if not np.all(np.isfinite(v)):
        return {"ok": False, "error": "velocity must be finite"}
    runtime = daemon.runtime
    if runtime is not None and not runtime.reads_velocity_command:
        return {"ok": False, "error": "the loaded policy has no term reading velocity_command"}
    limit = np.asarray(daemon.config.run.max_velocity)
    clipped = np.clip(v, -limit, limit)
    reply = daemon.request("set_velocity", velocity=clipped)
    if reply.get("ok") and not np.array_equal(clipped, v):
        reply["clipped"] = True
    return reply


def select_motion(daemon: Daemon, name: Any) -> dict[str, Any]:
    """``set-command motion NAME``: restart the loaded policy's motion from its first frame (now, in RUN; else
    at the next RUN). A policy tracks the one motion its PolicySpec names: any other name is refused, naming it."""
    runtime = daemon.runtime
    motion = runtime.motion if runtime is not None else None
    if motion is None:
        return {"ok": False, "error": "the loaded policy tracks no motion (it has no MotionRef)"}
    if name != motion.ref.id:
        return {
            "ok": False,
            "error": f"the loaded policy tracks only {motion.ref.id!r}, not {name!r}; load-policy a policy "
            "trained on that motion to track it",
        }
    return daemon.request("restart_motion")


def handle(daemon: Daemon, req: dict[str, Any]) -> dict[str, Any]:
    """A control-API request (already envelope-checked) → its reply."""
    op = req["op"]
    if op == "ping":
        return {"ok": True}
    if op == "status":
        return {"ok": True, **daemon.status()}
    if op == "view":
        return view_feed.view_rows(daemon, req.get("since"), req.get("events_since"))
    if op == "view-info":
        return view_feed.view_info(daemon)
    expires_at = float(req.get("expires_at", math.inf))  # set by the server from the client's timeout_s
    if op in ("stand", "run", "stop", "damp", "passive", "estop", "reset"):
        return daemon.request(op, cause="api", reason=str(req.get("reason", ""))[:200], expires_at=expires_at)
    if op == "load-policy":
        path = req.get("path")
        if not isinstance(path, str) or not path:
            return {"ok": False, "error": "load-policy needs 'path': the ONNX file"}
        sha256 = req.get("sha256")
        if sha256 is not None and not isinstance(sha256, str):
            return {"ok": False, "error": "load-policy 'sha256' must be the file's 64 hex digits"}
        return daemon.load_policy(path, sha256=sha256)
    if op == "set-command":
        if "motion" in req:
            return daemon.select_motion(req["motion"])
        if "velocity" not in req:
            return {"ok": False, "error": "set-command needs 'velocity': [vx, vy, wz] (m/s, m/s, rad/s)"}
        return daemon.set_velocity(req["velocity"])
    return {"ok": False, "error": f"op {op!r} is not handled"}

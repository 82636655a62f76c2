"""Realtime set-up of a loop thread: SCHED_FIFO priority and CPU pinning (``RealtimeConfig``), where permitted."""

from __future__ import annotations

import logging
import os

from g1stack.deploy.config import RealtimeConfig

log = logging.getLogger("g1stack.deploy.loop")  # the package's name, as before it was a package (session logs)


def apply_realtime(label: str, config: RealtimeConfig, priority: int) -> str:
    """Give the calling thread SCHED_FIFO ``priority`` and pin it to ``config.cpus`` where permitted.

    Returns one line saying what was applied or why not (also logged: INFO when applied, WARNING when refused).
    Linux applies both to the calling thread only (pid 0), so call it first thing in the thread.
    """
    notes = []
    if config.enabled:
        if not hasattr(os, "sched_setscheduler"):
            notes.append("SCHED_FIFO unavailable on this OS")
        else:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
                notes.append(f"SCHED_FIFO priority {priority}")
            except PermissionError:
                notes.append(
                    f"SCHED_FIFO priority {priority} NOT permitted (needs root or CAP_SYS_NICE, or an rtprio limit; "
                    "docs/deploy/robot_setup.md): running at normal priority"
                )
            except OSError as exc:
                notes.append(f"SCHED_FIFO priority {priority} refused ({exc}): running at normal priority")
    else:
        notes.append("normal priority (realtime.enabled is false)")
    if config.cpus:
        if not hasattr(os, "sched_setaffinity"):
            notes.append("CPU pinning unavailable on this OS")
        else:
            try:
                os.sched_setaffinity(0, set(config.cpus))
                notes.append(f"pinned to CPUs {sorted(config.cpus)}")
            except (OSError, ValueError) as exc:
                notes.append(f"pinning to CPUs {sorted(config.cpus)} refused ({exc})")
    note = f"{label}: " + "; ".join(notes)
    refused = any(("NOT" in n or "refused" in n or "unavailable" in n) for n in notes)
    log.log(logging.WARNING if refused else logging.INFO, "%s", note)
    return note

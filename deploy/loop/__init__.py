"""The two realtime threads of the daemon: the policy loop and the command writer, and what passes between them.

::

               ┌──────────────── command writer (500 Hz, the only thread that touches the backend) ─────────┐
   backend ◀── │ write(latest safe command)  →  read()  →  StateMailbox (fresh data, or a fault)         │
               └──────────────────▲──────────────────────────────────────────────┬───────────────────────┘
                                  │ CommandMailbox                               │ latest state
               ┌──────────────────┴──────── policy loop (the spec's rate, 50 Hz) ▼───────────────────────┐
               │ state → requests/remote → policy (RUN) → safety check → mode command → safety filter     │
               │ → publish → blackbox row                                                                 │
               └──────────────────────────────────────────────────────────────────────────────────────────┘

Why one I/O thread: a backend is driven from one thread (the DDS backend's codecs, a request/response bus), the
robot expects commands at its own rate whatever the policy does, and a hung or slow policy cannot stop the commands:
the writer re-sends the latest command every cycle, and when no new command arrived for K policy periods
(``missed_deadlines_to_damp``) it blends that command into the damping command over ``decay_s`` by itself, latched
until the policy loop has seen it (``acknowledge``). If the policy thread has died it sends damping at once.

Both loops run on absolute deadlines, ``deadline_k = start + k·period`` (no drift: the tick's duration is not
added to the sleep). A tick that ends after the next deadline is an overrun (counted); the next tick then starts
at once, but a loop ``rebase_after_periods`` or more behind re-bases (``start`` moves so the next deadline is now)
rather than running the missed ticks back to back.

The policy tick (``PolicyTick``) and the writer cycle allocate nothing in steady state: every array is allocated
at construction, requests from the control API (rare) are handled at the start of a tick, and the blackbox row
is written into preallocated arrays (file writes happen on the telemetry thread). In RUN after the hand-over with
no trigger on, the safety check and the filter of the policy's command are one compiled call
(``SafetyLayer.check_and_filter``: the state machine would pass that command through unchanged) and the blackbox
row another (``kernels.blackbox_row``); every other tick takes the step-by-step path, with the same results.

Modules, one responsibility each:

============== ===================================================================================================
``realtime``   ``apply_realtime``: SCHED_FIFO priority and CPU pinning of the calling thread
``packed``     ``PackedState`` (a RobotState in one buffer), ``CommandRows`` (a command's (5, n) block)
``mailboxes``  ``StateMailbox`` (writer → tick), ``CommandMailbox`` (tick → writer), ``copy_state``/``copy_command``
``scheduler``  ``Periodic``: a thread on absolute deadlines (``PeriodicLike``: what the daemon reads of one)
``writer``     ``CommandWriter``: the I/O cycle and its watchdog (``CommandWriterLike``: what the tick uses of one)
``requests``   ``Request``: a request to the tick, handed over between threads
``tick``       ``PolicyTick``: one policy period; ``SafetyEvent``
============== ===================================================================================================
"""

from g1stack.deploy.loop.mailboxes import CommandMailbox, StateMailbox, copy_command, copy_state
from g1stack.deploy.loop.packed import CommandRows, PackedState
from g1stack.deploy.loop.realtime import apply_realtime
from g1stack.deploy.loop.requests import Request
from g1stack.deploy.loop.scheduler import Periodic, PeriodicLike
from g1stack.deploy.loop.tick import PolicyTick, SafetyEvent
from g1stack.deploy.loop.writer import CommandWriter, CommandWriterLike

__all__ = [
    "CommandMailbox",
    "CommandRows",
    "CommandWriter",
    "CommandWriterLike",
    "PackedState",
    "Periodic",
    "PeriodicLike",
    "PolicyTick",
    "Request",
    "SafetyEvent",
    "StateMailbox",
    "apply_realtime",
    "copy_command",
    "copy_state",
]

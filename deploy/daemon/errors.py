"""``DaemonError``: the daemon cannot start or keep running (the policy and admission errors are deploy/errors.py's)."""

from __future__ import annotations

from g1stack.contract.errors import G1StackError


class DaemonError(G1StackError):
    """The daemon cannot start or keep running (no state from the backend, a thread died, …)."""

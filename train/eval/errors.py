"""The one error of evaluation: a policy, run folder or option that cannot be evaluated."""

from __future__ import annotations

from g1stack.contract.errors import G1StackError


class EvalError(G1StackError, ValueError):
    """A policy, run folder or evaluation option that cannot be evaluated; the message says what to do."""

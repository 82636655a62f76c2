"""Errors the deploy daemon raises on purpose. Every one is a G1StackError, so the CLI prints it as one line.

Two kinds of refusal to arm, kept apart on purpose:

- ``PolicyLoadError``: the policy file cannot be used at all (missing, empty, truncated, corrupt, not an ONNX model,
  no g1stack contract in its metadata, unreadable metadata). Nothing about the robot was compared.
- ``g1stack.contract.ContractMismatch``: the file is a readable g1stack policy, but its contract does not fit this
  robot, backend or deploy setting; ``field`` names the differing field (``"robot.variant"``, ``"motion.sha256"``).
"""

from __future__ import annotations

from pathlib import Path

from g1stack.contract.errors import FieldError, G1StackError


class PolicyLoadError(G1StackError):
    """A policy (or the reference motion file it names) cannot be read. ``path`` is the file, ``reason`` why."""

    def __init__(self, path: str | Path, reason: str) -> None:
        super().__init__(f"cannot load policy {str(path)!r}: {reason}")
        self.path = str(path)
        self.reason = reason

    def __reduce__(self) -> tuple[type, tuple[str, str]]:
        # Picklable with both arguments (the daemon may report load failures from a worker process).
        return (type(self), (self.path, self.reason))


class DeployConfigError(FieldError, ValueError):
    """A deploy configuration dataclass was built with an invalid value. ``field`` names it (e.g. ``"fall_max_tilt"``),
    ``message`` says what is wrong: the contract's field error (its message, its pickling), as ``SpecError`` is.

    A ValueError, so ``except ValueError`` still catches it.
    """


class PolicyTooSlow(G1StackError):
    """A policy whose inference, timed at load, would not fit the period it must run at (refused before arming).

    ``p99_s`` is the p99 of the timed inference calls, ``period_s`` the policy period, ``fraction`` the allowed share.
    """

    def __init__(self, path: str | Path, p99_s: float, period_s: float, fraction: float, runs: int) -> None:
        super().__init__(
            f"policy {str(path)!r} is too slow for its period: p99 inference {p99_s * 1e3:.2f} ms over {runs} runs "
            f"at load, more than {fraction:.0%} of the {period_s * 1e3:.1f} ms period "
            f"({fraction * period_s * 1e3:.2f} ms; policy.max_warmup_fraction)"
        )
        self.path = str(path)
        self.p99_s = float(p99_s)
        self.period_s = float(period_s)
        self.fraction = float(fraction)
        self.runs = int(runs)

    def __reduce__(self) -> tuple[type, tuple[str, float, float, float, int]]:
        return (type(self), (self.path, self.p99_s, self.period_s, self.fraction, self.runs))


class PolicyImportError(G1StackError):
    """A foreign policy cannot be imported as declared: a convention is missing, ambiguous or contradicted.

    The message names the key (e.g. ``action.scale``) and the evidence the source file offers."""

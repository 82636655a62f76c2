"""Errors of the simulated robot. Each names the file and what to change, and prints as one line in the CLI."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from g1stack.contract.errors import G1StackError


class SimError(G1StackError):
    """Base of the errors raised by g1stack.sim."""


class MjcfError(SimError):
    """An MJCF cannot be loaded, does not fit the robot variant, or does not compile."""

    def __init__(self, path: Path | str, message: str) -> None:
        super().__init__(f"{path}: {message}")
        self.path = Path(path)


class MissingJointsError(MjcfError):
    """The MJCF lacks joints the robot variant needs. ``missing`` lists them in canonical order."""

    def __init__(self, path: Path | str, variant: str, missing: Sequence[str]) -> None:
        self.missing = tuple(missing)
        super().__init__(
            path,
            f"the MJCF lacks {len(self.missing)} joint(s) of robot variant {variant!r}: {', '.join(self.missing)}. "
            "Use the official model (`g1stack assets install`) or add the joints under these names.",
        )


class UnexpectedJointsError(MjcfError):
    """The MJCF has joints that are not G1 joints (they would be simulated but never commanded)."""

    def __init__(self, path: Path | str, variant: str, unexpected: Sequence[str]) -> None:
        self.unexpected = tuple(unexpected)
        super().__init__(
            path,
            f"the MJCF has joint(s) that robot variant {variant!r} does not know: {', '.join(self.unexpected)}. "
            "Remove them from the MJCF (or lock them) — g1stack never leaves a joint unactuated.",
        )


class JointOrderError(MjcfError):
    """The MJCF declares the robot's joints in another order than the SDK order (never silently reordered)."""

    def __init__(self, path: Path | str, expected: Sequence[str], found: Sequence[str]) -> None:
        index = next(
            (i for i, (a, b) in enumerate(zip(expected, found, strict=False)) if a != b),
            min(len(expected), len(found)) - 1,
        )
        self.index = index
        super().__init__(
            path,
            f"joint {index} of the MJCF is {found[index]!r} but the SDK order has {expected[index]!r} there; "
            f"the MJCF order is [{', '.join(found)}]. g1stack maps joints by name and requires the MJCF to "
            "declare them in SDK motor-slot order, so qpos, actuators and policy actions share one order.",
        )


class RenderError(SimError):
    """Offscreen rendering is not available (no usable OpenGL backend) or failed."""

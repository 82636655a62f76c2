"""What every frame codec returns or raises: the encode result with its clamp report, and the decode errors.

Rules shared by all codecs in this package:

- Encoders never wrap around: a finite value outside a field's representable or allowed range is clamped to the
  range edge and the field's name is reported in ``Encoded.clamped``.
- A non-finite input (NaN, ±inf) to a command encoder is rejected with :class:`NonFiniteInput`; it is never clamped to
  a guess and never encoded.
- Decoders validate length, header and checksum and raise :class:`FrameError` whose ``reason`` says which.
"""

from __future__ import annotations

from enum import Enum
from typing import NamedTuple

from g1stack.contract.errors import G1StackError


class FrameFault(str, Enum):  # noqa: UP042 - StrEnum would change str() of a member, which messages print
    """Why a received frame was refused."""

    LENGTH = "length"
    """The frame is shorter or longer than the protocol allows."""
    HEADER = "header"
    """The header (magic) bytes are wrong."""
    CRC = "crc"
    """The checksum does not match the frame's contents."""


class FrameError(G1StackError):
    """A received frame could not be decoded; ``reason`` is the :class:`FrameFault`, ``protocol`` the codec."""

    def __init__(self, protocol: str, reason: FrameFault, detail: str) -> None:
        super().__init__(f"{protocol}: bad {reason.value}: {detail}")
        self.protocol = protocol
        self.reason = reason
        self.detail = detail


class NonFiniteInput(G1StackError, ValueError):
    """A command field is NaN or infinite; ``fields`` names each one (e.g. ``("q[3]", "kd[0]")``)."""

    def __init__(self, protocol: str, fields: tuple[str, ...]) -> None:
        super().__init__(f"{protocol}: refusing to encode non-finite {', '.join(fields)}")
        self.protocol = protocol
        self.fields = fields


class Encoded(NamedTuple):
    """An encoded single frame and the names of the fields that were clamped to fit (empty when none)."""

    frame: bytes
    clamped: tuple[str, ...]

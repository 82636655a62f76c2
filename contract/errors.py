"""Error types shared by every area. The CLI prints any G1StackError as one clear line, no traceback."""

from __future__ import annotations


class G1StackError(Exception):
    """Base of every error g1stack raises on purpose (bad input, missing assets, contract mismatch)."""


class ContractMismatch(G1StackError):
    """A policy's contract does not match the robot, backend or deploy settings it is about to drive.

    ``field`` is the dotted path of the first differing field (e.g. ``"robot.joint_names"``).
    """

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field


class MetadataError(G1StackError):
    """Policy metadata cannot be read: malformed JSON, missing key, wrong type, unsupported version.

    ``field`` is the dotted path of the offending key (``""`` when the document itself is malformed).
    """

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}" if field else message)
        self.field = field

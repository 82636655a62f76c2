"""Error types shared by every area. The CLI prints any G1StackError as one clear line, no traceback."""

from __future__ import annotations

from g1stack.errors import G1StackError  # the base lives in a leaf module: the root's asset cache raises it too

__all__ = ["ContractMismatch", "FieldError", "G1StackError", "JointMapError", "MetadataError", "SpecError"]


class FieldError(G1StackError):
    """An error about one field: ``field`` is its dotted path, ``message`` what is wrong with it (the base other areas
    derive their field errors from, e.g. deploy's ``DeployConfigError``)."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}" if field else message)
        self.field = field
        self.message = message

    def __reduce__(self) -> tuple[type, tuple[str, str]]:
        # Picklable with both arguments, so the error survives a trip between processes (vectorised envs).
        return (type(self), (self.field, self.message))


class ContractMismatch(FieldError):
    """A policy's contract does not match the robot, backend or deploy settings it is about to drive.

    ``field`` is the dotted path of the first differing field (e.g. ``"robot.joint_names"``).
    """


class MetadataError(FieldError):
    """Policy metadata cannot be read: malformed JSON, missing key, wrong type, unsupported version.

    ``field`` is the dotted path of the offending key (``""`` when the document itself is malformed).
    """


class SpecError(FieldError, ValueError):
    """A contract dataclass was built with an invalid value (wrong type, out of range, inconsistent).

    ``field`` is the dotted path of the offending field relative to the object being built (e.g. ``"size"`` for an
    ObsTermSpec, ``"action.joint_names"`` for a PolicySpec). A ValueError, so ``except ValueError`` still catches it.
    """

    def under(self, prefix: str) -> SpecError:
        """The same error with ``prefix`` prepended to its field (``"obs.terms[2]"`` + ``"size"``)."""
        return SpecError(_join(prefix, self.field), self.message)


class JointMapError(G1StackError, ValueError):
    """Two joint lists cannot be mapped onto each other by name (duplicates, missing or unexpected joints)."""


def _join(prefix: str, field: str) -> str:
    if not prefix:
        return field
    if not field:
        return prefix
    return f"{prefix}{field}" if field.startswith("[") else f"{prefix}.{field}"

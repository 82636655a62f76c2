"""Reading a policy or reference-motion file: once, through one open file, capped in size; and its SHA-256."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from g1stack.deploy.errors import PolicyLoadError


def sha256_file(path: str | Path) -> str:
    """SHA-256 of a file's bytes, 64 lowercase hex digits."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def read_capped(path: Path, max_bytes: int, *, what: str = "policy") -> bytes:
    """The bytes of ``path``, read once through one open file, refused (PolicyLoadError) beyond ``max_bytes``.

    The size is checked on the open file (fstat) and again by reading at most ``max_bytes + 1`` bytes, so a file
    that grows after the check is still refused, and nothing larger is ever held in memory.
    """
    if not path.exists():
        raise PolicyLoadError(path, "no such file")
    if not path.is_file():
        raise PolicyLoadError(path, "not a regular file")
    try:
        with open(path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            if size > max_bytes:
                raise PolicyLoadError(path, _too_big(what, size, max_bytes))
            data = f.read(max_bytes + 1)
    except OSError as exc:
        raise PolicyLoadError(path, f"cannot read it ({exc.strerror or exc})") from None
    if len(data) > max_bytes:
        raise PolicyLoadError(path, _too_big(what, len(data), max_bytes))
    return data


def _too_big(what: str, size: int, max_bytes: int) -> str:
    return (
        f"the {what} file is {size / 2**20:.1f} MiB, over the {max_bytes / 2**20:.1f} MiB limit "
        "(policy.max_bytes in the deploy profile)"
    )

"""The session folder: where a run's outputs go, refused when short of space, the resolved config written first."""

from __future__ import annotations

import time
from pathlib import Path

import yaml

from g1stack.deploy.config import DeployConfig
from g1stack.deploy.daemon.errors import DaemonError
from g1stack.deploy.journal import InsufficientSpace, check_free_space


def default_session_dir(config: DeployConfig) -> Path:
    """``<telemetry.session_root>/<YYYYmmdd-HHMMSS>-<name>`` (local time, now)."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return Path(config.telemetry.session_root).expanduser() / f"{stamp}-{config.name}"


def prepare_session_dir(session_dir: Path, config: DeployConfig) -> float:
    """Check ``session_dir`` has ``telemetry.min_free_mb`` free (DaemonError otherwise) and write the resolved
    configuration into it (``config.yaml``); returns the free space, MiB. The folder exists already."""
    try:
        free_mb = check_free_space(session_dir, config.telemetry.min_free_mb)
    except InsufficientSpace as exc:
        raise DaemonError(f"refusing to start: {exc.strerror}") from None
    (session_dir / "config.yaml").write_text(yaml.safe_dump(config.as_dict(), sort_keys=False))
    return free_mb

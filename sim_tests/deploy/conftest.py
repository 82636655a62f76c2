"""Fixtures of the deploy tests that run a whole daemon, and the fakes of tests/deploy they drive.

The repository root goes on sys.path so that ``tests.deploy.test_loop.FakeBackend`` and ``tests.deploy.daemon_harness``
are importable as ``tests.deploy``, the name the scripts these tests run in a subprocess import them by.
"""

from __future__ import annotations

import dataclasses
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from g1stack.deploy.config import ControlConfig, load_deploy_config  # noqa: E402
from g1stack.deploy.daemon import Daemon  # noqa: E402
from tests.deploy.daemon_harness import wait_for_run  # noqa: E402


@pytest.fixture
def short_dir() -> Iterator[Path]:
    """A folder with a short path: Unix socket paths must stay under 108 bytes (pytest's tmp_path may not)."""
    with tempfile.TemporaryDirectory(prefix="g1s-") as folder:
        yield Path(folder)


@pytest.fixture
def dds_daemon(tmp_path: Path, short_dir: Path) -> Iterator[Callable[..., Daemon]]:
    """Starts the daemon of configs/deploy/unitree_dds_pair.yaml (the simulated G1 behind DDS), ``loop`` replacing
    LoopConfig fields, its socket in ``short_dir`` and its session in ``tmp_path``; returns it once in RUN, 2 s on.
    Shut down at the end (idempotent: a test may shut it down first)."""
    started: list[Daemon] = []

    def start(**loop: object) -> Daemon:
        config = load_deploy_config(REPO / "configs" / "deploy" / "unitree_dds_pair.yaml")
        config = config.replace(
            control=ControlConfig(socket=str(short_dir / "d.sock")),
            loop=dataclasses.replace(config.loop, **loop),  # type: ignore[arg-type]
        )
        daemon = Daemon(config, session_dir=tmp_path, console_log=False)
        started.append(daemon)
        daemon.start()
        wait_for_run(daemon)
        time.sleep(2.0)
        return daemon

    yield start
    for daemon in started:
        daemon.shutdown()

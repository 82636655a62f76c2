"""Shared fixtures for the fast unit tests."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture
def isolated_env(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """No user config, no cache or MJCF overrides from the developer's environment."""
    monkeypatch.setenv("G1STACK_CONFIG", str(tmp_path / "no-such-config.yaml"))
    monkeypatch.delenv("G1STACK_CACHE_DIR", raising=False)
    monkeypatch.delenv("G1STACK_MJCF", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg-cache"))
    return tmp_path

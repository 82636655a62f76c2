"""docs/deploy/robot_setup.md and the systemd unit: the realtime advice grants the capability to the daemon only."""

from __future__ import annotations

import re
from pathlib import Path

DOCS = Path(__file__).resolve().parents[2] / "docs" / "deploy"


def test_setcap_is_never_put_on_a_shared_interpreter() -> None:
    text = (DOCS / "robot_setup.md").read_text()
    commands = [line.split("#")[0] for line in text.splitlines() if re.search(r"^\s*(sudo\s+)?setcap\b", line)]
    assert commands, "the doc shows how to grant the capability"
    for command in commands:
        target = command.split()[-1]
        # The venv's python is a symlink to the system interpreter; only a private copy may carry the capability.
        assert target.endswith("python-rt"), command
        assert "readlink" not in command and "/usr/" not in command, command
    assert "cp --remove-destination" in text  # the copy is made, not a link followed


def test_the_systemd_unit_grants_the_capabilities_to_the_service_only() -> None:
    unit = (DOCS / "g1stack-deploy.service").read_text()
    assert re.search(r"^AmbientCapabilities=.*CAP_SYS_NICE", unit, re.M)
    assert re.search(r"^AmbientCapabilities=.*CAP_IPC_LOCK", unit, re.M)

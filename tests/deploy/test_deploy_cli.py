"""`g1stack deploy | ctl | log`: help on every level, light imports, a clear error without a daemon, log plot."""

from __future__ import annotations

import argparse
import importlib.util
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from g1stack.cli_format import walk_commands
from g1stack.deploy import cli

REPO = Path(__file__).resolve().parents[2]


COMMANDS = [path for path, _ in walk_commands(cli.build_parser()) if path]


def test_the_three_commands_and_every_ctl_action_exist() -> None:
    assert {("deploy",), ("ctl",), ("log",), ("log", "plot")} <= set(COMMANDS)
    ctl = {p[1] for p in COMMANDS if p[0] == "ctl" and len(p) == 2}
    assert ctl == {"status", "stand", "run", "stop", "estop", "reset", "load-policy", "set-command"}


@pytest.mark.parametrize("path", COMMANDS, ids=" ".join)
def test_help_on_every_level_with_examples(path: tuple[str, ...], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        cli.main([*path, "--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: g1stack {' '.join(path)}")
    assert "example" in out


def test_leaf_commands_have_handlers() -> None:
    for path, parser in walk_commands(cli.build_parser()):
        has_sub = any(isinstance(a, argparse._SubParsersAction) for a in parser._actions)
        if path and not has_sub:
            assert callable(parser.get_default("handler")), path


def test_importing_the_cli_loads_nothing_heavy() -> None:
    code = (
        "import sys, json\n"
        "import g1stack.deploy.cli\n"
        "heavy = ['onnxruntime', 'mujoco', 'torch', 'g1stack.deploy.daemon', 'g1stack.deploy.policy_runtime']\n"
        "print(json.dumps([m for m in heavy if m in sys.modules]))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, check=True)
    assert json.loads(proc.stdout) == []


def test_ctl_without_a_daemon_says_so(capsys: pytest.CaptureFixture[str]) -> None:
    with tempfile.TemporaryDirectory(prefix="g1s-") as folder:  # short: Unix socket paths stay < 108 bytes
        assert cli.main(["ctl", "status", "--socket", f"{folder}/none.sock"]) == 2
    err = capsys.readouterr().err
    assert "no deploy daemon is listening" in err and "g1stack deploy" in err


def test_report_needs_a_duration(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["deploy", "--backend", "sim", "--report", "out/x"]) == 2
    assert "--report needs --duration" in capsys.readouterr().err


def test_log_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("matplotlib")
    # The synthetic session of the telemetry tests (loaded by path: tests are not a package in importlib mode).
    spec = importlib.util.spec_from_file_location(
        "deploy_test_telemetry", Path(__file__).with_name("test_telemetry.py")
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module._synthetic_session(tmp_path)
    assert cli.main(["log", "plot", str(tmp_path), "-o", str(tmp_path / "png")]) == 0
    assert len(capsys.readouterr().out.split()) == 4
    assert cli.main(["log", "plot", str(tmp_path / "nothing"), "-o", str(tmp_path / "png")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_format_status_reads_a_status_reply() -> None:
    status = {
        "state": "RUN", "since_s": 3.2, "policy": {"path": "/p.onnx"},
        "loop": {"period_s": 0.02, "ticks": 10, "overruns": 0, "missed_deadlines": 0},
        "writer": {"rate_hz": 500.0, "overruns": 1, "watchdog_trips": 0, "last_kind": "RUN"},
        "latency_us": {"obs": {"median_us": 20.0, "p99_us": 40.0}},
        "safety": {"events": 1, "recent": [{"trigger": "fall", "mode": "RUN", "acted": "DAMP", "reason": "tilt"}]},
        "backend": {"name": "sim", "lifecycle": "active", "healthy": True, "state_age_ms": 1.0, "health": {}},
    }  # fmt: skip
    text = cli.format_status(status)
    assert "state      RUN" in text and "obs" in text and "fall in RUN → DAMP: tilt" in text

"""What a policy must pass before it may arm besides its contract (issue 16, "Inputs" and the warm-up trigger):
a size cap read once, an optional pinned sha256, a motion id that is a plain name, the motion's hash taken from the
bytes that are parsed, and an inference time that fits the period."""

from __future__ import annotations

import builtins
import hashlib
import json
from pathlib import Path

import numpy as np
import onnx
import pytest

from g1stack.contract import g1_robot_spec
from g1stack.contract.errors import ContractMismatch
from g1stack.deploy.admission import check_inference_time
from g1stack.deploy.config import PolicyConfig
from g1stack.deploy.errors import DeployConfigError, PolicyLoadError, PolicyTooSlow
from g1stack.deploy.policy_runtime import PolicyRuntime, load_motion
from g1stack.deploy.standing_policy import build_standing_policy

from .test_policy_runtime import IMU_BACKEND, NAMES, load, motion_npz, tracking_policy

G1 = g1_robot_spec("g1_29dof")


@pytest.fixture(scope="module")
def standing(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("admission") / "standing.onnx"
    build_standing_policy(G1, path)
    return path


# -- size -----------------------------------------------------------------------------------------------------------


def test_a_policy_over_the_size_cap_is_refused_before_it_is_read(
    standing: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    size = standing.stat().st_size
    read_sizes: list[int] = []
    original_open = builtins.open

    class Spy:
        def __init__(self, f):
            self._f = f

        def __getattr__(self, name):
            return getattr(self._f, name)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return self._f.__exit__(*exc)

        def read(self, n=-1):
            data = self._f.read(n)
            read_sizes.append(len(data))
            return data

    def spy_open(file, mode="r", *args, **kwargs):
        f = original_open(file, mode, *args, **kwargs)
        return Spy(f) if str(file) == str(standing) else f

    monkeypatch.setattr(builtins, "open", spy_open)
    with pytest.raises(PolicyLoadError, match=r"over the .* MiB limit") as info:
        load(standing, max_bytes=size - 1)
    assert "policy.max_bytes" in str(info.value)
    assert read_sizes == []  # refused on its size: not one byte read
    monkeypatch.setattr(builtins, "open", original_open)
    assert load(standing, max_bytes=size).sha256 == hashlib.sha256(standing.read_bytes()).hexdigest()


def test_policy_max_bytes_and_sha256_settings_are_validated() -> None:
    with pytest.raises(DeployConfigError) as info:
        PolicyConfig(path="p.onnx", max_bytes=10)
    assert info.value.field == "policy.max_bytes"
    with pytest.raises(DeployConfigError) as info:
        PolicyConfig(path="p.onnx", sha256="abc")
    assert info.value.field == "policy.sha256"
    with pytest.raises(DeployConfigError) as info:
        PolicyConfig(builtin="standing", sha256="0" * 64)
    assert info.value.field == "policy.sha256"
    assert PolicyConfig(path="p.onnx", sha256="AB" * 32).sha256 == "AB" * 32


# -- pinned sha256 ----------------------------------------------------------------------------------------------------


def test_a_policy_with_another_sha256_than_the_profile_pins_is_refused(standing: Path) -> None:
    digest = hashlib.sha256(standing.read_bytes()).hexdigest()
    assert load(standing, expected_sha256=digest.upper()).sha256 == digest  # hex digits in either case
    with pytest.raises(ContractMismatch) as info:
        load(standing, expected_sha256="0" * 64)
    assert info.value.field == "policy.sha256" and digest in str(info.value)


# -- the motion file: a plain name, hashed as parsed ------------------------------------------------------------------


def _with_motion_id(path: Path, motion_id: str) -> Path:
    """The ONNX at ``path`` with its metadata's motion id replaced (as a hostile or broken export would write it)."""
    model = onnx.load(str(path))
    for prop in model.metadata_props:
        if prop.key == "g1stack.policy_spec":
            spec = json.loads(prop.value)
            spec["motion"]["id"] = motion_id
            prop.value = json.dumps(spec)
    out = path.with_name("renamed.onnx")
    onnx.save(model, str(out))
    return out


@pytest.mark.parametrize("motion_id", ["../elsewhere/swing", "/tmp/swing", "sub/swing", "..", ".hidden", "a\\b"])
def test_a_motion_id_that_is_a_path_is_refused(tmp_path: Path, motion_id: str) -> None:
    path, _ = tracking_policy(tmp_path)
    # A clip where the path would lead, with the right bytes: it must not be opened at all.
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "elsewhere" / "swing.npz").write_bytes((tmp_path / "swing.npz").read_bytes())
    with pytest.raises(PolicyLoadError, match="plain file stem"):
        load(_with_motion_id(path, motion_id))


def test_the_motion_hash_is_of_the_bytes_that_are_parsed(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A clip swapped for another one right after the file was first read (between a check and a use) must not
    be parsed: the runtime reads the file once and parses what it hashed."""
    path, spec = tracking_policy(tmp_path)
    clip = tmp_path / "swing.npz"
    original = np.load(clip)["joint_pos"].copy()
    other = motion_npz(tmp_path / "other.npz", yaw_rate=0.5)
    raw = np.load(other)
    tampered = dict(np.load(clip))
    tampered["joint_pos"] = raw["joint_pos"] + 0.2
    swap = tmp_path / "tampered.npz"
    np.savez(swap, **tampered)
    opened = []
    original_open = builtins.open

    def swapping_open(file, mode="r", *args, **kwargs):
        f = original_open(file, mode, *args, **kwargs)
        if str(file) == str(clip) and "r" in mode:
            opened.append(file)
            if len(opened) == 1:
                # Swap the file on disk as soon as it has been opened once: any later open sees other bytes.
                swap.replace(clip)
        return f

    monkeypatch.setattr(builtins, "open", swapping_open)
    runtime = load(path)
    monkeypatch.setattr(builtins, "open", original_open)
    assert len(opened) == 1
    assert runtime.motion.sha256 == spec.motion.sha256
    assert np.allclose(runtime.motion.joint_pos[: original.shape[0]], original)


def test_a_motion_over_its_cap_is_refused(tmp_path: Path) -> None:
    _, spec = tracking_policy(tmp_path)
    clip = tmp_path / "swing.npz"
    with pytest.raises(PolicyLoadError, match="reference motion file"):
        load_motion(clip, spec.motion, NAMES, 0.02, max_bytes=clip.stat().st_size - 1)


# -- inference time at load -------------------------------------------------------------------------------------------


class Timed:
    """A runtime whose inference calls take ``seconds`` each (measured by the admission check as given)."""

    def __init__(self, seconds: np.ndarray) -> None:
        self.seconds = seconds
        self.path = Path("slow.onnx")

    def time_inference(self, runs: int) -> np.ndarray:
        return np.resize(self.seconds, runs)


def test_a_policy_whose_p99_inference_exceeds_half_the_period_is_refused_naming_the_figure() -> None:
    # 30 ms per call at 50 Hz (the 1.5× too slow policy): refused with the p99 and the limit.
    with pytest.raises(PolicyTooSlow) as info:
        check_inference_time(Timed(np.array([0.030])), 0.02, 0.5)
    message = str(info.value)
    assert "p99 inference 30.00 ms" in message and "50% of the 20.0 ms period" in message and "10.00 ms" in message
    assert info.value.p99_s == pytest.approx(0.030)
    # Just under the limit passes, and the figures are returned.
    figures = check_inference_time(Timed(np.array([0.0099])), 0.02, 0.5)
    assert figures["p99_ms"] == pytest.approx(9.9) and figures["limit_ms"] == pytest.approx(10.0)
    # p99, not the median: 2 slow calls in 50 are enough.
    with pytest.raises(PolicyTooSlow):
        check_inference_time(Timed(np.array([0.001] * 48 + [0.015] * 2)), 0.02, 0.5)


def test_a_real_policy_is_timed_and_passes(standing: Path) -> None:
    runtime = PolicyRuntime.load(
        standing, backend_joint_names=NAMES, backend_provides=IMU_BACKEND, robot=G1, control_dt=0.02
    )
    figures = check_inference_time(runtime, 0.02, 0.5)
    assert 0.0 < figures["median_ms"] <= figures["p99_ms"] <= figures["max_ms"] < 10.0
    assert not runtime.raw_action.any()  # the timing runs leave no action behind
    with pytest.raises(PolicyTooSlow):
        check_inference_time(runtime, 1e-7, 0.5)  # any real inference is slower than 50 ns

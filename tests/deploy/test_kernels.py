"""The compiled tick (deploy.kernels) against the numpy reference it replaces: equal bit for bit, byte for byte.

Each test drives two copies of the same object — one with its compiled path, one forced onto its reference path —
with the same random inputs (healthy ticks, and ticks with NaN, limits, faults and torque caps mixed in) and
compares every output exactly.
"""

from __future__ import annotations

import dataclasses
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from g1stack.contract.g1_constants import g1_robot_spec
from g1stack.contract.policy_spec import ObsSpec
from g1stack.deploy import kernels
from g1stack.deploy.config import SafetyConfig
from g1stack.deploy.policy_runtime import PolicyRuntime
from g1stack.deploy.safety import SafetyLayer
from g1stack.deploy.standing_policy import standing_policy_spec, write_mlp_policy
from g1stack.hw_drivers.codecs import unitree_hg as hg
from g1stack.hw_drivers.codecs.crc import crc32_unitree
from g1stack.hw_drivers.codecs.frames import NonFiniteInput
from g1stack.hw_drivers.types import JointCommand, JointLimits, RobotState

pytestmark = pytest.mark.skipif(not kernels.AVAILABLE, reason="numba is not installed")

ROBOT = g1_robot_spec("g1_29dof")
NAMES = ROBOT.joint_names
PROVIDES = {"joint_pos", "joint_vel", "base_quat_wxyz", "base_ang_vel"}
SQUAT = Path(__file__).resolve().parents[2] / "policies" / "g1_squat_deepmimic" / "policy.onnx"


def _load(path: Path, backend_names: tuple[str, ...]) -> PolicyRuntime:
    return PolicyRuntime.load(path, backend_joint_names=backend_names, backend_provides=PROVIDES, robot=ROBOT,
                              control_dt=0.02, warmup=1)  # fmt: skip


def _pair(path: Path, backend_names: tuple[str, ...]) -> tuple[PolicyRuntime, PolicyRuntime]:
    fast, ref = _load(path, backend_names), _load(path, backend_names)
    assert fast._fast_obs is not None and fast._fast_decode
    ref._fast_obs, ref._fast_decode = None, False  # the ObsBuilder and numpy decode
    return fast, ref


def _random_state(rng: np.random.Generator, names: tuple[str, ...], *, has_imu: bool = True) -> RobotState:
    state = RobotState.allocate(names, has_imu=has_imu)
    state.q[:] = rng.normal(0.0, 0.8, len(names))
    state.dq[:] = rng.normal(0.0, 4.0, len(names))
    quat = rng.normal(size=4)
    state.imu_quat[:] = quat / np.linalg.norm(quat)
    state.imu_gyro[:] = rng.normal(0.0, 2.0, 3)
    return state


def _assert_same_bits(a: np.ndarray, b: np.ndarray) -> None:
    """Equal bit for bit where finite; NaN exactly where the other has NaN (payloads are not part of the result)."""
    nan = np.isnan(a)
    np.testing.assert_array_equal(nan, np.isnan(b))
    view = {4: np.uint32, 8: np.uint64}[a.dtype.itemsize]
    np.testing.assert_array_equal(a[~nan].view(view), b[~nan].view(view))


def _step_both(fast: PolicyRuntime, ref: PolicyRuntime, state: RobotState, velocity: np.ndarray | None) -> None:
    a, b = fast.step(state, velocity), ref.step(state, velocity)
    _assert_same_bits(fast.obs, ref.obs)
    _assert_same_bits(fast.raw_action, ref.raw_action)
    for name in ("q", "dq", "kp", "kd", "tau"):
        _assert_same_bits(getattr(a, name), getattr(b, name))
    _assert_same_bits(fast.targets, ref.targets)
    assert (fast.obs_finite, fast.action_finite) == (ref.obs_finite, ref.action_finite)
    for name in ("_q", "_dq", "_quat", "_gyro", "_motion_row"):  # the ObsInputs the observation was built from
        _assert_same_bits(getattr(fast, name), getattr(ref, name))


# -- observation and decode ----------------------------------------------------------------------------------------


@pytest.mark.skipif(not SQUAT.is_file(), reason="the shipped squat policy is not in this checkout")
def test_squat_observation_equals_obsbuilder_bit_for_bit_on_random_states() -> None:
    # Terms: motion_joint_pos/vel (scale 0.05), motion_anchor_ori_b, base_ang_vel, projected_gravity,
    # joint_pos_rel, joint_vel (0.05), last_action, phase; backend order reversed so the gather is exercised, and
    # 260 ticks so the motion's 201 rows run out (its last row is held).
    rng = np.random.default_rng(7)
    names = NAMES[::-1]
    fast, ref = _pair(SQUAT, names)
    first = _random_state(rng, names)
    fast.reset(first)
    ref.reset(first)
    for _ in range(260):
        _step_both(fast, ref, _random_state(rng, names), None)
    assert fast.motion_finished and fast.tick == 260


def test_clipped_scaled_velocity_policy_equals_obsbuilder(tmp_path: Path) -> None:
    # A policy with clip and per-element scale on every term kind the standing family can read, plus
    # velocity_command; a state without IMU data (NaN quaternion, gyro) now and then.
    spec = standing_policy_spec(ROBOT, obs_terms=("base_ang_vel", "projected_gravity", "joint_pos_rel", "joint_vel",
                                                  "last_action", "velocity_command"))  # fmt: skip
    terms = tuple(
        dataclasses.replace(t, clip=0.6 + 0.1 * k, scale=0.25 * (k + 1)) for k, t in enumerate(spec.obs.terms)
    )
    spec = dataclasses.replace(spec, obs=ObsSpec(terms))
    path = write_mlp_policy(spec, tmp_path / "clipped.onnx", hidden=(16,))
    rng = np.random.default_rng(11)
    fast, ref = _pair(path, NAMES)
    for k in range(120):
        state = _random_state(rng, NAMES, has_imu=k % 17 != 5)
        velocity = rng.normal(0.0, 1.5, 3) if k % 3 else None
        _step_both(fast, ref, state, velocity)
        if k % 17 == 5:
            assert not fast.obs_finite  # NaN IMU → NaN observation, for the safety layer
            fast.reset(state)  # NaN fed back through last_action would hide the rest of the comparison
            ref.reset(state)


def test_a_torso_anchor_compiles_and_equals_obsbuilder(mjlab_export, tmp_path: Path) -> None:
    # BeyondMimic's 154-value actor with its torso_link anchor: the kernel carries the IMU up the waist as
    # contract.torso_kinematics does, and its clip (inside the graph) is read as the ObsBuilder reads it.
    import yaml

    from g1stack.deploy.importers.pipeline import import_policy
    from g1stack.presets import resolve_preset

    inf = float("inf")
    terms = [("command", 58), ("motion_anchor_ori_b", 6), ("base_ang_vel", 3), ("joint_pos", 29), ("joint_vel", 29),
             ("actions", 29)]  # fmt: skip
    r3 = [list(map(lambda v: round(float(v), 3), f)) for f in (ROBOT.default_pos, ROBOT.kp, ROBOT.kd)]
    source, _ = mjlab_export(
        tmp_path / "bm.onnx", obs_terms=[(n, w, 1.0, (-inf, inf), 0) for n, w in terms], joint_names=NAMES,
        default_pos=r3[0], kp=r3[1], kd=r3[2], action_scale=0.5, frames=30,
    )  # fmt: skip
    contract = yaml.safe_load(resolve_preset("contracts", "mjlab_g1_tracking").read_text())
    path = import_policy(source, stack="mjlab", contract=contract, out=tmp_path / "in.onnx").path
    rng = np.random.default_rng(5)
    names = NAMES[::-1]
    fast, ref = _pair(path, names)
    assert fast._fast_obs[2] & 4  # the torso bit
    first = _random_state(rng, names)
    fast.reset(first)
    ref.reset(first)
    for _ in range(40):  # past the clip's 30 frames
        _step_both(fast, ref, _random_state(rng, names), None)
        _assert_same_bits(fast._robot_anchor_quat, ref._robot_anchor_quat)


def test_history_longer_than_one_frame_keeps_the_obsbuilder(tmp_path: Path) -> None:
    spec = standing_policy_spec(ROBOT)
    terms = tuple(dataclasses.replace(t, history_length=2) for t in spec.obs.terms)
    spec = dataclasses.replace(spec, obs=ObsSpec(terms))
    runtime = _load(write_mlp_policy(spec, tmp_path / "history.onnx", hidden=(8,)), NAMES)
    assert runtime._fast_obs is None  # not handled by the kernel: the contract's builder runs
    runtime.step(_random_state(np.random.default_rng(0), NAMES))
    assert runtime.obs.shape == (1, 2 * spec.obs.frame_dim)


# -- safety --------------------------------------------------------------------------------------------------------


def _layers(config: SafetyConfig) -> tuple[SafetyLayer, SafetyLayer]:
    limits = JointLimits.from_robot_spec(ROBOT)
    fast, ref = SafetyLayer(config, limits, ROBOT), SafetyLayer(config, limits, ROBOT)
    ref._fast.screen_flags = ref._fast.filter_flags = -1  # numpy screen and filter
    return fast, ref


def _random_command(rng: np.random.Generator, state: RobotState) -> JointCommand:
    n = len(NAMES)
    cmd = JointCommand.zeros(NAMES)
    cmd.q[:] = state.q + rng.normal(0.0, 0.4, n)
    cmd.dq[:] = rng.normal(0.0, 2.0, n)
    cmd.kp[:] = rng.uniform(0.0, 150.0, n)
    cmd.kd[:] = rng.uniform(0.0, 6.0, n)
    cmd.tau[:] = rng.normal(0.0, 3.0, n)
    return cmd


def _corrupt(rng: np.random.Generator, state: RobotState, cmd: JointCommand, k: int) -> None:
    """Every 4th tick one fault: NaN/inf/absurd command or state values, a huge gain (torque cap), a bus fault…"""
    j = int(rng.integers(len(NAMES)))
    kind = (k // 4) % 8
    if k % 4:
        return
    if kind == 0:
        getattr(cmd, ("q", "dq", "kp", "kd", "tau")[k % 5])[j] = (np.nan, np.inf, -np.inf)[k % 3]
    elif kind == 1:
        state.q[j] = (np.nan, 2e3, -np.inf)[k % 3]
    elif kind == 2:
        state.dq[j] = (np.nan, 3e4)[k % 2]
    elif kind == 3:
        cmd.kp[j], cmd.q[j] = 1e4, state.q[j] + 0.3  # torque estimate far beyond the cap
    elif kind == 4:
        state.joint_fault[j] = 6  # DISCONNECTED
    elif kind == 5:
        state.temperature[j] = 95.0
    elif kind == 6:
        state.imu_quat[:] = (0.5, 0.5, 0.5, 0.5)  # tilted 90°+
    else:
        state.motor_error[j] = 0x10


@pytest.mark.parametrize(
    "config",
    [
        SafetyConfig(),
        SafetyConfig(rate_limit_enabled=False, joint_limit_enabled=False, fall_min_height=None),
        SafetyConfig(torque_cap_enabled=False, nonfinite_enabled=False, soft_limit_factor=1.0),
    ],
    ids=["defaults", "no-rate-no-joint-limit", "no-cap-no-nonfinite"],
)
def test_compiled_check_and_filter_equal_the_numpy_reference(config: SafetyConfig) -> None:
    rng = np.random.default_rng(3)
    fast, ref = _layers(config)
    obs = np.zeros((1, 93), dtype=np.float32)
    action = np.zeros((1, 29), dtype=np.float32)
    state = _random_state(rng, NAMES)
    fast.reset(state)
    ref.reset(state)
    for k in range(400):
        state = _random_state(rng, NAMES)
        state.seq, state.timestamp, state.healthy = k + 1, 100.0 + 0.02 * k, True
        state.temperature[:] = 40.0
        obs[:] = rng.normal(0.0, 1.0, obs.shape)
        action[:] = rng.normal(0.0, 5.0, action.shape)
        if k % 4 == 2:
            (obs, action)[k % 8 // 4][0, k % 29] = (np.nan, 60.0)[k % 2]  # NaN observation, runaway action
        cmd = _random_command(rng, state)
        _corrupt(rng, state, cmd, k)
        now = state.timestamp + (0.06 if k % 37 == 0 else 0.001)  # now and then a stale state
        height = 0.3 if k % 41 == 0 else None
        va = fast.check(state, obs, action, now=now, base_height=height).copy()
        vb = ref.check(state, obs, action, now=now, base_height=height)
        assert (va.ok, va.trigger, va.action, va.reason) == (vb.ok, vb.trigger, vb.action, vb.reason), k
        np.testing.assert_array_equal(va.fired, vb.fired)
        a, b = fast.filter(cmd, state), ref.filter(cmd, state)
        for name in ("q", "dq", "kp", "kd", "tau"):
            _assert_same_bits(getattr(a, name), getattr(b, name))
        _assert_same_bits(fast._prev, ref._prev)
    assert fast.filter_stats == ref.filter_stats
    assert ref.filter_stats["sanitized"] > 0  # the slow paths ran too
    assert (ref.filter_stats["torque_capped"] > 0) == config.torque_cap_enabled


def test_filter_of_its_own_output_and_of_a_runtime_block() -> None:
    # The compiled filter reads the command block in place: its own output buffer fed back, and a (5, n) block
    # whose rows are the command (the runtime's layout), give the reference's result.
    rng = np.random.default_rng(5)
    fast, ref = _layers(SafetyConfig())
    state = _random_state(rng, NAMES)
    block = np.zeros((5, len(NAMES)))
    cmd = JointCommand(NAMES, *block)
    for _ in range(30):
        src = _random_command(rng, state)
        cmd.copy_from(src)
        _assert_same_bits(fast.filter(cmd, state).q, ref.filter(src, state).q)
        again_fast, again_ref = fast.filter(fast.damping_command(), state), ref.filter(ref.damping_command(), state)
        _assert_same_bits(again_fast.kd, again_ref.kd)
        out_fast = fast.filter(fast._out, state)
        out_ref = ref.filter(ref._out.copy(), state)
        for name in ("q", "dq", "kp", "kd", "tau"):
            _assert_same_bits(getattr(out_fast, name), getattr(out_ref, name))


# -- LowCmd_ encode and CRC ----------------------------------------------------------------------------------------


def test_crc_kernel_equals_crc32_unitree() -> None:
    rng = np.random.default_rng(2)
    for count in (0, 1, 2, 7, 250, 522):
        words = rng.integers(0, 2**32, size=max(count, 1), dtype=np.uint32)
        assert kernels.crc32_words(words, count, kernels.CRC32_TABLE) == crc32_unitree(words.tobytes(), 4 * count)
    # One hand-checked value: the CRC of no words is the init register, 0xFFFFFFFF (no final XOR).
    assert kernels.crc32_words(np.zeros(1, np.uint32), 0, kernels.CRC32_TABLE) == 0xFFFFFFFF


@pytest.mark.parametrize("slots", [None, "robot", [3, 0, 34, 17]], ids=["all-35", "g1-29", "scattered"])
def test_compiled_encode_is_byte_exact(slots: object) -> None:
    compiled = hg.LowCmdCodec(ROBOT.sdk_indices if slots == "robot" else slots)
    reference = hg.LowCmdCodec(ROBOT.sdk_indices if slots == "robot" else slots)
    # Junk in the padding bytes (a codec that decoded a frame first keeps them): both paths must keep it.
    junk = bytearray(np.random.default_rng(0).integers(0, 256, hg.LOWCMD_SIZE, dtype=np.uint8).tobytes())
    np.ndarray((hg.NUM_MOTOR_SLOTS, 5), "<f4", junk, offset=8, strides=(28, 4))[:] = 1.5  # finite unused slots
    compiled.check_crc = reference.check_crc = False
    compiled.decode(junk)
    reference.decode(junk)
    rng = np.random.default_rng(4)
    n = compiled.num_joints
    fields = [np.zeros(n) for _ in range(5)]
    saved = hg._ENCODE_KERNEL
    try:
        for k in range(60):
            for f in fields:
                f[:] = rng.normal(0.0, 20.0, n)
            mode, mode_pr, mode_machine = k % 2, k % 3 % 2, (5, 6, 255)[k % 3]
            hg.install_encode_kernel(kernels.lowcmd_encode, kernels.CRC32_TABLE)
            frame = bytes(compiled.encode(*fields, mode=mode, mode_pr=mode_pr, mode_machine=mode_machine))
            hg.install_encode_kernel(None)
            expected = bytes(reference.encode(*fields, mode=mode, mode_pr=mode_pr, mode_machine=mode_machine))
            assert frame == expected, k
        # A NaN: the compiled path hands over to the numpy one, which raises and poisons the CRC the same way.
        fields[2][1] = np.nan
        for codec, kernel in ((compiled, kernels.lowcmd_encode), (reference, None)):
            hg.install_encode_kernel(kernel, kernels.CRC32_TABLE)
            with pytest.raises(NonFiniteInput, match=r"tau\[1\]"):
                codec.encode(*fields, mode_machine=5)
        assert bytes(compiled.frame) == bytes(reference.frame)
    finally:
        hg.install_encode_kernel(*saved) if saved is not None else hg.install_encode_kernel(None)


def test_importing_deploy_leaves_the_codec_on_numpy_until_install_codec_kernel() -> None:
    # In a fresh interpreter: importing the deploy tick's modules patches nothing; the explicit install does.
    code = (
        "from g1stack.hw_drivers.codecs import unitree_hg as hg\n"
        "from g1stack.deploy import bench, daemon, kernels, loop, monitors, policy_runtime, safety, writer_process\n"
        "assert hg._ENCODE_KERNEL is None, 'importing deploy installed the codec kernel'\n"
        "codec = hg.LowCmdCodec()\n"
        "numpy_frame = bytes(codec.encode(0.5, -1.0, 2.0, 30.0, 1.5, mode_machine=5))\n"
        "assert kernels.install_codec_kernel() is True\n"
        "run, table = hg._ENCODE_KERNEL\n"
        "assert run is kernels.lowcmd_encode and run.signatures, 'installed, compiled before the first encode'\n"
        "assert (table == kernels.CRC32_TABLE).all()\n"
        "assert bytes(codec.encode(0.5, -1.0, 2.0, 30.0, 1.5, mode_machine=5)) == numpy_frame\n"
        "print('ok')\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False, timeout=300)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr


def test_install_codec_kernel_gives_every_codec_the_compiled_encode(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(hg, "_ENCODE_KERNEL", None)  # numpy only; restored after the test
    calls: list[int] = []
    codec = hg.LowCmdCodec.for_robot(ROBOT)
    q = np.linspace(-1.0, 1.0, codec.num_joints)
    assert kernels.install_codec_kernel() is True
    run, table = hg._ENCODE_KERNEL
    assert run is kernels.lowcmd_encode
    hg.install_encode_kernel(lambda *a: calls.append(1) or run(*a), table)  # the same kernel, counted
    frame = bytes(codec.encode(q, q, q, q, q, mode_machine=5))
    assert calls == [1]
    hg.install_encode_kernel(None)
    assert bytes(codec.encode(q, q, q, q, q, mode_machine=5)) == frame and calls == [1]


def test_the_daemon_installs_the_codec_kernel_at_start(monkeypatch: pytest.MonkeyPatch) -> None:
    from .daemon_harness import make_daemon
    from .test_loop import FakeBackend

    monkeypatch.setattr(hg, "_ENCODE_KERNEL", None)
    folder = Path(tempfile.mkdtemp(prefix="g1s-kern-"))  # short: the control socket's path must stay < 108 bytes
    daemon = make_daemon(folder, FakeBackend())
    try:
        daemon.start()
        assert hg._ENCODE_KERNEL is not None and hg._ENCODE_KERNEL[0] is kernels.lowcmd_encode
    finally:
        daemon.shutdown(reason="test end")
        shutil.rmtree(folder, ignore_errors=True)


def test_kernels_are_compiled_before_the_first_tick(tmp_path: Path) -> None:
    # warm_up compiles (or loads) one signature per kernel for the tick's argument types; a tick adds none.
    kernels.warm_up()
    before = {k: len(getattr(kernels, k).signatures) for k in ("observation", "decode", "safety_filter")}
    runtime = _load(write_mlp_policy(standing_policy_spec(ROBOT), tmp_path / "p.onnx", hidden=(8,)), NAMES)
    layer = SafetyLayer(SafetyConfig(), JointLimits.from_robot_spec(ROBOT), ROBOT)
    state = _random_state(np.random.default_rng(1), NAMES)
    cmd = runtime.step(state)
    layer.filter(cmd, state)
    after = {k: len(getattr(kernels, k).signatures) for k in before}
    assert after == before


# -- the fused safety stage and the blackbox row -------------------------------------------------------------------


@pytest.mark.parametrize(
    "config",
    [SafetyConfig(), SafetyConfig(rate_limit_enabled=False, torque_cap_enabled=False, nonfinite_enabled=False)],
    ids=["defaults", "no-rate-no-cap-no-nonfinite"],
)
def test_check_and_filter_equals_check_then_filter(config: SafetyConfig, monkeypatch: pytest.MonkeyPatch) -> None:
    # check_and_filter on a PackedState (one fused call) against the numpy check() and, when ok, filter(): the
    # same verdict, command, previous target, counters and statistics, tick by tick, faults mixed in.
    from g1stack.deploy.loop import PackedState, copy_state

    codes: list[int] = []
    fused = kernels.safety_screen_filter

    def spy(*args: object) -> int:
        codes.append(fused(*args))
        return codes[-1]

    monkeypatch.setattr(kernels, "safety_screen_filter", spy)
    rng = np.random.default_rng(11)
    fast, ref = _layers(config)
    packed = PackedState(NAMES, has_imu=True)
    state = packed.state
    obs = np.zeros((1, 93), dtype=np.float32)
    action = np.zeros((1, 29), dtype=np.float32)
    block = np.zeros((5, len(NAMES)))
    cmd = JointCommand(NAMES, *block)  # one (5, n) block, as the runtime's command is
    copy_state(state, _random_state(rng, NAMES))
    fast.reset(state)
    ref.reset(state)
    for k in range(300):
        source = _random_state(rng, NAMES)
        source.q[:] = ROBOT.default_pos + rng.normal(0.0, 0.05, len(NAMES))  # mostly healthy ticks: the fused path
        source.dq[:] = rng.normal(0.0, 1.0, len(NAMES))
        source.imu_quat[:] = (1.0, 0.0, 0.0, 0.0)
        source.seq = k + 1 if k % 29 else k  # now and then a repeated seq (the stale counter)
        source.timestamp, source.healthy = 100.0 + 0.02 * k, k % 31 != 0
        source.temperature[:] = 40.0
        cmd.copy_from(_random_command(rng, source))
        if k % 2:  # a gentle command (inside every limit and cap: the filter's compiled path)
            block[0] = source.q + rng.normal(0.0, 0.02, len(NAMES))
            block[2:4] *= 0.1
            block[4] *= 0.1
        _corrupt(rng, source, cmd, k)
        copy_state(state, source)
        obs[:] = rng.normal(0.0, 1.0, obs.shape)
        action[:] = rng.normal(0.0, 5.0, action.shape)
        if k % 4 == 2:
            (obs, action)[k % 8 // 4][0, k % 29] = (np.nan, 60.0)[k % 2]
        now = state.timestamp + (0.06 if k % 37 == 0 else 0.001)
        va = fast.check_and_filter(state, obs, action, cmd, now=now, packed=packed.buffer).copy()
        a = fast.filtered
        vb = ref.check(state, obs, action, now=now)
        b = ref.filter(cmd, state) if vb.ok else None
        assert (va.ok, va.trigger, va.action, va.reason) == (vb.ok, vb.trigger, vb.action, vb.reason), k
        np.testing.assert_array_equal(va.fired, vb.fired)
        assert (a is None) == (b is None), k
        if a is not None and b is not None:
            for name in ("q", "dq", "kp", "kd", "tau"):
                _assert_same_bits(getattr(a, name), getattr(b, name))
        _assert_same_bits(fast._prev, ref._prev)
        counted = (fast._counters.seq_repeats, fast._counters.unhealthy)
        assert counted == (ref._counters.seq_repeats, ref._counters.unhealthy)
    assert fast.filter_stats == ref.filter_stats
    assert fast.first_trip is not None and fast.first_trip.reason == ref.first_trip.reason
    # Every outcome of the fused call happened: screen failed (0), filter declined (1), both passed (2).
    assert set(codes) == {0, 1, 2}, sorted(set(codes))


def test_check_and_filter_without_a_packed_state_is_the_two_calls() -> None:
    rng = np.random.default_rng(12)
    fast, ref = _layers(SafetyConfig())
    state = _random_state(rng, NAMES)
    state.q[:] = ROBOT.default_pos
    state.dq[:] = 0.0
    state.imu_quat[:] = (1.0, 0.0, 0.0, 0.0)
    state.seq, state.timestamp, state.healthy = 1, 10.0, True
    fast.reset(state)
    ref.reset(state)
    cmd = _random_command(rng, state)  # separate arrays: not one block
    obs, action = np.zeros((1, 93), dtype=np.float32), np.zeros((1, 29), dtype=np.float32)
    verdict = fast.check_and_filter(state, obs, action, cmd, now=10.001)
    assert verdict.ok and fast.filtered is fast._out
    expected = ref.filter(cmd, state)
    for name in ("q", "dq", "kp", "kd", "tau"):
        _assert_same_bits(getattr(fast.filtered, name), getattr(expected, name))
    state.q[3] = np.nan  # the verdict is not ok: nothing is filtered
    assert not fast.check_and_filter(state, obs, action, cmd, now=10.002).ok and fast.filtered is None


def test_the_tick_compiles_nothing_in_run(tmp_path: Path) -> None:
    # warm_up covers the argument types the RUN tick passes to the fused safety kernel and the blackbox row.
    from g1stack.deploy.config import RemoteConfig, StandConfig
    from g1stack.deploy.inputs import RemoteChords
    from g1stack.deploy.loop import CommandMailbox, PolicyTick, StateMailbox
    from g1stack.deploy.state_machine import Mode, StateMachine
    from g1stack.deploy.telemetry import Blackbox

    kernels.warm_up()
    names = ("safety_screen_filter", "blackbox_row", "observation", "decode")
    before = {k: len(getattr(kernels, k).signatures) for k in names}
    runtime = _load(write_mlp_policy(standing_policy_spec(ROBOT), tmp_path / "p.onnx", hidden=(8,)), NAMES)
    kp, kd = StandConfig().gains(ROBOT, NAMES)
    machine = StateMachine(NAMES, default_q=ROBOT.default_pos, stand_kp=kp, stand_kd=kd, damping_kd=2.0,
                           stand_s=0.0, run_blend_s=0.0)  # fmt: skip
    states = StateMailbox(NAMES, has_imu=True)
    tick = PolicyTick(runtime=runtime, safety=SafetyLayer(SafetyConfig(), JointLimits.from_robot_spec(ROBOT), ROBOT),
                      machine=machine, states=states, commands=CommandMailbox(NAMES), writer=None,
                      blackbox=Blackbox(16, len(NAMES), runtime.spec.obs.dim, 29), chords=RemoteChords(RemoteConfig()),
                      on_event=lambda *a: None)  # fmt: skip
    state = RobotState.allocate(NAMES, has_imu=True)
    state.q[:] = ROBOT.default_pos
    state.healthy = True
    for k in range(6):
        now = 50.0 + 0.02 * k
        state.seq, state.timestamp = k + 1, now
        states.publish(state, now)
        if k == 1:
            tick._transition("stand", now, cause="test")
            tick._transition("run", now, cause="test")
        tick(now, 0.0)
    assert machine.mode is Mode.RUN and tick.safety.filtered is tick.safety._out  # the fused path ran
    assert {k: len(getattr(kernels, k).signatures) for k in names} == before

"""ONNX export (train/export.py): torch ↔ onnxruntime parity, the contract in the metadata, refusals, the motion file.

Parity test 1 of the issue: the same observation gives the same action in torch and in onnxruntime.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

from g1stack.contract import (
    ActionSpec,
    ObsSpec,
    PolicySpec,
    RobotContract,
    g1_robot_spec,
    policy_spec_from_metadata,
    term_spec,
)
from g1stack.contract.motion import MotionClip, clip_from_positions, load_motion, read_npz
from g1stack.deploy.policy_runtime import PolicyRuntime, sha256_file
from g1stack.deploy.policy_runtime import load_motion as deploy_load_motion
from g1stack.deploy.standing_policy import standing_policy_spec
from g1stack.hw_drivers.types import RobotState
from g1stack.train.export import (
    ExportError,
    export_actor_critic,
    export_onnx,
    normalizer_arrays,
    write_motion_for_policy,
)

G1 = g1_robot_spec("g1_29dof")
SPEC = standing_policy_spec(G1)  # obs: base_ang_vel 3 + projected_gravity 3 + joint_pos_rel 29 + joint_vel 29 +
D = SPEC.obs.dim  #                      last_action 29 = 93 columns
A = SPEC.action.num_actions  # 29
EPS = 1e-2  # the normaliser's eps (rsl_rl's default)


def mlp(*sizes: int, act: type[torch.nn.Module] = torch.nn.ELU, seed: int = 0) -> torch.nn.Sequential:
    """Linear → act → … → Linear, torch's default init (weights ~ U(±1/√fan_in)), float32."""
    torch.manual_seed(seed)
    layers: list[torch.nn.Module] = []
    for i, (a, b) in enumerate(itertools.pairwise(sizes)):
        layers.append(torch.nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(act())
    return torch.nn.Sequential(*layers)


def normaliser_stats(seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """A non-trivial normaliser: means of ±2 and stds from 0.05 to 5, float32. Shape: each (D,)."""
    rng = np.random.default_rng(seed)
    return rng.normal(0.0, 2.0, D).astype(np.float32), rng.uniform(0.05, 5.0, D).astype(np.float32)


def torch_actions(actor: torch.nn.Module, obs: np.ndarray, mean: np.ndarray, std: np.ndarray) -> np.ndarray:
    """The torch maths being exported: actor((x − mean) / (std + eps)), float32."""
    with torch.no_grad():
        x = (torch.from_numpy(obs) - torch.from_numpy(mean)) / (torch.from_numpy(std) + EPS)
        return actor(x).numpy()


def session(path: Path) -> ort.InferenceSession:
    return ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])


def run(path: Path, obs: np.ndarray) -> np.ndarray:
    (out,) = session(path).run(["actions"], {"obs": obs})
    return out


def observations(mean: np.ndarray, std: np.ndarray, n: int = 256, seed: int = 2) -> np.ndarray:
    """n raw observations around the normaliser's statistics (±3σ), the last 32 rows 100× larger (a velocity spike,
    a fallen robot: |obs| up to ~1e3). Shape: (n, D), float32."""
    rng = np.random.default_rng(seed)
    obs = mean + 3.0 * rng.standard_normal((n, D)) * std
    obs[-32:] *= 100.0
    return obs.astype(np.float32)


# -- parity --------------------------------------------------------------------------------------------------------


def load_in_deploy(path: Path) -> PolicyRuntime:
    """The exported policy at ``path`` loaded as deploy loads it, on the G1 with joint state and an IMU at 50 Hz."""
    return PolicyRuntime.load(
        path,
        backend_joint_names=G1.joint_names,
        backend_provides=frozenset({"joint_pos", "joint_vel", "base_quat_wxyz", "base_ang_vel"}),
        robot=G1,
        control_dt=0.02,
        warmup=1,
    )


def test_onnxruntime_gives_torchs_actions_for_the_same_observations(tmp_path: Path) -> None:
    actor = mlp(D, 64, 32, A)  # 3 Linear layers, 2 ELU
    mean, std = normaliser_stats()
    denominator = (torch.from_numpy(std) + EPS).numpy()  # std + eps, added in float32 as the normaliser does
    path = export_onnx(actor, SPEC, tmp_path / "policy.onnx", obs_mean=mean, obs_denominator=denominator)
    obs = observations(mean, std)
    assert np.abs(obs).max() > 500.0  # the large rows are really large
    got, expected = run(path, obs), torch_actions(actor, obs, mean, std)
    assert got.shape == (256, A) and got.dtype == np.float32
    # Measured: max |Δ| = 3.3e-7 on actions up to |a| ≈ 130 (the normalised obs are bit-identical; only the
    # Gemm summation order differs).
    assert np.abs(got - expected).max() <= 1e-5
    assert np.abs(expected).max() > 10.0  # not a trivially tiny output


@pytest.mark.parametrize(
    ("act", "onnx_op"), [(torch.nn.ReLU, "Relu"), (torch.nn.Tanh, "Tanh"), (lambda: torch.nn.ELU(alpha=0.5), "Elu")]
)
def test_each_supported_activation_exports_to_its_onnx_op(tmp_path: Path, act: type, onnx_op: str) -> None:
    actor = mlp(D, 32, A, act=act)
    path = export_onnx(actor, SPEC, tmp_path / "p.onnx")  # no normaliser
    ops = [n.op_type for n in onnx.load(path).graph.node]
    assert ops == ["Gemm", onnx_op, "Gemm", "Identity"]  # no Sub/Div without a normaliser
    obs = np.random.default_rng(0).normal(0.0, 2.0, (16, D)).astype(np.float32)
    with torch.no_grad():
        expected = actor(torch.from_numpy(obs)).numpy()
    assert np.abs(run(path, obs) - expected).max() <= 1e-5
    if onnx_op == "Elu":
        (alpha,) = next(n for n in onnx.load(path).graph.node if n.op_type == "Elu").attribute
        assert alpha.f == pytest.approx(0.5)


def test_a_linear_without_bias_and_nested_sequentials_export(tmp_path: Path) -> None:
    torch.manual_seed(3)
    inner = torch.nn.Sequential(torch.nn.Linear(D, 16, bias=False), torch.nn.Tanh())
    actor = torch.nn.Sequential(inner, torch.nn.Identity(), torch.nn.Linear(16, A))
    path = export_onnx(actor, SPEC, tmp_path / "p.onnx")
    gemms = [n for n in onnx.load(path).graph.node if n.op_type == "Gemm"]
    assert [len(n.input) for n in gemms] == [2, 3]  # x, W (no bias) then x, W, b
    obs = np.random.default_rng(1).normal(size=(8, D)).astype(np.float32)
    with torch.no_grad():
        assert np.abs(run(path, obs) - actor(torch.from_numpy(obs)).numpy()).max() <= 1e-5


def test_batch_1_and_batch_64_run_on_the_same_model(tmp_path: Path) -> None:
    actor = mlp(D, 32, A)
    mean, std = normaliser_stats()
    path = export_onnx(actor, SPEC, tmp_path / "p.onnx", obs_mean=mean, obs_denominator=std + np.float32(EPS))
    sess = session(path)
    (inp,), (out,) = sess.get_inputs(), sess.get_outputs()
    assert (inp.name, inp.shape, inp.type) == ("obs", ["batch", D], "tensor(float)")
    assert (out.name, out.shape) == ("actions", ["batch", A])
    obs = observations(mean, std, n=64)
    (a64,) = sess.run(None, {"obs": obs})
    (a1,) = sess.run(None, {"obs": obs[5:6]})
    assert a64.shape == (64, A) and a1.shape == (1, A)
    assert np.allclose(a1[0], a64[5], atol=1e-6)  # the same row, alone or in a batch
    assert np.abs(a64 - torch_actions(actor, obs, mean, std)).max() <= 1e-5


# -- the contract inside -------------------------------------------------------------------------------------------


def test_the_metadata_read_back_is_the_spec(tmp_path: Path) -> None:
    spec = dataclasses.replace(SPEC, extra={"run": "abc123", "iteration": 1500})
    path = export_onnx(mlp(D, 16, A), spec, tmp_path / "p.onnx")
    props = session(path).get_modelmeta().custom_metadata_map
    assert policy_spec_from_metadata(props) == spec
    model = onnx.load(path)
    assert (model.ir_version, model.opset_import[0].version) == (8, 17)
    assert model.doc_string.endswith("Gemm 93→16 → Elu → Gemm 16→29")


def test_other_io_names_in_the_spec_name_the_graph(tmp_path: Path) -> None:
    spec = dataclasses.replace(SPEC, onnx_input_name="actor_obs", onnx_output_name="action")
    path = export_onnx(mlp(D, 8, A), spec, tmp_path / "p.onnx")
    sess = session(path)
    assert [i.name for i in sess.get_inputs()] == ["actor_obs"]
    assert [o.name for o in sess.get_outputs()] == ["action"]


def test_deploy_loads_the_exported_policy_and_acts_as_torch_does(tmp_path: Path) -> None:
    actor = mlp(D, 64, A)
    mean, std = normaliser_stats()
    mean[:3], std[:3] = 0.0, 1.0  # keep the gyro columns plain so the expected obs below is easy to read
    path = export_onnx(actor, SPEC, tmp_path / "p.onnx", obs_mean=mean, obs_denominator=std + np.float32(EPS))
    runtime = load_in_deploy(path)
    state = RobotState.allocate(G1.joint_names, has_imu=True)
    state.q[:] = G1.default_pos + 0.05
    state.imu_quat[:] = (1.0, 0.0, 0.0, 0.0)
    state.healthy, state.seq, state.timestamp = True, 1, 0.0
    runtime.reset(state)
    runtime.step(state)
    # The observation deploy built (joint_pos_rel = 0.05 rad on every joint) goes through torch for comparison.
    obs = runtime.obs.astype(np.float32).reshape(1, D)
    assert np.allclose(obs[0, 6:35], 0.05)
    assert np.abs(runtime.raw_action.reshape(1, A) - torch_actions(actor, obs, mean, std)).max() <= 1e-5


# -- refusals ------------------------------------------------------------------------------------------------------


class MyLinear(torch.nn.Linear):
    """A Linear subclass with its own forward: must not be exported as a plain Gemm."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return super().forward(x) * 2.0


@pytest.mark.parametrize(
    ("layer", "where"),
    [
        (torch.nn.Dropout(0.1), "actor layer 1 (Dropout"),
        (torch.nn.LayerNorm(32), "actor layer 1 (LayerNorm"),
        (torch.nn.SiLU(), "actor layer 1 (SiLU"),
        (MyLinear(32, 32), "actor layer 1 (MyLinear"),
    ],
)
def test_an_unsupported_layer_is_refused_by_name(tmp_path: Path, layer: torch.nn.Module, where: str) -> None:
    actor = torch.nn.Sequential(torch.nn.Linear(D, 32), layer, torch.nn.Linear(32, A))
    with pytest.raises(ExportError, match="supported modules: Linear, ELU, ReLU, Tanh, Identity") as info:
        export_onnx(actor, SPEC, tmp_path / "p.onnx")
    assert where in str(info.value)
    assert not (tmp_path / "p.onnx").exists()


def test_a_wrong_observation_or_action_width_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ExportError, match=r"actor layer 0 \(Linear 90→16\) takes 90 inputs but spec.obs.dim is 93"):
        export_onnx(mlp(90, 16, A), SPEC, tmp_path / "p.onnx")
    with pytest.raises(ExportError, match=r"actor outputs 12 values but spec\.action\.num_actions is 29"):
        export_onnx(mlp(D, 16, 12), SPEC, tmp_path / "p.onnx")
    broken = torch.nn.Sequential(torch.nn.Linear(D, 16), torch.nn.ELU(), torch.nn.Linear(8, A))
    with pytest.raises(ExportError, match="previous Linear's out_features is 16"):
        export_onnx(broken, SPEC, tmp_path / "p.onnx")
    with pytest.raises(ExportError, match="no Linear layer"):
        export_onnx(torch.nn.Sequential(torch.nn.ELU()), SPEC, tmp_path / "p.onnx")
    assert not list(tmp_path.iterdir())  # nothing written, no temp file left


def test_bad_normaliser_arrays_are_refused(tmp_path: Path) -> None:
    actor = mlp(D, 8, A)
    mean, std = normaliser_stats()
    out = tmp_path / "p.onnx"
    with pytest.raises(ExportError, match=r"obs_mean has shape \(92,\), expected \(93,\)"):
        export_onnx(actor, SPEC, out, obs_mean=mean[:-1], obs_denominator=std)
    with pytest.raises(ExportError, match="both obs_mean and obs_denominator"):
        export_onnx(actor, SPEC, out, obs_mean=mean)
    zero = std.copy()
    zero[7] = 0.0
    with pytest.raises(ExportError, match=r"must be > 0.*column 7"):
        export_onnx(actor, SPEC, out, obs_mean=mean, obs_denominator=zero)
    nan = mean.copy()
    nan[3] = np.nan
    with pytest.raises(ExportError, match="obs_mean holds 1 NaN"):
        export_onnx(actor, SPEC, out, obs_mean=nan, obs_denominator=std)


def test_a_diverged_actor_with_nan_weights_is_refused(tmp_path: Path) -> None:
    actor = mlp(D, 8, A)
    with torch.no_grad():
        actor[2].bias[4] = float("nan")
    with pytest.raises(ExportError, match="actor layer 2 bias holds 1 NaN"):
        export_onnx(actor, SPEC, tmp_path / "p.onnx")


def test_a_second_export_replaces_the_file_whole(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "p.onnx"
    export_onnx(mlp(D, 8, A, seed=0), SPEC, path)
    first = path.read_bytes()
    export_onnx(mlp(D, 8, A, seed=1), SPEC, path)
    assert path.read_bytes() != first
    assert [p.name for p in path.parent.iterdir()] == ["p.onnx"]  # no temp file left


# -- ActorCritic ---------------------------------------------------------------------------------------------------


class StubNormalizer(torch.nn.Module):
    """What export_actor_critic expects of EmpiricalNormalizer: buffers mean and std, a float eps."""

    def __init__(self, mean: np.ndarray, std: np.ndarray, eps: float = EPS, clamp: float | None = None) -> None:
        super().__init__()
        self.register_buffer("mean", torch.from_numpy(mean))
        self.register_buffer("std", torch.from_numpy(std))
        self.eps = eps
        self.clamp = clamp  # something the exporter does not know about: verification must catch it

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = (x - self.mean) / (self.std + self.eps)
        return y if self.clamp is None else y.clamp(-self.clamp, self.clamp)


class StubActorCritic(torch.nn.Module):
    def __init__(self, normalizer: torch.nn.Module) -> None:
        super().__init__()
        self.actor = mlp(D, 32, 16, A)
        self.actor_normalizer = normalizer
        self.critic = mlp(D, 8, 1)


def test_export_actor_critic_folds_the_normaliser_in(tmp_path: Path) -> None:
    mean, std = normaliser_stats()
    ac = StubActorCritic(StubNormalizer(mean, std))
    path = export_actor_critic(ac, SPEC, tmp_path / "p.onnx")
    obs = observations(mean, std, n=64)
    assert np.abs(run(path, obs) - torch_actions(ac.actor, obs, mean, std)).max() <= 1e-5
    got_mean, got_den = normalizer_arrays(ac.actor_normalizer)  # type: ignore[misc]
    assert np.array_equal(got_mean, mean) and np.array_equal(got_den, std + np.float32(EPS))


def test_export_actor_critic_without_a_normaliser(tmp_path: Path) -> None:
    ac = StubActorCritic(torch.nn.Identity())
    path = export_actor_critic(ac, SPEC, tmp_path / "p.onnx")
    assert "Sub" not in [n.op_type for n in onnx.load(path).graph.node]
    obs = np.random.default_rng(0).normal(size=(4, D)).astype(np.float32)
    with torch.no_grad():
        assert np.abs(run(path, obs) - ac.actor(torch.from_numpy(obs)).numpy()).max() <= 1e-5


def test_a_normaliser_that_computes_something_else_fails_verification(tmp_path: Path) -> None:
    mean, std = normaliser_stats()
    path = export_actor_critic(StubActorCritic(StubNormalizer(mean, std)), SPEC, tmp_path / "p.onnx")
    good = path.read_bytes()
    ac = StubActorCritic(StubNormalizer(mean, std, clamp=1.0))  # clamps at ±1σ; the graph would not
    with pytest.raises(ExportError, match="disagrees with the torch policy"):
        export_actor_critic(ac, SPEC, path)
    # The unverified model never reached the path: the previous one is intact, no staged file is left.
    assert path.read_bytes() == good
    assert [p.name for p in tmp_path.iterdir()] == ["p.onnx"]
    with pytest.raises(ExportError, match=r"BatchNorm1d has no \['mean', 'std'\]"):
        export_actor_critic(StubActorCritic(torch.nn.BatchNorm1d(D)), SPEC, tmp_path / "p.onnx")


def test_a_real_actor_critic_matches_its_inference_policy(tmp_path: Path) -> None:
    try:
        from g1stack.train.ppo.networks import ActorCritic, PolicyConfig
    except ImportError as exc:
        pytest.skip(f"g1stack.train.ppo.networks does not import yet ({exc})")
    torch.manual_seed(0)
    ac = ActorCritic(D, D + 10, A, PolicyConfig(actor_hidden=(64, 32), critic_hidden=(32,), activation="elu"))
    mean, std = normaliser_stats()
    rng = np.random.default_rng(4)
    ac.update_normalizers(  # non-trivial running statistics
        torch.from_numpy((mean + rng.standard_normal((512, D)) * std).astype(np.float32)), torch.zeros(512, D + 10)
    )
    with torch.no_grad():
        ac.actor[-1].weight.mul_(100.0)  # undo the ×0.01 output init, so actions are not all ≈ 0
    path = export_actor_critic(ac, SPEC, tmp_path / "p.onnx")  # verify=True: checked on export as well
    typical = observations(mean, std, n=128)[:96]  # ±3σ rows only
    with torch.no_grad():
        folded = ac.inference_policy()(torch.from_numpy(typical)).numpy()
        exact = ac.act_inference(torch.from_numpy(observations(mean, std, n=128))).numpy()
    assert np.abs(folded).max() > 1.0
    # inference_policy folds the normaliser into the first Linear, so it rounds differently from the graph's
    # Sub/Div; measured max |Δ| = 5.7e-6 on actions up to |a| ≈ 11.
    assert np.abs(run(path, typical) - folded).max() <= 2e-5
    # Against the training maths actor(normalizer(x)) the graph agrees to 1e-6 even on the 100× rows (measured
    # 9.5e-7 on |a| up to ≈ 1.5e3; the folded copy is 3e-4 off there, from W/s·x − W/s·m cancelling in float32).
    assert np.abs(run(path, observations(mean, std, n=128)) - exact).max() <= 1e-5


# -- the reference motion ------------------------------------------------------------------------------------------


def make_clip(frames: int = 30, fps: float = 50.0, source: str = "test: sines") -> MotionClip:
    """A G1 clip: default pose plus slow sines, yawing at 0.5 rad/s, bodies pelvis and torso_link (5 cm above)."""
    t = np.arange(frames) / fps
    joint_pos = G1.default_pos + 0.1 * np.sin(2.0 * t[:, None] + np.arange(G1.num_joints))
    root_pos = np.stack([0.2 * t, 0 * t, 0.75 + 0 * t], axis=1)
    yaw = 0.5 * t
    quat = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=1)
    clip = clip_from_positions(fps, G1.joint_names, joint_pos, root_pos, quat, source=source)
    return clip.replace(
        body_names=("pelvis", "torso_link"),
        body_pos_w=np.stack([root_pos, root_pos + np.array([0.0, 0.0, 0.05])], axis=1),
        body_quat_w=np.stack([quat, quat], axis=1),
        body_lin_vel_w=np.stack([clip.root_lin_vel, clip.root_lin_vel], axis=1),
        body_ang_vel_w=np.stack([clip.root_ang_vel, clip.root_ang_vel], axis=1),
    )


def test_the_motion_file_is_what_deploy_reads_and_its_ref_hashes_the_file(tmp_path: Path) -> None:
    clip = make_clip()
    path, ref = write_motion_for_policy(clip, tmp_path / "export", "sines", "torso_link")
    assert path == tmp_path / "export" / "sines.npz"
    assert ref.sha256 == hashlib.sha256(path.read_bytes()).hexdigest() == sha256_file(path)
    assert ref.sha256 != clip.sha256  # the clip's own hash is of its content, not of the file
    assert (ref.id, ref.fps, ref.num_frames, ref.anchor_body, ref.source) == (
        "sines", 50.0, 30, "torso_link", "test: sines"
    )  # fmt: skip
    data = read_npz(path)
    assert {"joint_names", "fps", "joint_pos", "joint_vel", "anchor_pos_w", "anchor_quat_w"} <= set(data)
    assert np.array_equal(data["anchor_pos_w"][:, 2], np.full(30, 0.80))  # torso_link: 0.75 + 0.05 m
    # Deploy's loader accepts it (sha256, fps, frames, joints), at the policy period: 50 Hz clip, 50 Hz policy.
    motion = deploy_load_motion(path, ref, G1.joint_names, control_dt=0.02)
    assert motion.num_ticks == 30 and np.array_equal(motion.joint_pos, clip.joint_pos)
    assert load_motion(path).sha256 == clip.sha256  # and the contract reads back the same content


def test_rewriting_the_same_clip_gives_the_same_ref_and_another_clip_is_not_silently_overwritten(
    tmp_path: Path,
) -> None:
    clip = make_clip()
    _, ref = write_motion_for_policy(clip, tmp_path, "m", "torso_link")
    _, again = write_motion_for_policy(clip, tmp_path, "m", "torso_link")
    assert again == ref  # deterministic bytes
    other = make_clip(frames=31)
    with pytest.raises(ExportError, match="already exists with other content"):
        write_motion_for_policy(other, tmp_path, "m", "torso_link")
    assert sha256_file(tmp_path / "m.npz") == ref.sha256  # the old file is intact
    _, new = write_motion_for_policy(other, tmp_path, "m", "torso_link", overwrite=True)
    assert new.num_frames == 31 and new.sha256 == sha256_file(tmp_path / "m.npz")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.npz"]  # no staged file left


def test_motion_without_anchor_and_bad_arguments(tmp_path: Path) -> None:
    clip = make_clip()
    path, ref = write_motion_for_policy(clip, tmp_path, "plain", "")
    assert ref.anchor_body == "" and "anchor_pos_w" not in read_npz(path)
    with pytest.raises(ExportError, match=r"anchor body 'head_link' is not in the clip \(bodies: \['pelvis', 'torso"):
        write_motion_for_policy(clip, tmp_path, "x", "head_link")
    for bad in ("", "../up", "a/b", ".hidden"):
        with pytest.raises(ExportError, match="plain file stem"):
            write_motion_for_policy(clip, tmp_path, bad, "")


def test_a_tracking_policy_and_its_motion_load_in_deploy(tmp_path: Path) -> None:
    _, ref = write_motion_for_policy(make_clip(), tmp_path, "sines", "torso_link")
    n = G1.num_joints
    terms = ("motion_joint_pos", "motion_joint_vel", "base_ang_vel", "joint_pos_rel", "joint_vel", "last_action")
    spec = PolicySpec(
        robot=RobotContract.from_robot_spec(G1),
        obs=ObsSpec(tuple(term_spec(t, num_joints=n, num_actions=n) for t in terms)),
        action=ActionSpec.from_robot_spec(G1),
        control_dt=0.02,
        physics_dt=0.005,
        g1stack_version="0.1.0",
        motion=ref,
    )
    path = export_onnx(mlp(spec.obs.dim, 16, n), spec, tmp_path / "tracker.onnx")
    runtime = load_in_deploy(path)
    assert runtime.motion is not None and runtime.motion.sha256 == ref.sha256 and runtime.motion.num_ticks == 30

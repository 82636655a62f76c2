"""The batched physics seam: the rollout backend equals the serial reference bit for bit, set_state touches only the
envs it names, results do not depend on threads or history, and bad inputs fail loudly."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from g1stack.sim.g1_model import G1Indices, build_g1_spec
from g1stack.sim.sensors import PELVIS_GYRO, PELVIS_QUAT, sensor_slice
from g1stack.train.env.physics import (
    PHYSICS_BACKENDS,
    BatchedPhysics,
    RolloutPhysics,
    SerialPhysics,
    bare_physics_throughput,
    clone_models,
    make_physics,
    physics_only_model,
)

N, STEPS, NSTEP = 8, 10, 4


@pytest.fixture(scope="module")
def base() -> mujoco.MjModel:
    """The physics-only G1 (no visual meshes: cheap to copy per env)."""
    return physics_only_model(build_g1_spec())


def _models(base: mujoco.MjModel, n: int = N) -> list[mujoco.MjModel]:
    """Per-env models that differ: env i's pelvis is (1 + 0.05·i) times as heavy."""
    models = clone_models(base, n)
    for i, m in enumerate(models):
        m.body_mass[1] = base.body_mass[1] * (1.0 + 0.05 * i)
    return models


def _start(base: mujoco.MjModel, rng: np.random.Generator, n: int = N) -> tuple[np.ndarray, np.ndarray]:
    """The default pose with ±0.05 rad of joint noise and small random velocities."""
    idx = G1Indices.from_model(base)
    qpos = np.tile(base.key_qpos[0], (n, 1))
    qpos[:, idx.qpos_adr] += rng.uniform(-0.05, 0.05, (n, idx.qpos_adr.size))
    qvel = rng.normal(0.0, 0.1, (n, base.nv))
    return qpos, qvel


def _ctrls(base: mujoco.MjModel, seed: int, n: int = N) -> np.ndarray:
    """Random position targets around the default pose. Shape: (STEPS, n, nu)."""
    return base.key_ctrl[0] + np.random.default_rng(seed).normal(0.0, 0.2, (STEPS, n, base.nu))


def _run(physics: BatchedPhysics, ctrls: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    out = []
    for ctrl in ctrls:
        physics.step(ctrl, NSTEP)
        out.append((physics.get_qpos().copy(), physics.get_qvel().copy(), physics.sensordata.copy()))
    return out


def test_rollout_equals_serial_bit_for_bit(base: mujoco.MjModel) -> None:
    qpos, qvel = _start(base, np.random.default_rng(0))
    ctrls = _ctrls(base, 1)
    ids = np.arange(N)
    with RolloutPhysics(_models(base), nthread=2) as fast, SerialPhysics(_models(base)) as ref:
        assert fast.nthread == 2
        fast.set_state(ids, qpos, qvel)
        ref.set_state(ids, qpos, qvel)
        np.testing.assert_array_equal(fast.sensordata, ref.sensordata)
        for t, (a, b) in enumerate(zip(_run(fast, ctrls), _run(ref, ctrls), strict=True)):
            for name, x, y in zip(("qpos", "qvel", "sensordata"), a, b, strict=True):
                np.testing.assert_array_equal(x, y, err_msg=f"{name} after control step {t}")
        final = fast.get_qpos()
        # The robots moved (40 substeps = 0.2 s of random targets), and the per-env models matter: identical
        # starts and ctrl on models 0 and 1 (different pelvis masses) end in different states.
        assert np.abs(final - qpos).max() > 1e-2
        np.testing.assert_allclose(fast.state[:, 0], STEPS * NSTEP * base.opt.timestep, rtol=1e-12)  # time: 0.2 s
    same_start = (np.tile(qpos[0], (2, 1)), np.tile(qvel[0], (2, 1)))
    with RolloutPhysics(_models(base, 2), nthread=2) as two:
        two.set_state(np.arange(2), *same_start)
        two.step(np.tile(ctrls[0, 0], (2, 1)), NSTEP)
        assert not np.array_equal(two.get_qpos()[0], two.get_qpos()[1])


def test_results_do_not_depend_on_threads_or_history(base: mujoco.MjModel) -> None:
    qpos, qvel = _start(base, np.random.default_rng(2))
    ctrls = _ctrls(base, 3)
    ids = np.arange(N)
    runs = []
    for nthread in (1, 2, 3):
        with RolloutPhysics(_models(base), nthread=nthread) as physics:
            if nthread == 3:
                # Some history first: the thread-local MjData hold other warm starts and contacts now.
                physics.set_state(ids, *_start(base, np.random.default_rng(9)))
                _run(physics, _ctrls(base, 10)[:3])
            physics.set_state(ids, qpos, qvel)
            runs.append(_run(physics, ctrls))
    for other in runs[1:]:
        for a, b in zip(runs[0], other, strict=True):
            for x, y in zip(a, b, strict=True):
                np.testing.assert_array_equal(x, y)


def test_sensordata_describes_the_state_one_substep_before(base: mujoco.MjModel) -> None:
    """After a 4-substep step, the sensors equal those of the state after 3 substeps: the pelvis gyro reads that
    state's body-frame angular velocity qvel[3:6] (the IMU site is not rotated in the pelvis), the IMU quaternion
    its pelvis quaternion qpos[3:7]."""
    qpos, qvel = _start(base, np.random.default_rng(4), n=2)
    ctrl = _ctrls(base, 5, n=2)[0]
    gyro, quat = sensor_slice(base, PELVIS_GYRO), sensor_slice(base, PELVIS_QUAT)
    with RolloutPhysics(_models(base, 2), nthread=1) as four, RolloutPhysics(_models(base, 2), nthread=1) as three:
        four.set_state(np.arange(2), qpos, qvel)
        three.set_state(np.arange(2), qpos, qvel)
        four.step(ctrl, 4)
        three.step(ctrl, 3)
        np.testing.assert_allclose(four.sensordata[:, gyro], three.get_qvel()[:, 3:6], rtol=0, atol=1e-12)
        np.testing.assert_allclose(four.sensordata[:, quat], three.get_qpos()[:, 3:7], rtol=0, atol=1e-12)
        # ... and not the current state (0.005 s later the angular velocity has changed).
        assert np.abs(four.sensordata[:, gyro] - four.get_qvel()[:, 3:6]).max() > 1e-4


def test_set_state_on_a_subset_leaves_the_others_untouched(base: mujoco.MjModel) -> None:
    qpos, qvel = _start(base, np.random.default_rng(6))
    ctrls = _ctrls(base, 7)
    gyro = sensor_slice(base, PELVIS_GYRO)
    for physics in (RolloutPhysics(_models(base), nthread=2), SerialPhysics(_models(base))):
        physics.set_state(np.arange(N), qpos, qvel)
        _run(physics, ctrls[:2])
        before = (physics.get_qpos().copy(), physics.get_qvel().copy(), physics.sensordata.copy(), physics.state)
        ids = np.array([5, 1])
        new_qpos = np.tile(base.key_qpos[0], (2, 1))
        new_qvel = np.zeros((2, base.nv))
        new_qvel[:, 3:6] = [[0.1, 0.2, 0.3], [-0.3, 0.0, 0.4]]  # pelvis angular velocity, rad/s, body frame
        physics.set_state(ids, new_qpos, new_qvel)
        others = np.setdiff1d(np.arange(N), ids)
        for x, y in zip(
            (physics.get_qpos(), physics.get_qvel(), physics.sensordata, physics.state), before, strict=True
        ):
            np.testing.assert_array_equal(x[others], y[others])
        np.testing.assert_array_equal(physics.get_qpos()[ids], new_qpos)
        np.testing.assert_array_equal(physics.get_qvel()[ids], new_qvel)
        np.testing.assert_array_equal(physics.state[ids, 0], [0.0, 0.0])  # time reset, s
        # The sensors of the reset envs describe the new state (mj_forward), not the pre-reset one.
        np.testing.assert_allclose(physics.sensordata[ids, gyro], new_qvel[:, 3:6], rtol=0, atol=1e-12)
        physics.close()


def test_state_views_are_read_only(base: mujoco.MjModel) -> None:
    with SerialPhysics(_models(base, 2)) as physics:
        np.testing.assert_array_equal(physics.get_qpos(), np.tile(base.qpos0, (2, 1)))  # start: mj_resetData's
        for view in (physics.get_qpos(), physics.get_qvel(), physics.sensordata):
            with pytest.raises(ValueError, match="read-only"):
                view[0, 0] = 1.0


def test_shape_and_argument_errors(base: mujoco.MjModel) -> None:
    physics = RolloutPhysics(_models(base, 2), nthread=2)
    nq, nv, nu = base.nq, base.nv, base.nu
    with pytest.raises(ValueError, match=r"ctrl must have shape \(2, 29\)"):
        physics.step(np.zeros((2, nu + 1)), 4)
    with pytest.raises(ValueError, match="NaN"):
        physics.step(np.full((2, nu), np.nan), 4)
    for bad in (0, -1, 2.0, True):
        with pytest.raises(ValueError, match="nstep"):
            physics.step(np.zeros((2, nu)), bad)
    with pytest.raises(ValueError, match=r"qpos must have shape \(1, 36\)"):
        physics.set_state(np.array([0]), np.zeros((1, nq - 1)), np.zeros((1, nv)))
    with pytest.raises(ValueError, match=r"\[0, 2\)"):
        physics.set_state(np.array([2]), np.zeros((1, nq)), np.zeros((1, nv)))
    with pytest.raises(ValueError, match="repeat"):
        physics.set_state(np.array([1, 1]), np.zeros((2, nq)), np.zeros((2, nv)))
    with pytest.raises(ValueError, match="integer"):
        physics.set_state(np.array([0.0]), np.zeros((1, nq)), np.zeros((1, nv)))
    physics.close()
    with pytest.raises(RuntimeError, match="closed"):
        physics.step(np.zeros((2, nu)), 4)

    with pytest.raises(ValueError, match="nthread"):
        RolloutPhysics(_models(base, 2), nthread=0)
    with pytest.raises(ValueError, match="chunk_size"):
        RolloutPhysics(_models(base, 2), chunk_size=0)
    shared = clone_models(base, 1) * 2
    with pytest.raises(ValueError, match=r"models\[0\] and models\[1\] are the same MjModel"):
        SerialPhysics(shared)
    other = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><freejoint/><geom size='.1'/></body></worldbody></mujoco>"
    )
    with pytest.raises(ValueError, match=r"models\[1\] differs in size"):
        SerialPhysics([clone_models(base, 1)[0], other])
    with pytest.raises(ValueError, match="non-empty list"):
        SerialPhysics([])


def test_registry(base: mujoco.MjModel) -> None:
    from g1stack.train.env.physics_batch import BatchPhysics

    assert sorted(PHYSICS_BACKENDS) == ["batch", "rollout", "serial"]
    for name, cls in (("rollout", RolloutPhysics), ("serial", SerialPhysics), ("batch", BatchPhysics)):
        physics = make_physics(name, _models(base, 2), nthread=2)
        assert type(physics) is cls and isinstance(physics, BatchedPhysics)
        assert physics.num_envs == 2
        physics.close()
        # From one base model: rollout/serial clone it per env, batch keeps one model.
        physics = make_physics(name, base, nthread=2, num_envs=3)
        assert type(physics) is cls and physics.num_envs == 3
        np.testing.assert_array_equal(physics.get_model(2).body_mass, base.body_mass)
        physics.close()
    with pytest.raises(ValueError, match=r"unknown physics backend 'nope'; registered: batch, rollout, serial"):
        make_physics("nope", _models(base, 1))
    with pytest.raises(ValueError, match="needs num_envs"):
        make_physics("rollout", base)


def test_nthread_is_capped_at_num_envs(base: mujoco.MjModel) -> None:
    with RolloutPhysics(_models(base, 2), nthread=16) as physics:
        assert physics.nthread == 2


def test_bare_throughput_reports_consistent_rates(base: mujoco.MjModel) -> None:
    result = bare_physics_throughput(base, num_envs=4, nthread=1, nstep=4, seconds=0.05)
    assert result["steps"] >= 1 and result["seconds"] >= 0.05
    # policy steps/s = steps · num_envs / seconds; physics steps/s = that · nstep.
    assert result["policy_steps_per_s"] == pytest.approx(result["steps"] * 4 / result["seconds"])
    assert result["physics_steps_per_s"] == pytest.approx(4 * result["policy_steps_per_s"])
    assert (result["num_envs"], result["nthread"], result["nstep"]) == (4.0, 1.0, 4.0)


def test_physics_only_model_keeps_the_dynamics(base: mujoco.MjModel, g1_model: mujoco.MjModel) -> None:
    # The full model carries ~76 MB of meshes and textures per copy; the physics-only one a fraction of a MB.
    assert base.nbuffer < g1_model.nbuffer / 100
    assert base.nmesh == 0 and base.ntex == 0
    assert (base.nq, base.nv, base.nu, base.nsensordata) == (
        g1_model.nq,
        g1_model.nv,
        g1_model.nu,
        g1_model.nsensordata,
    )
    qpos, qvel = _start(base, np.random.default_rng(8), n=1)
    ctrl = _ctrls(base, 9, n=1)
    slim, full = SerialPhysics([clone_models(base, 1)[0]]), SerialPhysics([clone_models(g1_model, 1)[0]])
    for physics in (slim, full):
        physics.set_state(np.array([0]), qpos, qvel)
    for a, b in zip(_run(slim, ctrl[:3]), _run(full, ctrl[:3]), strict=True):
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x, y)


def test_physics_only_model_refuses_when_visual_geoms_carry_mass() -> None:
    # The box is visual (contype = conaffinity = 0) but, with no <inertial>, it gives the body mass.
    xml = """<mujoco><worldbody><body><freejoint/>
        <geom type="box" size=".1 .1 .1" contype="0" conaffinity="0"/><geom type="sphere" size=".05"/>
        </body></worldbody></mujoco>"""
    with pytest.raises(ValueError, match="changed body_mass"):
        physics_only_model(mujoco.MjSpec.from_string(xml))


def test_a_diverging_env_is_handled_alike_and_alone(base: mujoco.MjModel) -> None:
    """A joint velocity of 2e10 rad/s trips MuJoCo's bad-qvel check (> 1e10): mj_step resets that env's data and
    raises a warning, after which rollout freezes it for the rest of the call; the serial reference does the same,
    and the healthy env 0 is unaffected."""
    qpos = np.tile(base.key_qpos[0], (2, 1))
    qvel = np.zeros((2, base.nv))
    qvel[1, 10] = 2e10
    ctrl = np.tile(base.key_ctrl[0], (2, 1))
    results = []
    for cls in (RolloutPhysics, SerialPhysics):
        with cls(_models(base, 2), nthread=2) as physics:
            physics.set_state(np.arange(2), qpos, qvel)
            physics.step(ctrl, NSTEP)
            results.append((physics.state, physics.sensordata.copy()))
    for x, y in zip(*results, strict=True):
        np.testing.assert_array_equal(x, y)
    state = results[0][0]
    assert state[1, 0] == base.opt.timestep  # one step (the one that reset it) and then frozen: time 0.005 s
    assert state[0, 0] == pytest.approx(NSTEP * base.opt.timestep)
    assert np.isfinite(state).all()

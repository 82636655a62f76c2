"""The batch backend (mujoco.batch, persistent MjData): bit for bit equal to one MjData per env stepped in a loop (its
reference: the same maths, warm starts kept), its bound-field sensors equal MuJoCo's sensors, randomised fields equal
per-model writes, and within a stated tolerance of the rollout backend (whose zero warm start differs)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from g1stack.train.env.physics import RolloutPhysics, clone_models
from g1stack.train.env.physics_batch import BatchPhysics
from g1stack.train.env.randomization import DomainRandomizationConfig, ModelRandomizer
from g1stack.train.env.tracking_model import TrackingModel, build_tracking_model

N, NSTEP = 6, 4


@pytest.fixture(scope="module")
def tracking() -> TrackingModel:
    return build_tracking_model()


def _start(model: mujoco.MjModel, rng: np.random.Generator, n: int = N, fall: bool = False):
    """Default pose with joint noise; ``fall``: low, tilted pelvises whose knees, elbows and torso hit the floor."""
    qpos = np.tile(model.key_qpos[0], (n, 1))
    qpos[:, 7:] += rng.uniform(-0.1, 0.1, (n, model.nq - 7))
    qvel = rng.normal(0.0, 0.3, (n, model.nv))
    if fall:
        angle = rng.uniform(0.8, 1.4, n)  # rad about x: the robot lies nearly on its side
        qpos[:, 3:7] = np.stack([np.cos(angle / 2), np.sin(angle / 2), 0 * angle, 0 * angle], axis=1)
        qpos[:, 2] = 0.25
    return qpos, qvel


class LoopReference:
    """The batch's reference: one MjData per env (sensors on), ``nstep × mj_step``, nothing reset in between."""

    def __init__(self, models: list[mujoco.MjModel], qpos: np.ndarray, qvel: np.ndarray) -> None:
        self.models, self.datas = models, [mujoco.MjData(m) for m in models]
        for m, d, q, v in zip(models, self.datas, qpos, qvel, strict=True):
            d.qpos[:], d.qvel[:] = q, v
            mujoco.mj_forward(m, d)

    def step(self, ctrl: np.ndarray, nstep: int) -> None:
        for m, d, c in zip(self.models, self.datas, ctrl, strict=True):
            d.ctrl[:] = c
            for _ in range(nstep):
                mujoco.mj_step(m, d)

    def qpos_qvel(self) -> tuple[np.ndarray, np.ndarray]:
        return np.stack([d.qpos for d in self.datas]), np.stack([d.qvel for d in self.datas])

    def sensors_now(self) -> np.ndarray:
        """MuJoCo's sensors of the current state (mj_forward on a copy, so the loop itself is not disturbed)."""
        out = []
        for m, d in zip(self.models, self.datas, strict=True):
            copy = mujoco.MjData(m)
            mujoco.mj_copyData(copy, m, d)
            mujoco.mj_forward(m, copy)
            out.append(copy.sensordata.copy())
        return np.stack(out)


def _models(model: mujoco.MjModel, n: int = N) -> list[mujoco.MjModel]:
    """Per-env models that differ: pelvis (1 + 0.05·i) times as heavy, constants recomputed."""
    models = clone_models(model, n)
    for i, m in enumerate(models):
        m.body_mass[1] *= 1.0 + 0.05 * i
        mujoco.mj_setConst(m, mujoco.MjData(m))
    return models


def test_batch_equals_a_loop_of_persistent_mjdata_bit_for_bit(tracking: TrackingModel) -> None:
    m = tracking.model
    rng = np.random.default_rng(0)
    qpos, qvel = _start(m, rng)
    ctrls = m.key_ctrl[0] + rng.normal(0.0, 0.3, (12, N, m.nu))
    results = []
    for nthread in (1, 3):
        models = _models(m)
        with BatchPhysics(models, nthread=nthread) as batch:
            assert batch.nthread == nthread
            batch.set_state(np.arange(N), qpos, qvel)
            ref = LoopReference(models, qpos, qvel)
            run = []
            for t, ctrl in enumerate(ctrls):
                batch.step(ctrl, NSTEP)
                ref.step(ctrl, NSTEP)
                q, v = ref.qpos_qvel()
                np.testing.assert_array_equal(batch.get_qpos(), q, err_msg=f"qpos after step {t}")
                np.testing.assert_array_equal(batch.get_qvel(), v, err_msg=f"qvel after step {t}")
                run.append(batch.get_qpos().copy())
            # time advanced 12 × 4 × 5 ms = 0.24 s; the per-env masses matter (same ctrl noise, different envs)
            np.testing.assert_allclose(batch.state[:, 0], 12 * NSTEP * m.opt.timestep, rtol=1e-12)
            results.append(run)
    for a, b in zip(*results, strict=True):
        np.testing.assert_array_equal(a, b)  # thread count changes nothing


def test_bound_field_sensors_equal_mujocos_sensors(tracking: TrackingModel) -> None:
    """Frame positions, orientations and the COM are copies (exact); the velocities are cvel moved to the body
    origin, as mj_objectVelocity does, up to rounding (1e-12); the forbidden contacts agree exactly as booleans,
    on falling robots that make some of them and not others. Unsupported sensors (the IMUs) read NaN."""
    m, lay = tracking.model, tracking.sensors
    rng = np.random.default_rng(1)
    qpos, qvel = _start(m, rng, fall=True)
    models = clone_models(m, N)
    contacts_seen = np.zeros(lay.forbidden_contacts.size, dtype=bool)
    with BatchPhysics(models, nthread=2) as batch:
        batch.set_state(np.arange(N), qpos, qvel)
        ref = LoopReference(models, qpos, qvel)
        supported = batch._sensors.supported
        exact = np.concatenate([lay.body_pos.ravel(), lay.body_quat.ravel(), lay.com_pos])
        vel = np.concatenate([lay.body_lin_vel.ravel(), lay.body_ang_vel.ravel()])
        assert supported[exact].all() and supported[vel].all() and supported[lay.forbidden_contacts].all()
        assert np.isnan(batch.sensordata[:, ~supported]).all() and (~supported).sum() > 0
        for t in range(15):
            expected = ref.sensors_now()
            got = batch.sensordata
            np.testing.assert_array_equal(got[:, exact], expected[:, exact], err_msg=f"step {t}")
            np.testing.assert_allclose(got[:, vel], expected[:, vel], rtol=0, atol=1e-12, err_msg=f"step {t}")
            np.testing.assert_array_equal(
                got[:, lay.forbidden_contacts] > 0.5, expected[:, lay.forbidden_contacts] > 0.5
            )
            contacts_seen |= np.any(expected[:, lay.forbidden_contacts] > 0.5, axis=0)
            ctrl = m.key_ctrl[0] + rng.normal(0.0, 0.3, (N, m.nu))
            batch.step(ctrl, NSTEP)
            ref.step(ctrl, NSTEP)
    assert 2 <= contacts_seen.sum() < contacts_seen.size  # some bodies touched the floor, not all


def test_randomised_fields_equal_per_model_writes(tracking: TrackingModel) -> None:
    """ModelRandomizer through set_model_fields (expanded fields + Batch.set_const) gives the models the per-model
    path gives (apply: writes + mj_setConst), and the same trajectories bit for bit."""
    m, idx = tracking.model, build_tracking_model().idx
    cfg = DomainRandomizationConfig()
    ids = np.array([0, 2, 3, 5])
    models = clone_models(m, N)
    ModelRandomizer(m, cfg, idx).apply(models, ids, np.random.default_rng(4))
    rng = np.random.default_rng(2)
    qpos, qvel = _start(m, rng)
    ctrls = m.key_ctrl[0] + rng.normal(0.0, 0.3, (6, N, m.nu))
    with BatchPhysics(m, nthread=2, num_envs=N) as batch:
        ModelRandomizer(m, cfg, idx).apply_to(batch, ids, np.random.default_rng(4))
        for i in range(N):
            got = batch.get_model(i)
            for name in ("geom_friction", "geom_priority", "body_mass", "body_inertia", "body_ipos",
                         "actuator_gainprm", "actuator_biasprm", "actuator_forcerange", "body_subtreemass",
                         "body_invweight0", "dof_invweight0"):  # fmt: skip
                np.testing.assert_array_equal(getattr(got, name), getattr(models[i], name), err_msg=f"{name} {i}")
        assert not np.array_equal(batch.get_model(0).body_mass, m.body_mass)  # randomised
        np.testing.assert_array_equal(batch.get_model(1).body_mass, m.body_mass)  # not in ids
        batch.set_state(np.arange(N), qpos, qvel)
        ref = LoopReference(models, qpos, qvel)
        for ctrl in ctrls:
            batch.step(ctrl, NSTEP)
            ref.step(ctrl, NSTEP)
        np.testing.assert_array_equal(batch.get_qpos(), ref.qpos_qvel()[0])


def test_set_state_restarts_only_the_named_envs_cold(tracking: TrackingModel) -> None:
    """A reset env continues exactly as a fresh MjData started at its new state (time, warm start zeroed); the
    others go on as if nothing happened."""
    m = tracking.model
    rng = np.random.default_rng(3)
    qpos, qvel = _start(m, rng)
    ctrls = m.key_ctrl[0] + rng.normal(0.0, 0.3, (6, N, m.nu))
    models = clone_models(m, N)
    with BatchPhysics(models, nthread=2) as batch:
        batch.set_state(np.arange(N), qpos, qvel)
        ref = LoopReference(models, qpos, qvel)
        for ctrl in ctrls[:3]:
            batch.step(ctrl, NSTEP)
            ref.step(ctrl, NSTEP)
        ids = np.array([4, 1])  # unsorted on purpose
        new_qpos, new_qvel = _start(m, np.random.default_rng(9), n=2)
        batch.set_state(ids, new_qpos, new_qvel)
        np.testing.assert_array_equal(batch.state[ids, 0], [0.0, 0.0])
        fresh = LoopReference([models[4], models[1]], new_qpos, new_qvel)
        for ctrl in ctrls[3:]:
            batch.step(ctrl, NSTEP)
            ref.step(ctrl, NSTEP)
            fresh.step(ctrl[ids], NSTEP)
        others = np.array([0, 2, 3, 5])
        np.testing.assert_array_equal(batch.get_qpos()[others], ref.qpos_qvel()[0][others])
        np.testing.assert_array_equal(batch.get_qpos()[ids], fresh.qpos_qvel()[0])
        np.testing.assert_array_equal(batch.get_qvel()[ids], fresh.qpos_qvel()[1])


def test_batch_stays_within_tolerance_of_rollout(tracking: TrackingModel) -> None:
    """Rollout zeroes the solver warm start at every policy step, the batch carries it over: the Newton solver
    stops at its tolerance from a different start, so the trajectories differ by solver-tolerance amounts, which
    the contacts of a standing robot do not amplify over 0.2 s. Bound: 1e-5 (m or rad; ~1e-7 seen) after 10
    steps; and they do differ (else the warm start would not be carried over)."""
    m = tracking.model
    rng = np.random.default_rng(5)
    qpos, qvel = _start(m, rng)
    ctrls = m.key_ctrl[0] + rng.normal(0.0, 0.1, (10, N, m.nu))
    with BatchPhysics(clone_models(m, N), nthread=2) as batch, RolloutPhysics(clone_models(m, N), nthread=2) as ro:
        for p in (batch, ro):
            p.set_state(np.arange(N), qpos, qvel)
        for ctrl in ctrls:
            batch.step(ctrl, NSTEP)
            ro.step(ctrl, NSTEP)
        diff = np.abs(batch.get_qpos() - ro.get_qpos()).max()
        assert 0.0 < diff < 1e-5, diff
        assert np.abs(batch.get_qpos() - qpos).max() > 1e-2  # the robots moved


def test_argument_errors_and_read_only_views(tracking: TrackingModel) -> None:
    m = tracking.model
    with pytest.raises(ValueError, match="num_envs"):
        BatchPhysics(m)
    with pytest.raises(ValueError, match="nthread"):
        BatchPhysics(m, nthread=0, num_envs=2)
    batch = BatchPhysics(m, nthread=4, num_envs=2)
    assert batch.nthread == 2  # capped at num_envs
    np.testing.assert_array_equal(batch.get_qpos(), np.tile(m.qpos0, (2, 1)))
    for view in (batch.get_qpos(), batch.get_qvel(), batch.sensordata):
        with pytest.raises(ValueError, match="read-only"):
            view[0, 0] = 1.0
    with pytest.raises(ValueError, match=r"ctrl must have shape \(2, 29\)"):
        batch.step(np.zeros((2, m.nu + 1)), 4)
    with pytest.raises(ValueError, match="nstep"):
        batch.step(np.zeros((2, m.nu)), 0)
    with pytest.raises(ValueError, match="repeat"):
        batch.set_state(np.array([1, 1]), np.zeros((2, m.nq)), np.zeros((2, m.nv)))
    batch.close()
    with pytest.raises(RuntimeError, match="closed"):
        batch.step(np.zeros((2, m.nu)), 4)

"""Domain randomisation: config defaults, validation and presets; model terms drawn in range, written from the base
values (never compounding), only for the envs named, and visible in the simulated actuator forces and contacts;
the per-env draws and the push schedule the env applies itself."""

from __future__ import annotations

import math
from collections import defaultdict

import mujoco
import numpy as np
import pytest

from g1stack.contract.errors import SpecError
from g1stack.sim.g1_model import G1Indices, build_g1_spec
from g1stack.sim.scene import FLOOR_GEOM
from g1stack.train.env.physics import clone_models, physics_only_model
from g1stack.train.env.randomization import (
    DomainRandomizationConfig,
    IntRange,
    ModelRandomizer,
    PushConfig,
    PushSchedule,
    Range,
    dr_preset,
    push_qvel_delta,
    sample_joint_offsets,
    sample_latency,
)

N = 8
MODEL_FIELDS = (
    "geom_friction",
    "geom_priority",
    "body_mass",
    "body_inertia",
    "body_ipos",
    "body_subtreemass",
    "actuator_gainprm",
    "actuator_biasprm",
    "actuator_forcerange",
)
"""Every model field the randomiser may write (body_subtreemass: recomputed by mj_setConst)."""


@pytest.fixture(scope="module")
def base() -> mujoco.MjModel:
    return physics_only_model(build_g1_spec())


@pytest.fixture(scope="module")
def idx(base: mujoco.MjModel) -> G1Indices:
    return G1Indices.from_model(base)


def _assert_same(a: mujoco.MjModel, b: mujoco.MjModel, names: tuple[str, ...] = MODEL_FIELDS) -> None:
    for name in names:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


# -- config -------------------------------------------------------------------------------------------------------


def test_defaults_are_the_documented_ranges() -> None:
    cfg = DomainRandomizationConfig()
    assert cfg.enabled and cfg.obs_noise and cfg.friction_geoms == "feet" and cfg.com_body == "torso_link"
    assert cfg.friction == Range(0.3, 1.2)
    for scale in (cfg.body_mass_scale, cfg.kp_scale, cfg.kd_scale, cfg.effort_scale):
        assert scale == Range(0.9, 1.1)
    assert cfg.torso_com_offset == (Range(-0.025, 0.025), Range(-0.05, 0.05), Range(-0.05, 0.05))
    assert cfg.action_latency_steps == IntRange(0, 1)
    assert cfg.joint_offset == Range(-0.01, 0.01)
    assert cfg.push == PushConfig(
        Range(1.0, 3.0),
        (Range(-0.5, 0.5), Range(-0.5, 0.5), Range(-0.2, 0.2)),
        (Range(-0.52, 0.52), Range(-0.52, 0.52), Range(-0.78, 0.78)),
    )


@pytest.mark.parametrize(
    ("build", "field"),
    [
        (lambda: Range(1.0, 0.0), "low"),
        (lambda: Range(0.0, math.inf), "high"),
        (lambda: IntRange(0, 1.5), "high"),
        (lambda: DomainRandomizationConfig(kp_scale=Range(0.0, 1.0)), "kp_scale"),
        (lambda: DomainRandomizationConfig(friction=Range(-0.1, 1.0)), "friction"),
        (lambda: DomainRandomizationConfig(action_latency_steps=IntRange(-1, 1)), "action_latency_steps"),
        (lambda: DomainRandomizationConfig(friction_geoms="hands"), "friction_geoms"),
        (lambda: DomainRandomizationConfig(torso_com_offset=(Range(0, 1),)), "torso_com_offset"),
        (lambda: DomainRandomizationConfig(kd_scale=(0.9, 1.1)), "kd_scale"),
        (lambda: PushConfig(interval_s=Range(0.0, 1.0)), "interval_s"),
    ],
)
def test_invalid_values_raise_spec_errors(build, field: str) -> None:
    with pytest.raises(SpecError) as info:
        build()
    assert info.value.field == field


def test_presets_switch_the_right_terms() -> None:
    every = (
        "friction",
        "body_mass_scale",
        "torso_com_offset",
        "kp_scale",
        "kd_scale",
        "effort_scale",
        "action_latency_steps",
        "joint_offset",
        "obs_noise",
        "push",
    )
    assert DomainRandomizationConfig.default().active_terms() == every
    assert DomainRandomizationConfig.none().active_terms() == ()
    assert not DomainRandomizationConfig.none().enabled
    ablation = DomainRandomizationConfig.without_actuator_and_latency()
    assert ablation.active_terms() == (
        "friction",
        "body_mass_scale",
        "torso_com_offset",
        "joint_offset",
        "obs_noise",
        "push",
    )
    assert ablation.friction == Range(0.3, 1.2)  # the rest keep their default ranges
    # The master switch overrides every term.
    assert DomainRandomizationConfig(enabled=False).active_terms() == ()
    assert dr_preset("no_actuator_latency") == ablation
    with pytest.raises(ValueError, match="presets: default, none, no_actuator_latency"):
        dr_preset("max")
    with pytest.raises(ValueError, match="unknown randomisation term"):
        ablation.is_active("gravity")


def test_dict_round_trip_and_errors() -> None:
    cfg = DomainRandomizationConfig.without_actuator_and_latency()
    plain = cfg.as_dict()
    assert plain["friction"] == [0.3, 1.2] and plain["kp_scale"] is None
    assert plain["push"]["lin_vel"] == [[-0.5, 0.5], [-0.5, 0.5], [-0.2, 0.2]]
    assert DomainRandomizationConfig.from_dict(plain) == cfg
    partial = DomainRandomizationConfig.from_dict({"friction": {"low": 0.5, "high": 0.8}, "push": None})
    assert partial.friction == Range(0.5, 0.8) and partial.push is None and partial.kp_scale == Range(0.9, 1.1)
    with pytest.raises(SpecError) as info:
        DomainRandomizationConfig.from_dict({"gravity": [0, 1]})
    assert info.value.field == "gravity"
    with pytest.raises(SpecError) as info:
        DomainRandomizationConfig.from_dict({"push": {"interval_s": [3.0, 1.0]}})
    assert info.value.field == "push.interval_s.low"


# -- model terms -------------------------------------------------------------------------------------------------


def test_every_draw_lies_in_its_range_and_covers_it(base: mujoco.MjModel, idx: G1Indices) -> None:
    cfg = DomainRandomizationConfig()
    models = clone_models(base, N)
    randomizer = ModelRandomizer(base, cfg, idx)
    rng = np.random.default_rng(0)
    draws: dict[str, list[np.ndarray]] = defaultdict(list)
    for _ in range(40):  # 40 × 8 envs = 320 friction draws, 320 × 29 = 9280 per-joint draws
        randomizer.apply(models, np.arange(N), rng)
        for k, v in randomizer.params.items():
            draws[k].append(v.copy())
    com = np.concatenate(draws["torso_com_offset"])
    ranges = {
        "friction": (np.concatenate(draws["friction"]), 0.3, 1.2),
        "body_mass_scale": (np.concatenate(draws["body_mass_scale"]), 0.9, 1.1),
        "kp_scale": (np.concatenate(draws["kp_scale"]), 0.9, 1.1),
        "kd_scale": (np.concatenate(draws["kd_scale"]), 0.9, 1.1),
        "effort_scale": (np.concatenate(draws["effort_scale"]), 0.9, 1.1),
        "com_x": (com[:, 0], -0.025, 0.025),
        "com_y": (com[:, 1], -0.05, 0.05),
        "com_z": (com[:, 2], -0.05, 0.05),
    }
    for name, (values, low, high) in ranges.items():
        width = high - low
        assert values.min() >= low and values.max() <= high, name
        # Covered: with >= 320 uniform draws the extremes lie within 5 % of the width of the bounds
        # (probability of missing one: 0.95^320 ≈ 7e-8).
        assert values.min() < low + 0.05 * width and values.max() > high - 0.05 * width, name
    assert randomizer.params["body_mass_scale"].shape == (N, base.nbody - 1)
    assert randomizer.params["kp_scale"].shape == (N, 29)

    # The models hold exactly what params says, written from the base values.
    p, a = randomizer.params, idx.actuator_ids
    torso = mujoco.mj_name2id(base, mujoco.mjtObj.mjOBJ_BODY, "torso_link")
    feet = randomizer.friction_geom_ids
    assert feet.size == 14  # 7 sole capsules per foot
    for i, m in enumerate(models):
        np.testing.assert_array_equal(m.geom_friction[feet, 0], p["friction"][i])
        np.testing.assert_array_equal(m.body_mass[1:], base.body_mass[1:] * p["body_mass_scale"][i])
        np.testing.assert_array_equal(m.body_inertia[1:], base.body_inertia[1:] * p["body_mass_scale"][i][:, None])
        np.testing.assert_array_equal(m.body_ipos[torso], base.body_ipos[torso] + p["torso_com_offset"][i])
        kp = base.actuator_gainprm[a, 0] * p["kp_scale"][i]
        np.testing.assert_array_equal(m.actuator_gainprm[a, 0], kp)
        np.testing.assert_array_equal(m.actuator_biasprm[a, 1], -kp)
        np.testing.assert_array_equal(m.actuator_biasprm[a, 2], base.actuator_biasprm[a, 2] * p["kd_scale"][i])
        np.testing.assert_array_equal(
            m.actuator_forcerange[a], base.actuator_forcerange[a] * p["effort_scale"][i][:, None]
        )
        # mj_setConst recomputed the derived constants: the pelvis subtree holds every robot body.
        assert m.body_subtreemass[1] == pytest.approx(m.body_mass[1:].sum(), rel=1e-12)


def test_repeated_apply_does_not_compound(base: mujoco.MjModel, idx: G1Indices) -> None:
    models = clone_models(base, 2)
    randomizer = ModelRandomizer(base, DomainRandomizationConfig(), idx, num_envs=2)
    for seed in (1, 2, 3):
        randomizer.apply(models, np.arange(2), np.random.default_rng(seed))
    # After three applies, env 0 = base × the LAST draw only (seed 3), bit for bit the same as one fresh apply.
    fresh = clone_models(base, 2)
    ModelRandomizer(base, DomainRandomizationConfig(), idx, num_envs=2).apply(
        fresh, np.arange(2), np.random.default_rng(3)
    )
    for m, f in zip(models, fresh, strict=True):
        _assert_same(m, f)


def test_envs_not_listed_are_untouched(base: mujoco.MjModel, idx: G1Indices) -> None:
    models = clone_models(base, N)
    randomizer = ModelRandomizer(base, DomainRandomizationConfig(), idx, num_envs=N)
    randomizer.apply(models, np.array([0, 2, 7]), np.random.default_rng(4))
    for i in (1, 3, 4, 5, 6):
        _assert_same(models[i], base)
        np.testing.assert_array_equal(randomizer.params["kp_scale"][i], 1.0)  # neutral row
        np.testing.assert_array_equal(randomizer.params["torso_com_offset"][i], 0.0)
    assert not np.array_equal(models[0].actuator_gainprm, base.actuator_gainprm)
    with pytest.raises(ValueError, match=r"\[0, 8\)"):
        randomizer.apply(models, np.array([8]), np.random.default_rng(0))
    with pytest.raises(ValueError, match="expected 8 models"):
        randomizer.apply(models[:4], np.array([0]), np.random.default_rng(0))


@pytest.mark.parametrize(
    ("term", "untouched", "changed"),
    [
        ("friction", ("geom_friction", "geom_priority"), "body_mass"),
        ("body_mass_scale", ("body_mass", "body_inertia"), "body_ipos"),
        ("torso_com_offset", ("body_ipos",), "body_mass"),
        ("kp_scale", ("actuator_gainprm",), "actuator_forcerange"),
        ("effort_scale", ("actuator_forcerange",), "actuator_gainprm"),
    ],
)
def test_a_disabled_term_leaves_the_base_value(
    base: mujoco.MjModel, idx: G1Indices, term: str, untouched: tuple[str, ...], changed: str
) -> None:
    cfg = DomainRandomizationConfig(**{term: None})
    models = clone_models(base, 2)
    ModelRandomizer(base, cfg, idx).apply(models, np.arange(2), np.random.default_rng(5))
    for m in models:
        _assert_same(m, base, untouched)
        assert not np.array_equal(getattr(m, changed), getattr(base, changed))  # the other terms did apply


def test_kd_off_keeps_the_damping_and_the_master_switch_keeps_everything(base: mujoco.MjModel, idx: G1Indices) -> None:
    a = idx.actuator_ids
    models = clone_models(base, 1)
    ModelRandomizer(base, DomainRandomizationConfig(kd_scale=None), idx).apply(models, [0], np.random.default_rng(6))
    np.testing.assert_array_equal(models[0].actuator_biasprm[a, 2], base.actuator_biasprm[a, 2])  # −kd kept
    assert not np.array_equal(models[0].actuator_biasprm[a, 1], base.actuator_biasprm[a, 1])  # −kp scaled
    models = clone_models(base, 1)
    ModelRandomizer(base, DomainRandomizationConfig(enabled=False), idx).apply(models, [0], np.random.default_rng(6))
    _assert_same(models[0], base)


def test_gain_and_effort_scales_show_up_in_the_actuator_force(base: mujoco.MjModel, idx: G1Indices) -> None:
    """Left knee: kp = 99.0984 N·m/rad, kd = 6.3088 N·m·s/rad, effort 139 N·m. With kp ×1.1, kd ×0.8, effort ×0.5:
    - ctrl − q = 0.1 rad, q̇ = 0:   force = 99.0984 · 1.1 · 0.1 = 10.9008 N·m;
    - ctrl − q = 0, q̇ = 1 rad/s:   force = −6.3088 · 0.8 · 1 = −5.0470 N·m;
    - ctrl − q = 1.5 rad, q̇ = 0:   kp·1.1·1.5 = 163.5 N·m > 0.5 · 139 → clipped to 69.5 N·m."""
    cfg = DomainRandomizationConfig(kp_scale=Range(1.1, 1.1), kd_scale=Range(0.8, 0.8), effort_scale=Range(0.5, 0.5))
    models = clone_models(base, 1)
    ModelRandomizer(base, cfg, idx).apply(models, [0], np.random.default_rng(7))
    m, knee = models[0], 3  # canonical index of left_knee_joint
    kp, kd = 99.098427782326, 6.3088018536769574
    d = mujoco.MjData(m)
    q_adr, v_adr, act = idx.qpos_adr[knee], idx.qvel_adr[knee], idx.actuator_ids[knee]
    for offset, qdot, expected in ((0.1, 0.0, kp * 1.1 * 0.1), (0.0, 1.0, -kd * 0.8), (1.5, 0.0, 0.5 * 139.0)):
        d.qpos[:] = base.key_qpos[0]
        d.qvel[:] = 0.0
        d.qpos[q_adr] = 0.3
        d.qvel[v_adr] = qdot
        d.ctrl[:] = base.key_ctrl[0]
        d.ctrl[act] = 0.3 + offset
        mujoco.mj_forward(m, d)
        assert d.actuator_force[act] == pytest.approx(expected, rel=1e-12)
    assert kp * 1.1 * 0.1 == pytest.approx(10.9008, abs=1e-4)


def test_friction_draw_is_the_contact_friction(base: mujoco.MjModel, idx: G1Indices) -> None:
    """Floor and feet default to 1.0, and MuJoCo takes the max of equal-priority geoms: without the priority raise
    a foot drawn at 0.4 would still slide at 1.0. Standing in the default pose (0.1 s to settle onto the floor),
    every contact is foot–floor."""
    models = clone_models(base, 1)
    randomizer = ModelRandomizer(base, DomainRandomizationConfig(friction=Range(0.4, 0.4)), idx)
    randomizer.apply(models, [0], np.random.default_rng(8))
    m = models[0]
    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, FLOOR_GEOM)
    assert m.geom_priority[floor] == 0 and base.geom_friction[floor, 0] == 1.0
    np.testing.assert_array_equal(m.geom_priority[randomizer.friction_geom_ids], 1)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_step(m, d, nstep=20)
    assert d.ncon > 0
    contact_geoms = np.concatenate([d.contact.geom1[: d.ncon], d.contact.geom2[: d.ncon]])
    assert set(contact_geoms) <= {floor, *randomizer.friction_geom_ids.tolist()}
    np.testing.assert_array_equal(d.contact.friction[: d.ncon, 0], 0.4)
    every = ModelRandomizer(base, DomainRandomizationConfig(friction_geoms="all"), idx)
    assert every.friction_geom_ids.size > randomizer.friction_geom_ids.size  # knees, hands, torso... too


def test_randomised_contacts_match_the_floors_but_for_sliding_friction(base: mujoco.MjModel, idx: G1Indices) -> None:
    """The priority raise must change only the sliding friction of a contact. The same pose is evaluated on the
    base model and on a fully randomised one (friction on every colliding geom); every other contact parameter
    (solref, solimp, condim, margin, torsional and rolling friction) must be the same, whatever mixing rule this
    MuJoCo version has (per-geom solmix before 4.1, opt.solmix/opt.fricmix since)."""
    models = clone_models(base, 1)
    cfg = DomainRandomizationConfig(friction=Range(0.35, 0.35), friction_geoms="all")
    ModelRandomizer(base, cfg, idx).apply(models, [0], np.random.default_rng(11))
    poses = []
    for m in (base, models[0]):
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, 0)
        d.qpos[2] -= 0.01  # m: push the feet 1 cm into the floor so contacts exist without stepping
        mujoco.mj_forward(m, d)
        poses.append(d)
    plain, randomised = poses
    assert plain.ncon == randomised.ncon > 0
    n = plain.ncon
    for field in ("solref", "solreffriction", "solimp", "dim", "includemargin", "geom1", "geom2"):
        np.testing.assert_array_equal(
            getattr(randomised.contact, field)[:n], getattr(plain.contact, field)[:n], err_msg=field
        )
    # contact.friction: two tangential (sliding), one torsional, two rolling coefficients
    np.testing.assert_array_equal(randomised.contact.friction[:n, 2:], plain.contact.friction[:n, 2:])
    np.testing.assert_array_equal(randomised.contact.friction[:n, :2], 0.35)
    np.testing.assert_array_equal(plain.contact.friction[:n, :2], 1.0)


def test_friction_refused_where_the_priority_would_change_more_than_friction(
    base: mujoco.MjModel, idx: G1Indices
) -> None:
    floor = mujoco.mj_name2id(base, mujoco.mjtObj.mjOBJ_GEOM, FLOOR_GEOM)
    softer = clone_models(base, 1)[0]
    softer.geom_solref[floor, 0] = 0.05  # s: a softer floor than the feet
    with pytest.raises(ValueError, match="their solref too"):
        ModelRandomizer(softer, DomainRandomizationConfig(), idx)
    ModelRandomizer(softer, DomainRandomizationConfig(friction=None), idx)  # friction off: nothing to refuse


# -- per-env draws and pushes --------------------------------------------------------------------------------------


def test_joint_offsets_and_latency() -> None:
    rng = np.random.default_rng(9)
    cfg = DomainRandomizationConfig()
    offsets = sample_joint_offsets(cfg, 400, 29, rng)
    assert offsets.shape == (400, 29)
    assert -0.01 <= offsets.min() < -0.0099 and 0.0099 < offsets.max() <= 0.01  # rad
    latency = sample_latency(cfg, 400, rng)
    assert latency.dtype == np.int64 and set(np.unique(latency)) == {0, 1}
    assert 150 < np.count_nonzero(latency) < 250  # ~half of 400 are delayed by one step
    assert set(np.unique(sample_latency(DomainRandomizationConfig(action_latency_steps=IntRange(2, 4)), 200, rng))) == {
        2,
        3,
        4,
    }
    off = DomainRandomizationConfig.without_actuator_and_latency()
    np.testing.assert_array_equal(sample_latency(off, 5, rng), 0)
    np.testing.assert_array_equal(sample_joint_offsets(DomainRandomizationConfig.none(), 5, 29, rng), 0.0)


def test_push_schedule() -> None:
    rng = np.random.default_rng(10)
    schedule = PushSchedule(DomainRandomizationConfig(), 4)
    assert schedule.enabled and not schedule.due(np.zeros(4)).any()  # nothing scheduled before reset
    schedule.reset(np.arange(4), rng)
    first = schedule.next_push_s.copy()
    assert ((first >= 1.0) & (first <= 3.0)).all()  # s after the episode start
    t = np.full(4, 0.5)
    t[2] = first[2]
    np.testing.assert_array_equal(schedule.due(t), [False, False, True, False])
    ids, deltas = schedule.pop_due(t, rng)
    np.testing.assert_array_equal(ids, [2])
    assert deltas.shape == (1, 6)
    assert first[2] + 1.0 <= schedule.next_push_s[2] <= first[2] + 3.0  # rescheduled 1–3 s later
    np.testing.assert_array_equal(schedule.next_push_s[[0, 1, 3]], first[[0, 1, 3]])
    assert not schedule.due(t).any()

    many = schedule.sample(2000, rng)
    bounds = np.array([0.5, 0.5, 0.2, 0.52, 0.52, 0.78])  # m/s (world xyz), rad/s (world roll, pitch, yaw)
    assert (np.abs(many) <= bounds).all()
    assert (many.max(axis=0) > 0.98 * bounds).all() and (many.min(axis=0) < -0.98 * bounds).all()

    off = PushSchedule(DomainRandomizationConfig(push=None), 3)
    off.reset(np.arange(3), rng)
    assert not off.enabled and not off.due(np.full(3, 1e9)).any()
    np.testing.assert_array_equal(off.sample(2, rng), 0.0)
    assert not PushSchedule(DomainRandomizationConfig(enabled=False), 3).enabled


def test_push_angular_change_is_rotated_into_the_pelvis_frame() -> None:
    """Pelvis yawed +90° about world z, quaternion (cos 45°, 0, 0, sin 45°). A world roll-rate change (1, 0, 0) rad/s
    is, in the pelvis frame, R^T·(1, 0, 0) = (0, −1, 0); the linear change stays in the world frame."""
    c = math.sqrt(0.5)
    quat = np.array([[c, 0.0, 0.0, c], [1.0, 0.0, 0.0, 0.0]])
    delta = np.array([[0.1, 0.2, 0.3, 1.0, 0.0, 0.0], [0.1, 0.2, 0.3, 1.0, 0.0, 0.0]])
    out = push_qvel_delta(quat, delta)
    np.testing.assert_allclose(out[0], [0.1, 0.2, 0.3, 0.0, -1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(out[1], delta[1], atol=0)  # identity orientation: unchanged

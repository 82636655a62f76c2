"""Domain randomisation of the imitation env: on by default, every term configurable and switchable on its own.

:class:`DomainRandomizationConfig` is the schema (one field per term; a term set to None is off; ``enabled=False``
switches them all off). The defaults follow the BeyondMimic family (BM, mjlab, holosoma; see
``/work/shared/reference/algorithms.md`` §1a), plus the actuator and latency terms that mjlab and holosoma have but
leave disabled: the issue asks to show that they help, so they are on here and
:meth:`DomainRandomizationConfig.without_actuator_and_latency` is the control run.

Who applies what:

- :class:`ModelRandomizer` writes the model terms (friction, body masses, torso COM, kp, kd, effort) into the
  per-env ``MjModel`` of the envs being reset, always from the base model's values;
- :func:`sample_joint_offsets` (encoder bias the env adds to observed joint positions) and :func:`sample_latency`
  (policy steps the env delays actions by) are drawn by the env at reset;
- :class:`PushSchedule` says which envs are due a push and draws the velocity change;
- ``obs_noise`` tells the env to apply the ObsSpec's noise.

Every draw takes an explicit ``np.random.Generator``: the same seed gives the same parameters.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import TYPE_CHECKING, Annotated, Any

import mujoco
import numpy as np

from g1stack.contract.dataclass_io import FINITE, check_fields
from g1stack.contract.errors import SpecError
from g1stack.contract.rotations import quat_apply_inverse
from g1stack.sim.sensors import FOOT_BODIES

if TYPE_CHECKING:
    from g1stack.sim.g1_model import G1Indices

FRICTION_GEOMS = ("feet", "all")
"""Geom sets the friction term can randomise: the foot collision geoms, or every collision geom of the robot."""


# -- ranges ---------------------------------------------------------------------------------------------------------


class _Interval:
    """The check Range and IntRange share: each field by its annotation, then low <= high."""

    low: float
    high: float

    def __post_init__(self) -> None:
        check_fields(self, SpecError)
        if self.low > self.high:
            raise SpecError("low", f"must be <= high, got [{self.low}, {self.high}]")


@dataclass(frozen=True)
class Range(_Interval):
    """A closed interval [low, high] sampled uniformly; ``low == high`` is a constant."""

    low: Annotated[float, FINITE]
    """Lower bound, in the unit of the field holding the range."""
    high: Annotated[float, FINITE]
    """Upper bound, same unit."""

    @classmethod
    def symmetric(cls, half_width: float) -> Range:
        """[−half_width, +half_width]."""
        return cls(-abs(half_width), abs(half_width))

    def sample(self, rng: np.random.Generator, size: int | tuple[int, ...]) -> np.ndarray:
        """Uniform draws in [low, high). Shape: ``size``."""
        return rng.uniform(self.low, self.high, size=size)


@dataclass(frozen=True)
class IntRange(_Interval):
    """A closed integer interval [low, high] sampled uniformly (both ends included)."""

    low: Annotated[int, FINITE]
    """Lower bound (inclusive)."""
    high: Annotated[int, FINITE]
    """Upper bound (inclusive)."""

    def sample(self, rng: np.random.Generator, size: int | tuple[int, ...]) -> np.ndarray:
        """Uniform integer draws in [low, high]. Shape: ``size``, dtype int64."""
        return rng.integers(self.low, self.high + 1, size=size, dtype=np.int64)


Vec3Range = tuple[Range, Range, Range]


def _sym3(x: float, y: float, z: float) -> Vec3Range:
    return (Range.symmetric(x), Range.symmetric(y), Range.symmetric(z))


# -- config ---------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PushConfig:
    """Random pushes: every ``interval_s`` the root velocity CHANGES by a random amount (added, as BM does;
    holosoma replaces it instead). Figures: BM ``tracking_env_cfg.py``."""

    interval_s: Range = field(default_factory=lambda: Range(1.0, 3.0))
    """Time between two pushes of one env, s (redrawn after each push and at reset)."""
    lin_vel: Vec3Range = field(default_factory=lambda: _sym3(0.5, 0.5, 0.2))
    """Change of the root linear velocity along world x, y, z, m/s."""
    ang_vel: Vec3Range = field(default_factory=lambda: _sym3(0.52, 0.52, 0.78))
    """Change of the root angular velocity about world x (roll), y (pitch), z (yaw), rad/s."""

    def __post_init__(self) -> None:
        _check_range("interval_s", self.interval_s)
        if self.interval_s.low <= 0.0:
            raise SpecError("interval_s", f"must be positive seconds, got [{self.interval_s.low}, ...]")
        _check_vec3("lin_vel", self.lin_vel)
        _check_vec3("ang_vel", self.ang_vel)


@dataclass(frozen=True)
class DomainRandomizationConfig:
    """Which domain randomisation terms are on, and their ranges. A term set to None is off."""

    enabled: bool = True
    """Master switch: False turns every term off, whatever the fields below say."""
    friction: Range | None = field(default_factory=lambda: Range(0.3, 1.2))
    """Sliding friction coefficient (dimensionless), ABSOLUTE, one draw per env shared by the geoms of
    ``friction_geoms`` (mjlab: feet only, 0.3–1.2). The randomised geoms also get a higher contact priority than
    every other geom, so MuJoCo uses their friction rather than max(floor 1.0, drawn value)."""
    friction_geoms: str = "feet"
    """``"feet"``: the collision geoms of the two ankle-roll links; ``"all"``: every collision geom of the robot."""
    body_mass_scale: Range | None = field(default_factory=lambda: Range(0.9, 1.1))
    """Multiplier of each robot body's mass (dimensionless, one draw per body); the body's rotational inertia is
    scaled by the same factor (uniform density change, the inertia stays physical)."""
    torso_com_offset: Vec3Range | None = field(default_factory=lambda: _sym3(0.025, 0.05, 0.05))
    """Offset added to ``com_body``'s centre of mass (``body_ipos``) along its body x, y, z, m (BM)."""
    com_body: str = "torso_link"
    """Body whose centre of mass ``torso_com_offset`` moves."""
    kp_scale: Range | None = field(default_factory=lambda: Range(0.9, 1.1))
    """Multiplier of each actuator's stiffness kp (dimensionless, one draw per joint)."""
    kd_scale: Range | None = field(default_factory=lambda: Range(0.9, 1.1))
    """Multiplier of each actuator's damping kd (dimensionless, one draw per joint)."""
    effort_scale: Range | None = field(default_factory=lambda: Range(0.9, 1.1))
    """Multiplier of each actuator's torque limit ±effort (motor strength; dimensionless, one draw per joint)."""
    action_latency_steps: IntRange | None = field(default_factory=lambda: IntRange(0, 1))
    """Delay between the policy's action and its use, in policy steps (ms = steps·1000/control_hz); one draw per
    env at reset."""
    joint_offset: Range | None = field(default_factory=lambda: Range.symmetric(0.01))
    """Encoder bias added to the observed joint positions, rad (one draw per joint per env, at reset)."""
    obs_noise: bool = True
    """Apply the additive uniform noise the policy's ObsSpec declares."""
    push: PushConfig | None = field(default_factory=PushConfig)
    """Random root velocity changes (see :class:`PushConfig`)."""

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise SpecError("enabled", f"must be a bool, got {self.enabled!r}")
        if not isinstance(self.obs_noise, bool):
            raise SpecError("obs_noise", f"must be a bool, got {self.obs_noise!r}")
        if self.friction_geoms not in FRICTION_GEOMS:
            raise SpecError(
                "friction_geoms", f"must be one of {', '.join(FRICTION_GEOMS)}, got {self.friction_geoms!r}"
            )
        if not isinstance(self.com_body, str) or not self.com_body:
            raise SpecError("com_body", f"must be a body name, got {self.com_body!r}")
        if self.friction is not None:
            _check_range("friction", self.friction)
            if self.friction.low < 0.0:
                raise SpecError("friction", f"must be >= 0, got low {self.friction.low}")
        for name in ("body_mass_scale", "kp_scale", "kd_scale", "effort_scale"):
            value = getattr(self, name)
            if value is not None:
                _check_range(name, value)
                if value.low <= 0.0:
                    raise SpecError(name, f"scales must be positive, got low {value.low}")
        if self.torso_com_offset is not None:
            _check_vec3("torso_com_offset", self.torso_com_offset)
        if self.joint_offset is not None:
            _check_range("joint_offset", self.joint_offset)
        if self.action_latency_steps is not None:
            if not isinstance(self.action_latency_steps, IntRange):
                raise SpecError("action_latency_steps", f"must be an IntRange, got {self.action_latency_steps!r}")
            if self.action_latency_steps.low < 0:
                raise SpecError("action_latency_steps", "cannot be negative (an action cannot act before it exists)")
        if self.push is not None and not isinstance(self.push, PushConfig):
            raise SpecError("push", f"must be a PushConfig or None, got {self.push!r}")

    # -- presets ------------------------------------------------------------------------------------------------

    @classmethod
    def default(cls) -> DomainRandomizationConfig:
        """Every term on, at the default ranges."""
        return cls()

    @classmethod
    def none(cls) -> DomainRandomizationConfig:
        """Every term off (and the master switch off): the nominal robot, no noise, no pushes."""
        return cls(
            enabled=False,
            friction=None,
            body_mass_scale=None,
            torso_com_offset=None,
            kp_scale=None,
            kd_scale=None,
            effort_scale=None,
            action_latency_steps=None,
            joint_offset=None,
            obs_noise=False,
            push=None,
        )

    @classmethod
    def without_actuator_and_latency(cls) -> DomainRandomizationConfig:
        """The default terms minus kp, kd, effort and action latency: the BM/mjlab set, the control run of the
        actuator + latency ablation."""
        return cls(kp_scale=None, kd_scale=None, effort_scale=None, action_latency_steps=None)

    # -- queries and (de)serialisation ----------------------------------------------------------------------------

    def is_active(self, term: str) -> bool:
        """True when ``term`` (a field name) is on: the master switch is on and the field is not None/False."""
        if term not in _TERMS:
            raise ValueError(f"unknown randomisation term {term!r}; terms: {', '.join(_TERMS)}")
        value = getattr(self, term)
        return self.enabled and value is not None and value is not False

    def active_terms(self) -> tuple[str, ...]:
        """The names of the terms that are on, in field order."""
        return tuple(t for t in _TERMS if self.is_active(t))

    def as_dict(self) -> dict[str, Any]:
        """JSON/YAML-ready copy: ranges as ``[low, high]`` lists, vectors of ranges as lists of them."""
        return _to_plain(asdict(self))

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> DomainRandomizationConfig:
        """Inverse of :meth:`as_dict`; missing keys keep their defaults, unknown keys raise SpecError.

        Ranges may be written ``[low, high]`` or ``{"low": .., "high": ..}``; ``null`` switches a term off.
        """
        if not isinstance(values, dict):
            raise SpecError("", f"domain randomisation config must be a mapping, got {type(values).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise SpecError(unknown[0], f"unknown domain randomisation field; known: {', '.join(sorted(known))}")
        kwargs: dict[str, Any] = {}
        for key, value in values.items():
            if key in ("friction", "body_mass_scale", "kp_scale", "kd_scale", "effort_scale", "joint_offset"):
                kwargs[key] = None if value is None else _range_from(key, value, Range)
            elif key == "action_latency_steps":
                kwargs[key] = None if value is None else _range_from(key, value, IntRange)
            elif key == "torso_com_offset":
                kwargs[key] = None if value is None else _vec3_from(key, value)
            elif key == "push":
                kwargs[key] = None if value is None else _push_from(value)
            else:
                kwargs[key] = value
        return cls(**kwargs)


_SETTINGS = ("enabled", "friction_geoms", "com_body")
"""The fields of DomainRandomizationConfig that are not terms: the master switch and the geom/body choices."""
_TERMS = tuple(f.name for f in fields(DomainRandomizationConfig) if f.name not in _SETTINGS)
"""The switchable terms of DomainRandomizationConfig: its other fields, in field order."""


def _check_range(name: str, value: object) -> None:
    if not isinstance(value, Range):
        raise SpecError(name, f"must be a Range(low, high), got {value!r}")


def _check_vec3(name: str, value: object) -> None:
    if not (isinstance(value, tuple) and len(value) == 3 and all(isinstance(r, Range) for r in value)):
        raise SpecError(name, f"must be a tuple of three Ranges (x, y, z), got {value!r}")


def _to_plain(value: Any) -> Any:
    if isinstance(value, dict):
        if set(value) == {"low", "high"}:
            return [value["low"], value["high"]]
        return {k: _to_plain(v) for k, v in value.items()}
    if isinstance(value, (tuple, list)):
        return [_to_plain(v) for v in value]
    return value


def _range_from(name: str, value: Any, kind: type[Range] | type[IntRange]) -> Range | IntRange:
    try:
        if isinstance(value, dict):
            return kind(**value)
        low, high = value
        return kind(low, high)
    except SpecError as exc:
        raise exc.under(name) from None
    except (TypeError, ValueError):
        raise SpecError(name, f"must be [low, high], got {value!r}") from None


def _vec3_from(name: str, value: Any) -> Vec3Range:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise SpecError(name, f"must be three [low, high] ranges (x, y, z), got {value!r}")
    x, y, z = (_range_from(f"{name}[{i}]", v, Range) for i, v in enumerate(value))
    return (x, y, z)  # type: ignore[return-value]


def _push_from(value: Any) -> PushConfig:
    if not isinstance(value, dict):
        raise SpecError("push", f"must be a mapping or null, got {value!r}")
    unknown = sorted(set(value) - {"interval_s", "lin_vel", "ang_vel"})
    if unknown:
        raise SpecError(f"push.{unknown[0]}", "unknown field; known: ang_vel, interval_s, lin_vel")
    kwargs: dict[str, Any] = {}
    if "interval_s" in value:
        kwargs["interval_s"] = _range_from("push.interval_s", value["interval_s"], Range)
    for key in ("lin_vel", "ang_vel"):
        if key in value:
            kwargs[key] = _vec3_from(f"push.{key}", value[key])
    try:
        return PushConfig(**kwargs)
    except SpecError as exc:
        raise exc.under("push") from None


DR_PRESETS = {
    "default": DomainRandomizationConfig.default,
    "none": DomainRandomizationConfig.none,
    "no_actuator_latency": DomainRandomizationConfig.without_actuator_and_latency,
}
"""Named presets (for the CLI and run configs): name → factory."""


def dr_preset(name: str) -> DomainRandomizationConfig:
    """The preset ``name`` of :data:`DR_PRESETS`; ValueError listing the names when unknown."""
    factory = DR_PRESETS.get(name)
    if factory is None:
        raise ValueError(f"unknown domain randomisation preset {name!r}; presets: {', '.join(DR_PRESETS)}")
    return factory()


# -- model terms ----------------------------------------------------------------------------------------------------


class ModelRandomizer:
    """Writes the model terms of a :class:`DomainRandomizationConfig` into per-env MjModels.

    Every :meth:`apply` redraws the given envs' parameters and writes ``base value × scale`` (or ``base + offset``,
    or the absolute friction) from the values of ``base_model`` captured here, so resets never compound. Fields
    of disabled terms are never written. After a mass or COM change, ``mj_setConst`` recomputes the model's
    derived constants (subtree masses, inverse weights), as compiling with the new values would.

    The drawn values are kept in :attr:`params` for logging and tests (rows of envs never applied hold the
    neutral value: scale 1, offset 0, the base friction):

    - ``"friction"`` (num_envs,): sliding friction of the randomised geoms;
    - ``"body_mass_scale"`` (num_envs, len(body_ids)), bodies in :attr:`body_ids` order;
    - ``"torso_com_offset"`` (num_envs, 3), m;
    - ``"kp_scale"``, ``"kd_scale"``, ``"effort_scale"`` (num_envs, num_joints), canonical joint order.

    Attributes: ``friction_geom_ids`` (geoms the friction term sets), ``body_ids`` (bodies the mass term scales:
    all but the world), ``com_body_id``, ``actuator_ids`` (canonical joint order).

    Args:
        base_model: the nominal model (read once, never modified).
        cfg: the randomisation config.
        indices: the G1's actuator addresses (``G1Indices.from_model(base_model)``).
        num_envs: number of envs (rows of :attr:`params`); default: ``len(models)`` at the first :meth:`apply`.
    """

    def __init__(
        self,
        base_model: mujoco.MjModel,
        cfg: DomainRandomizationConfig,
        indices: G1Indices,
        num_envs: int | None = None,
    ) -> None:
        if num_envs is not None and num_envs < 1:
            raise ValueError(f"num_envs must be at least 1, got {num_envs}")
        self.cfg = cfg
        self.num_envs = num_envs
        self._nbody, self._ngeom, self._nu = base_model.nbody, base_model.ngeom, base_model.nu
        self.actuator_ids = np.asarray(indices.actuator_ids, dtype=np.intp)

        collides = (base_model.geom_contype != 0) | (base_model.geom_conaffinity != 0)
        robot_geoms = np.flatnonzero(collides & (base_model.geom_bodyid != 0))
        if cfg.friction_geoms == "feet":
            foot_ids = [_body_id(base_model, name) for name in FOOT_BODIES.values()]
            self.friction_geom_ids = robot_geoms[np.isin(base_model.geom_bodyid[robot_geoms], foot_ids)]
        else:
            self.friction_geom_ids = robot_geoms
        if cfg.is_active("friction") and self.friction_geom_ids.size == 0:
            raise ValueError(f"friction randomisation ({cfg.friction_geoms!r}) found no collision geoms to randomise")
        others = np.setdiff1d(np.arange(base_model.ngeom), self.friction_geom_ids)
        # MuJoCo mixes the friction of two equal-priority geoms as the max: with the floor at 1.0, a foot drawn at
        # 0.3 would still slide at 1.0. A higher priority makes the contact use the randomised geom's friction
        # (and its solref/solimp/condim, which equal the floor's in the G1 model: see _check_priority_is_friction_only).
        self._friction_priority = int(base_model.geom_priority[others].max(initial=0)) + 1
        if cfg.is_active("friction"):
            _check_priority_is_friction_only(base_model, self.friction_geom_ids, others)

        self.body_ids = np.arange(1, base_model.nbody)  # every body but the world
        # Looked up only when the COM term is on, so a model without that body can run with the term off.
        self.com_body_id = _body_id(base_model, cfg.com_body) if cfg.is_active("torso_com_offset") else -1

        # Base values, copied once: every apply starts from these.
        self._base_friction = base_model.geom_friction[self.friction_geom_ids, 0].copy()
        self._base_mass = base_model.body_mass[self.body_ids].copy()
        self._base_inertia = base_model.body_inertia[self.body_ids].copy()
        self._base_ipos = base_model.body_ipos[self.com_body_id].copy() if self.com_body_id >= 0 else np.zeros(3)
        self._base_kp = base_model.actuator_gainprm[self.actuator_ids, 0].copy()
        self._base_bias_kp = base_model.actuator_biasprm[self.actuator_ids, 1].copy()  # = −kp
        self._base_bias_kd = base_model.actuator_biasprm[self.actuator_ids, 2].copy()  # = −kd
        self._base_forcerange = base_model.actuator_forcerange[self.actuator_ids].copy()
        self._scratch = mujoco.MjData(base_model)  # mj_setConst needs a data
        names = ("geom_friction", "geom_priority", "body_mass", "body_inertia", "body_ipos", "actuator_gainprm",
                 "actuator_biasprm", "actuator_forcerange")  # fmt: skip
        self._base_fields = {name: getattr(base_model, name).copy() for name in names}
        """The whole base fields the terms write into: every write starts from these."""

        self.params: dict[str, np.ndarray] = {}
        if num_envs is not None:
            self._allocate(num_envs)

    def _allocate(self, n: int) -> None:
        nj = self.actuator_ids.size
        base_f = float(self._base_friction[0]) if self._base_friction.size else 0.0
        self.num_envs = n
        self.params = {
            "friction": np.full(n, base_f),
            "body_mass_scale": np.ones((n, self.body_ids.size)),
            "torso_com_offset": np.zeros((n, 3)),
            "kp_scale": np.ones((n, nj)),
            "kd_scale": np.ones((n, nj)),
            "effort_scale": np.ones((n, nj)),
        }

    def apply(self, models: list[mujoco.MjModel], env_ids: np.ndarray, rng: np.random.Generator) -> None:
        """Redraw the model terms of envs ``env_ids`` (shape (n,)) and write them into ``models[i]`` (the
        per-model path; :meth:`apply_to` writes through a physics backend)."""
        from g1stack.train.env.physics import write_model_fields

        if self.num_envs is None:
            self._allocate(len(models))
        if len(models) != self.num_envs:
            raise ValueError(f"expected {self.num_envs} models (one per env), got {len(models)}")
        ids = self.draw(env_ids, rng)
        for i in ids:
            m = models[i]
            if (m.nbody, m.ngeom, m.nu) != (self._nbody, self._ngeom, self._nu):
                raise ValueError(f"models[{i}] is not a copy of the base model (nbody, ngeom or nu differ)")
        write_model_fields(models, ids, self.fields(ids), self._scratch)

    def apply_to(self, physics: Any, env_ids: np.ndarray, rng: np.random.Generator) -> None:
        """Redraw the model terms of envs ``env_ids`` (shape (n,)) and hand them to ``physics.set_model_fields``
        (a :class:`~g1stack.train.env.physics.BatchedPhysics`): the batch backend writes them into its expanded
        fields at once, the others into their per-env models."""
        if self.num_envs is None:
            self._allocate(physics.num_envs)
        if physics.num_envs != self.num_envs:
            raise ValueError(f"expected a physics of {self.num_envs} envs, got {physics.num_envs}")
        ids = self.draw(env_ids, rng)
        physics.set_model_fields(ids, self.fields(ids))

    def draw(self, env_ids: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Redraw the parameters of envs ``env_ids`` into :attr:`params`, vectorised over envs, bodies and joints;
        returns the ids as a (n,) intp array."""
        if self.num_envs is None:
            raise ValueError("num_envs is unknown until the first apply: pass num_envs to the constructor")
        ids = np.asarray(env_ids, dtype=np.intp).reshape(-1)
        if ids.size and (ids.min() < 0 or ids.max() >= self.num_envs):
            raise ValueError(f"env_ids must lie in [0, {self.num_envs}), got min {ids.min()} max {ids.max()}")
        n, cfg, p = ids.size, self.cfg, self.params
        # Draw in a fixed term order: the same config, env ids and seed give the same parameters.
        if cfg.is_active("friction"):
            assert cfg.friction is not None
            p["friction"][ids] = cfg.friction.sample(rng, n)
        if cfg.is_active("body_mass_scale"):
            assert cfg.body_mass_scale is not None
            p["body_mass_scale"][ids] = cfg.body_mass_scale.sample(rng, (n, self.body_ids.size))
        if cfg.is_active("torso_com_offset"):
            assert cfg.torso_com_offset is not None
            p["torso_com_offset"][ids] = np.stack([r.sample(rng, n) for r in cfg.torso_com_offset], axis=-1)
        for term in ("kp_scale", "kd_scale", "effort_scale"):
            if cfg.is_active(term):
                p[term][ids] = getattr(cfg, term).sample(rng, (n, self.actuator_ids.size))
        return ids

    def fields(self, env_ids: np.ndarray) -> dict[str, np.ndarray]:
        """The whole model fields the active terms set, for envs ``env_ids`` (shape (n,)), from the base values and
        :attr:`params`: ``{name: (n, *MjModel.<name>.shape)}`` (what ``set_model_fields`` takes). Vectorised; the
        fields of disabled terms are absent, so they are never written."""
        ids = np.asarray(env_ids, dtype=np.intp).reshape(-1)
        n, cfg, p, b = ids.size, self.cfg, self.params, self._base_fields
        out: dict[str, np.ndarray] = {}

        def rows(name: str) -> np.ndarray:
            if name not in out:
                out[name] = np.repeat(b[name][None], n, axis=0)
            return out[name]

        a = self.actuator_ids
        if cfg.is_active("friction"):
            rows("geom_friction")[:, self.friction_geom_ids, 0] = p["friction"][ids, None]
            rows("geom_priority")[:, self.friction_geom_ids] = self._friction_priority
        if cfg.is_active("body_mass_scale"):
            scale = p["body_mass_scale"][ids]
            rows("body_mass")[:, self.body_ids] = self._base_mass * scale
            rows("body_inertia")[:, self.body_ids] = self._base_inertia * scale[:, :, None]
        if cfg.is_active("torso_com_offset"):
            rows("body_ipos")[:, self.com_body_id] = self._base_ipos + p["torso_com_offset"][ids]
        if cfg.is_active("kp_scale"):
            kp = p["kp_scale"][ids]
            rows("actuator_gainprm")[:, a, 0] = self._base_kp * kp  # force = kp·ctrl − kp·q − kd·q̇
            rows("actuator_biasprm")[:, a, 1] = self._base_bias_kp * kp
        if cfg.is_active("kd_scale"):
            rows("actuator_biasprm")[:, a, 2] = self._base_bias_kd * p["kd_scale"][ids]
        if cfg.is_active("effort_scale"):
            rows("actuator_forcerange")[:, a] = self._base_forcerange * p["effort_scale"][ids][:, :, None]
        return out


def _body_id(model: mujoco.MjModel, name: str) -> int:
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
    if bid < 0:
        raise ValueError(f"the model has no body named {name!r} (domain randomisation needs it)")
    return int(bid)


# Per-geom contact parameters a priority decides between. MuJoCo < 4.1 also has a per-geom ``geom_solmix`` (the
# weight of an equal-priority mix); 4.1 replaced it with the global ``opt.solmix``/``opt.fricmix``, which no priority
# changes, so only the per-geom arrays the model actually has are compared.
_PRIORITY_DECIDED_GEOM_PARAMETERS = (
    "geom_solref",
    "geom_solimp",
    "geom_condim",
    "geom_solmix",
    "geom_margin",
    "geom_gap",
)


def _check_priority_is_friction_only(model: mujoco.MjModel, randomised: np.ndarray, others: np.ndarray) -> None:
    """Raising the priority of the randomised geoms must change only which friction a contact uses: their
    contact parameters must equal those of every other colliding geom."""
    collides = (model.geom_contype[others] != 0) | (model.geom_conaffinity[others] != 0)
    others = others[collides]
    for name in _PRIORITY_DECIDED_GEOM_PARAMETERS:
        if not hasattr(model, name):
            continue
        values = getattr(model, name)
        reference = values[randomised[0]]
        if not (np.all(values[randomised] == reference) and np.all(values[others] == reference)):
            raise ValueError(
                f"friction randomisation raises the priority of the randomised geoms, which makes contacts use "
                f"their {name.removeprefix('geom_')} too, and those differ between geoms in this model; give the "
                "randomised geoms the same contact parameters as the floor, or switch friction off"
            )


# -- per-env draws the env applies itself ---------------------------------------------------------------------------


def sample_joint_offsets(
    cfg: DomainRandomizationConfig, n: int, num_joints: int, rng: np.random.Generator
) -> np.ndarray:
    """Encoder bias per joint, rad, which the env adds to the observed joint positions (zeros when off).

    Shape: (n, num_joints).
    """
    if not cfg.is_active("joint_offset"):
        return np.zeros((n, num_joints))
    assert cfg.joint_offset is not None
    return cfg.joint_offset.sample(rng, (n, num_joints))


def sample_latency(cfg: DomainRandomizationConfig, n: int, rng: np.random.Generator) -> np.ndarray:
    """Action delay per env, in policy steps (zeros when off). Shape: (n,), dtype int64."""
    if not cfg.is_active("action_latency_steps"):
        return np.zeros(n, dtype=np.int64)
    assert cfg.action_latency_steps is not None
    return cfg.action_latency_steps.sample(rng, n)


class PushSchedule:
    """When each env is next pushed, and how hard.

    The env calls :meth:`reset` for the envs it resets (their episode clock restarts at 0), then every policy step
    :meth:`pop_due` with each env's episode time: it returns the envs due a push and their velocity changes, and
    schedules their next push ``interval_s`` later. When pushes are off, no env is ever due.

    Args:
        cfg: the randomisation config (its ``push`` term, subject to the master switch).
        num_envs: number of envs.
    """

    def __init__(self, cfg: DomainRandomizationConfig, num_envs: int) -> None:
        self.push = cfg.push if cfg.is_active("push") else None
        self.num_envs = num_envs
        self.next_push_s = np.full(num_envs, np.inf)
        """Episode time of each env's next push, s (inf: never). Shape: (num_envs,)."""
        if self.push is not None:
            self._lin_low = np.array([r.low for r in self.push.lin_vel])
            self._lin_high = np.array([r.high for r in self.push.lin_vel])
            self._ang_low = np.array([r.low for r in self.push.ang_vel])
            self._ang_high = np.array([r.high for r in self.push.ang_vel])

    @property
    def enabled(self) -> bool:
        return self.push is not None

    def reset(self, env_ids: np.ndarray, rng: np.random.Generator) -> None:
        """Schedule the first push of the envs ``env_ids`` (episode time restarts at 0 s)."""
        self.rearm(env_ids, np.zeros(np.asarray(env_ids).size), rng)

    def rearm(self, env_ids: np.ndarray, env_time_s: np.ndarray, rng: np.random.Generator) -> None:
        """Schedule the next push of ``env_ids`` at ``env_time_s`` (shape (n,), s) + a fresh interval."""
        if self.push is None:
            return
        ids = np.asarray(env_ids, dtype=np.intp)
        self.next_push_s[ids] = np.asarray(env_time_s, dtype=np.float64) + self.push.interval_s.sample(rng, ids.size)

    def due(self, env_time_s: np.ndarray) -> np.ndarray:
        """Which envs are due a push at episode time ``env_time_s`` (shape (num_envs,), s). Shape: (num_envs,),
        bool. A pure query: it does not reschedule, so call :meth:`rearm` for the envs you push (or use
        :meth:`pop_due`, which does all three steps), else they stay due every step."""
        return np.asarray(env_time_s) >= self.next_push_s

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Velocity changes: world linear xyz (m/s) then world angular xyz (rad/s). Shape: (n, 6)."""
        if self.push is None:
            return np.zeros((n, 6))
        lin = rng.uniform(self._lin_low, self._lin_high, size=(n, 3))
        ang = rng.uniform(self._ang_low, self._ang_high, size=(n, 3))
        return np.concatenate([lin, ang], axis=1)

    def pop_due(self, env_time_s: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """The envs due a push (shape (n,)), their velocity changes (n, 6) (see :meth:`sample`); reschedules them."""
        env_time_s = np.asarray(env_time_s, dtype=np.float64)
        ids = np.flatnonzero(self.due(env_time_s))
        deltas = self.sample(ids.size, rng)
        self.rearm(ids, env_time_s[ids], rng)
        return ids, deltas


def push_qvel_delta(root_quat_wxyz: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """A push's velocity change in MuJoCo free-joint coordinates: add the result to ``qvel[:, root_qvel_adr:+6]``.

    MuJoCo's free joint keeps the linear velocity in the world frame but the angular velocity in the BODY frame,
    so the world angular change is rotated into the pelvis frame.

    Args:
        root_quat_wxyz: pelvis orientation (qpos of the free joint, w x y z). Shape: (n, 4).
        delta: world linear (m/s) and angular (rad/s) change, from :meth:`PushSchedule.sample`. Shape: (n, 6).

    Returns:
        Shape: (n, 6): linear world m/s, angular body-frame rad/s.
    """
    out = np.empty_like(delta, dtype=np.float64)
    out[:, :3] = delta[:, :3]
    quat_apply_inverse(root_quat_wxyz, delta[:, 3:], out=out[:, 3:])
    return out

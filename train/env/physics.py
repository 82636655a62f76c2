"""The seam between the imitation env and the physics engine: batched stepping of N independent MuJoCo worlds.

The env never calls ``mj_step`` itself. It holds a :class:`BatchedPhysics` and talks to it in batches:
``get_qpos()``, ``get_qvel()``, ``sensordata``, ``set_state(env_ids, qpos, qvel)`` and ``step(ctrl, nstep)``.
A GPU backend (mujoco-warp) can replace the CPU ones without touching rewards, observations or resets.

Backends (see :data:`PHYSICS_BACKENDS` and :func:`make_physics`):

- ``"rollout"`` — :class:`RolloutPhysics`: ``mujoco.rollout.Rollout``, a persistent C++ thread pool with one
  ``MjData`` per thread; the fast CPU backend.
- ``"serial"`` — :class:`SerialPhysics`: one ``MjData``, ``mj_step`` in a Python loop; the readable reference the
  tests compare the rollout backend against, bit for bit.
- ``"batch"`` — :class:`~g1stack.train.env.physics_batch.BatchPhysics`: ``mujoco.batch.Batch`` with one persistent
  ``MjData`` per env (warm starts kept), no sensors on substeps, expanded model fields instead of a model per env;
  the fastest CPU backend (see its module for how it differs).

The docstring below describes the two reference backends, rollout and serial.

State. Each env's state is MuJoCo's ``mjSTATE_FULLPHYSICS`` vector (time, qpos, qvel, act, history, plugin and
plastic state), kept in one ``(num_envs, nstate)`` array; qpos and qvel are column views of it. Every step starts
from that array with a zero solver warm start (``qacc_warmstart``), so an env's trajectory depends only on its
state, its model and its ctrl — never on which thread or which ``MjData`` stepped it before. Zeroing the warm
start costs the Newton solver an iteration or two on the first substep of each policy step; that is the price of
determinism (``mjSTATE_FULLPHYSICS`` does not include the warm start, and rollout returns no other state).

One model per env. ``models[i]`` belongs to env i alone (domain randomisation writes masses, gains and friction
into it), so the same ``MjModel`` object may not appear twice. Build them with :func:`clone_models`; for many envs
build the base model with :func:`physics_only_model` first: the official G1 with its visual meshes and textures is
~76 MB per copy, the physics-only model ~0.1 MB, with identical dynamics.
"""

from __future__ import annotations

import copy
import importlib
import math
import os
import time
from typing import Protocol, Self, runtime_checkable

import mujoco
import numpy as np

FULLPHYSICS = int(mujoco.mjtState.mjSTATE_FULLPHYSICS.value)
"""The state spec every backend stores and restores (time, qpos, qvel, act, history, plugin, plastic)."""
_CTRL_SPEC = int(mujoco.mjtState.mjSTATE_CTRL.value)

PHYSICS_BACKENDS: dict[str, str] = {
    "rollout": f"{__name__}:RolloutPhysics",
    "serial": f"{__name__}:SerialPhysics",
    "batch": "g1stack.train.env.physics_batch:BatchPhysics",
}
"""Backend name → ``"module:Class"``, imported only when asked for. A GPU backend goes here as
``"warp": "g1stack.train.env.physics_warp:WarpPhysics"`` (its module imports mujoco_warp; this one never does)."""


# -- the protocol --------------------------------------------------------------------------------------------------


@runtime_checkable
class BatchedPhysics(Protocol):
    """N independent MuJoCo worlds stepped together. Every array is float64 and batch-first."""

    num_envs: int

    def get_qpos(self) -> np.ndarray:
        """Current generalised positions (free joint: m and quaternion wxyz; hinges: rad). Shape: (num_envs, nq)."""
        ...

    def get_qvel(self) -> np.ndarray:
        """Current generalised velocities (free joint: linear m/s in the world frame, angular rad/s in the body
        frame; hinges: rad/s). Shape: (num_envs, nv)."""
        ...

    @property
    def sensordata(self) -> np.ndarray:
        """Sensor values, in the models' ``sensordata`` layout. Shape: (num_envs, nsensordata).

        The batch backend fills the tracking sensors from bound fields of the CURRENT state (its module says
        how). The rollout and serial backends: after :meth:`step`, the values MuJoCo computed during the LAST
        substep. ``mj_step`` evaluates the sensors
        inside its forward pass, before integrating, so they describe the state one substep (one ``timestep``)
        before the current ``get_qpos()``/``get_qvel()``. After :meth:`set_state`, the rows of the envs just set
        describe the state just set (computed with ``mj_forward``).
        """
        ...

    def set_state(
        self, env_ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray | None = None
    ) -> None:
        """Overwrite the state of the envs ``env_ids`` (shape (n,), unique); every other env is left untouched.

        ``qpos`` shape (n, nq), ``qvel`` shape (n, nv). The rest of the full-physics state (time, actuator
        activations, history, plugin state) is zeroed. ``ctrl`` (n, nu), default: each env's last stepped ctrl
        (zeros before the first step), is only used to evaluate the sensors of the new state.
        """
        ...

    def step(self, ctrl: np.ndarray, nstep: int) -> None:
        """Advance every env by ``nstep`` physics steps, holding ``ctrl`` (shape (num_envs, nu): position targets,
        rad) constant. MuJoCo clamps ctrl into each actuator's ctrlrange."""
        ...

    def set_model_fields(self, env_ids: np.ndarray, fields: dict[str, np.ndarray]) -> None:
        """Give the envs ``env_ids`` (shape (n,)) new model values (domain randomisation): ``fields[name]`` is
        the whole field per env, shape ``(n, *MjModel.<name>.shape)``. Derived constants (``mj_setConst``) follow
        when a field it reads changed."""
        ...

    def get_model(self, env: int) -> mujoco.MjModel:
        """Env ``env``'s model as it is now (its randomised values): the model itself or a copy."""
        ...

    def close(self) -> None:
        """Release threads and buffers; the object cannot step afterwards."""
        ...


# -- building the per-env models ------------------------------------------------------------------------------------


def physics_only_model(spec: mujoco.MjSpec) -> mujoco.MjModel:
    """Compile ``spec`` without what only rendering needs: non-colliding geoms, meshes and textures.

    Deletes them from ``spec`` in place (pass a spec you own, e.g. a fresh ``build_g1_spec()``), compiles it and
    checks that every body's mass, inertia and centre of mass are bit-identical to the full model's, so the
    dynamics are unchanged (true for the official G1: every body has an explicit ``<inertial>``).

    Raises:
        ValueError: deleting the visual geoms changed a body's inertial properties.
    """
    reference = spec.compile()
    for geom in list(spec.geoms):
        if geom.contype == 0 and geom.conaffinity == 0:
            spec.delete(geom)
    for mesh in list(spec.meshes):
        spec.delete(mesh)
    for texture in list(spec.textures):
        spec.delete(texture)
    for material in spec.materials:
        material.textures = [""] * len(material.textures)
    model = spec.compile()
    for name in ("body_mass", "body_inertia", "body_ipos", "body_iquat"):
        if not np.array_equal(getattr(model, name), getattr(reference, name)):
            raise ValueError(
                f"removing the visual geoms changed {name}: some body takes its inertia from its geoms; give every "
                "body an explicit <inertial> or build the env models from the full spec"
            )
    return model


def clone_models(base: mujoco.MjModel, num_envs: int) -> list[mujoco.MjModel]:
    """``num_envs`` independent deep copies of ``base`` (one per env; randomise them, never ``base``)."""
    if num_envs < 1:
        raise ValueError(f"num_envs must be at least 1, got {num_envs}")
    return [copy.copy(base) for _ in range(num_envs)]


# -- shared state handling ------------------------------------------------------------------------------------------


def _state_offset(model: mujoco.MjModel, component: mujoco.mjtState) -> int:
    """Offset of ``component`` in the FULLPHYSICS vector: the size of the FULLPHYSICS components before it
    (mj_getState writes components in the order of their bits)."""
    bit = int(component.value)
    return mujoco.mj_stateSize(model, FULLPHYSICS & (bit - 1))


def _signature(model: mujoco.MjModel) -> tuple[int, ...]:
    return (
        model.nq,
        model.nv,
        model.nu,
        model.na,
        model.nsensordata,
        mujoco.mj_stateSize(model, FULLPHYSICS),
        model.nbody,
        model.ngeom,
    )


def _check_env_ids(env_ids: np.ndarray, num_envs: int) -> np.ndarray:
    """``env_ids`` as a 1-D intp array of unique indices in [0, num_envs); ValueError otherwise."""
    ids = np.asarray(env_ids)
    if ids.ndim != 1 or not (ids.size == 0 or np.issubdtype(ids.dtype, np.integer)):
        raise ValueError(f"env_ids must be a 1-D array of integer env indices, got shape {ids.shape} {ids.dtype}")
    ids = ids.astype(np.intp, copy=False)
    if ids.size and (ids.min() < 0 or ids.max() >= num_envs):
        raise ValueError(f"env_ids must lie in [0, {num_envs}), got min {ids.min()} max {ids.max()}")
    if np.unique(ids).size != ids.size:
        raise ValueError("env_ids must not repeat an env (which row would win is ambiguous)")
    return ids


def _check_array(name: str, value: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` as a finite float64 array of ``shape``; ValueError otherwise."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} holds NaN or inf values")
    return arr


_SETCONST_INPUTS = frozenset(mujoco.MjModel._setconst_inputs)
"""Model fields mj_setConst reads: after writing one, the derived constants must be recomputed."""


def write_model_fields(
    models: list[mujoco.MjModel], env_ids: np.ndarray, fields: dict[str, np.ndarray], scratch: mujoco.MjData
) -> None:
    """The per-model form of :meth:`BatchedPhysics.set_model_fields`: ``models[env_ids[k]].<name>[...] =
    fields[name][k]``, then ``mj_setConst`` (on ``scratch``, a data of the same model) where a field it reads changed.
    Loops over the envs (resets only)."""
    setconst = bool(_SETCONST_INPUTS.intersection(fields))
    for k, i in enumerate(np.asarray(env_ids, dtype=np.intp)):
        m = models[i]
        for name, values in fields.items():
            getattr(m, name)[...] = values[k]
        if setconst:
            mujoco.mj_setConst(m, scratch)


class _PhysicsViews:
    """What every backend's reading side shares: read-only qpos/qvel views of its own arrays and a sensor array
    behind a read-only view (all written only through ``set_state`` and ``step``, which keep the sensors current),
    the closed check and the context-manager protocol. Subclasses set ``num_envs``, ``nsensordata`` and ``_closed``
    and implement ``close``."""

    num_envs: int
    nsensordata: int
    _closed: bool

    def _make_views(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """The read-only views of ``qpos`` (num_envs, nq) and ``qvel`` (num_envs, nv), and the zeroed
        ``_sensordata`` (num_envs, nsensordata) with its read-only view."""
        self._qpos_ro, self._qvel_ro = qpos.view(), qvel.view()
        self._qpos_ro.flags.writeable = False
        self._qvel_ro.flags.writeable = False
        self._sensordata = np.zeros((self.num_envs, self.nsensordata))
        self._sensordata_ro = self._sensordata.view()
        self._sensordata_ro.flags.writeable = False

    def get_qpos(self) -> np.ndarray:
        """Read-only view of the current qpos. Shape: (num_envs, nq)."""
        return self._qpos_ro

    def get_qvel(self) -> np.ndarray:
        """Read-only view of the current qvel. Shape: (num_envs, nv)."""
        return self._qvel_ro

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError(f"{type(self).__name__} is closed; make a new one")


class _StatePhysics(_PhysicsViews):
    """What both CPU backends share: the (N, nstate) state array, its qpos/qvel views, sensors and set_state.

    Subclasses implement :meth:`_advance`, which steps every env from ``self._state`` and writes the new state
    into ``self._state`` and the last substep's sensors into ``self._sensordata``.
    """

    def __init__(self, models: list[mujoco.MjModel]) -> None:
        models = list(models)
        if not models or not all(isinstance(m, mujoco.MjModel) for m in models):
            raise ValueError("models must be a non-empty list of mujoco.MjModel, one per env")
        first_seen: dict[int, int] = {}
        for i, m in enumerate(models):
            j = first_seen.setdefault(id(m), i)
            if j != i:
                raise ValueError(
                    f"models[{j}] and models[{i}] are the same MjModel object; each env needs its own copy "
                    "(domain randomisation writes into it): use clone_models(base, num_envs)"
                )
        signature = _signature(models[0])
        for i, m in enumerate(models):
            if _signature(m) != signature:
                raise ValueError(
                    f"models[{i}] differs in size from models[0] (nq, nv, nu, na, nsensordata, nstate, nbody, "
                    f"ngeom = {_signature(m)} vs {signature}); every env must simulate the same robot"
                )
        base = models[0]
        self.num_envs = len(models)
        self.models = models
        self.nq, self.nv, self.nu, self.nsensordata = base.nq, base.nv, base.nu, base.nsensordata
        self.nstate = mujoco.mj_stateSize(base, FULLPHYSICS)
        qpos0 = _state_offset(base, mujoco.mjtState.mjSTATE_QPOS)
        qvel0 = _state_offset(base, mujoco.mjtState.mjSTATE_QVEL)

        self._state = np.zeros((self.num_envs, self.nstate))
        """FULLPHYSICS state of every env. Shape: (num_envs, nstate)."""
        self._qpos = self._state[:, qpos0 : qpos0 + self.nq]
        self._qvel = self._state[:, qvel0 : qvel0 + self.nv]
        self._make_views(self._qpos, self._qvel)  # written through set_state, which also fixes the sensors
        self._ctrl = np.zeros((self.num_envs, self.nu))
        """ctrl of the last step, position targets in rad. Shape: (num_envs, nu)."""
        self._scratch = mujoco.MjData(base)  # evaluates the sensors after set_state
        self._closed = False

        # Start every env at the model's reference configuration, at rest (MuJoCo's mj_resetData).
        all_ids = np.arange(self.num_envs)
        self.set_state(all_ids, np.tile(base.qpos0, (self.num_envs, 1)), np.zeros((self.num_envs, self.nv)))

    # -- reading --------------------------------------------------------------------------------------------------

    @property
    def sensordata(self) -> np.ndarray:
        """Read-only view of the sensors of the last substep (see :class:`BatchedPhysics`). Shape:
        (num_envs, nsensordata)."""
        return self._sensordata_ro

    @property
    def state(self) -> np.ndarray:
        """Read-only copy of the full-physics state of every env. Shape: (num_envs, nstate)."""
        out = self._state.copy()
        out.flags.writeable = False
        return out

    # -- writing --------------------------------------------------------------------------------------------------

    def restore_state(self, state: np.ndarray) -> None:
        """Overwrite every env's full-physics state with ``state`` (as :attr:`state` returned it), leaving the
        sensors as they are: for replaying recorded steps (``bench train`` times the env's own physics work on
        the very states the env stepped). Shape: (num_envs, nstate)."""
        self._check_open()
        self._state[...] = self._check_array("state", state, (self.num_envs, self.nstate))

    def set_state(
        self, env_ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray | None = None
    ) -> None:
        """See :meth:`BatchedPhysics.set_state`. Loops over ``env_ids`` once (mj_forward per env) for the sensors."""
        self._check_open()
        ids = self._check_env_ids(env_ids)
        n = ids.size
        qpos = self._check_array("qpos", qpos, (n, self.nq))
        qvel = self._check_array("qvel", qvel, (n, self.nv))
        if ctrl is not None:
            self._ctrl[ids] = self._check_array("ctrl", ctrl, (n, self.nu))
        self._state[ids] = 0.0  # time, act, history, plugin state
        self._qpos[ids] = qpos
        self._qvel[ids] = qvel
        d = self._scratch
        for i in ids:
            m = self.models[i]
            mujoco.mj_setState(m, d, self._state[i], FULLPHYSICS)
            d.ctrl[:] = self._ctrl[i]
            d.qacc_warmstart[:] = 0.0
            mujoco.mj_forward(m, d)
            self._sensordata[i] = d.sensordata

    def set_model_fields(self, env_ids: np.ndarray, fields: dict[str, np.ndarray]) -> None:
        """See :meth:`BatchedPhysics.set_model_fields` (writes into ``models[i]``, see :func:`write_model_fields`)."""
        self._check_open()
        write_model_fields(self.models, self._check_env_ids(env_ids), fields, self._scratch)

    def get_model(self, env: int) -> mujoco.MjModel:
        """``models[env]`` itself (not a copy)."""
        return self.models[int(env)]

    def step(self, ctrl: np.ndarray, nstep: int) -> None:
        """See :meth:`BatchedPhysics.step`."""
        self._check_open()
        if isinstance(nstep, bool) or not isinstance(nstep, (int, np.integer)) or nstep < 1:
            raise ValueError(f"nstep must be a positive integer number of physics steps, got {nstep!r}")
        self._ctrl[:] = self._check_array("ctrl", ctrl, (self.num_envs, self.nu))
        self._advance(int(nstep))

    def close(self) -> None:
        self._closed = True

    def _advance(self, nstep: int) -> None:
        raise NotImplementedError

    # -- checks ---------------------------------------------------------------------------------------------------

    def _check_env_ids(self, env_ids: np.ndarray) -> np.ndarray:
        return _check_env_ids(env_ids, self.num_envs)

    _check_array = staticmethod(_check_array)


# -- the backends ---------------------------------------------------------------------------------------------------


class SerialPhysics(_StatePhysics):
    """The single-threaded reference backend: per env, ``mj_setState`` + zero warm start + ``nstep × mj_step``.

    Does exactly what ``mujoco.rollout`` does for one env (including its rule for unstable simulations: once
    MuJoCo has raised a warning — e.g. a NaN acceleration, after which ``mj_step`` resets the data — the env stops
    for the rest of the call), so both backends agree bit for bit. Slow; for tests and debugging.

    Args:
        models: one model per env (see the module docstring).
        nthread: accepted so every backend has the same constructor; this one always uses the calling thread.
    """

    def __init__(self, models: list[mujoco.MjModel], nthread: int | None = None) -> None:
        super().__init__(models)
        self._data = mujoco.MjData(self.models[0])

    def _advance(self, nstep: int) -> None:
        d = self._data
        for i, m in enumerate(self.models):
            mujoco.mj_setState(m, d, self._state[i], FULLPHYSICS)
            d.qacc_warmstart[:] = 0.0
            for warning in d.warning:
                warning.number = 0
            d.ctrl[:] = self._ctrl[i]  # held for all substeps (mj_step never writes ctrl)
            for _ in range(nstep):
                if any(warning.number for warning in d.warning):
                    break  # rollout's rule: a diverged env keeps its state for the rest of the call
                mujoco.mj_step(m, d)
            mujoco.mj_getState(m, d, self._state[i], FULLPHYSICS)
            self._sensordata[i] = d.sensordata


class RolloutPhysics(_StatePhysics):
    """The fast CPU backend: ``mujoco.rollout.Rollout``, a persistent pool of ``nthread`` C++ threads.

    Each call hands rollout the (num_envs, nstate) state, the ctrl tiled over the substeps and a zero warm start,
    all preallocated; rollout writes every substep's state and sensors into preallocated (num_envs, nstep, ·)
    arrays, of which the last substep is kept. Input checks run once here, so rollout runs with
    ``skip_checks=True``.

    Args:
        models: one model per env (see the module docstring).
        nthread: worker threads (default: ``os.cpu_count()``), capped at num_envs; 1 runs on the calling thread.
        chunk_size: envs per thread-pool task (default: rollout's, ``max(1, num_envs // (10·nthread))``). It
            matters little: 64 G1 envs on 2 threads ran at the same rate (within noise) for chunks of 1–4 envs,
            and ~15 % slower with one chunk per thread (load imbalance: envs in contact step slower).
    """

    def __init__(self, models: list[mujoco.MjModel], nthread: int | None = None, chunk_size: int | None = None) -> None:
        from mujoco import rollout

        super().__init__(models)
        if nthread is None:
            nthread = os.cpu_count() or 1
        if isinstance(nthread, bool) or not isinstance(nthread, (int, np.integer)) or nthread < 1:
            raise ValueError(f"nthread must be a positive integer, got {nthread!r}")
        if chunk_size is not None and (
            isinstance(chunk_size, bool) or not isinstance(chunk_size, (int, np.integer)) or chunk_size < 1
        ):
            raise ValueError(f"chunk_size must be a positive integer or None, got {chunk_size!r}")
        self.nthread = int(min(nthread, self.num_envs))
        self.chunk_size = None if chunk_size is None else int(chunk_size)
        # Rollout(nthread=0) runs on the calling thread with one MjData: a pool of one thread is pure overhead.
        pool_threads = self.nthread if self.nthread > 1 else 0
        self._rollout: rollout.Rollout | None = rollout.Rollout(nthread=pool_threads)
        self._datas = [mujoco.MjData(self.models[0]) for _ in range(max(1, pool_threads))]
        self._warmstart = np.zeros((self.num_envs, self.nv))  # always zero: see the module docstring
        self._nstep = 0
        self._control = np.empty((self.num_envs, 0, self.nu))
        self._traj_state = np.empty((self.num_envs, 0, self.nstate))
        self._traj_sensordata = np.empty((self.num_envs, 0, self.nsensordata))

    def _buffers(self, nstep: int) -> None:
        """(Re)allocate the per-substep arrays when nstep changes (an env uses one nstep: allocated once)."""
        if nstep != self._nstep:
            self._control = np.empty((self.num_envs, nstep, self.nu))
            self._traj_state = np.empty((self.num_envs, nstep, self.nstate))
            self._traj_sensordata = np.empty((self.num_envs, nstep, self.nsensordata))
            self._nstep = nstep

    def _advance(self, nstep: int) -> None:
        assert self._rollout is not None
        self._buffers(nstep)
        self._control[:] = self._ctrl[:, None, :]
        self._rollout.rollout(
            self.models,
            self._datas,
            self._state,
            self._control,
            control_spec=_CTRL_SPEC,
            skip_checks=True,
            nstep=nstep,
            initial_warmstart=self._warmstart,
            state=self._traj_state,
            sensordata=self._traj_sensordata,
            chunk_size=self.chunk_size,
        )
        self._state[:] = self._traj_state[:, -1]
        self._sensordata[:] = self._traj_sensordata[:, -1]

    def close(self) -> None:
        if self._rollout is not None:
            self._rollout.close()
            self._rollout = None
        super().close()


# -- registry -------------------------------------------------------------------------------------------------------


SHARED_MODEL_BACKENDS = frozenset({"batch"})
"""Backends that hold one model with per-env expanded fields instead of one MjModel per env."""


def make_physics(
    name: str,
    models: mujoco.MjModel | list[mujoco.MjModel],
    nthread: int | None = None,
    num_envs: int | None = None,
) -> BatchedPhysics:
    """The backend registered as ``name`` in :data:`PHYSICS_BACKENDS`.

    ``models``: one model per env, or a single base model with ``num_envs`` (the env's way: the backends in
    :data:`SHARED_MODEL_BACKENDS` then expand per-env fields on one model, the others get
    ``clone_models(base, num_envs)``). ``nthread``: worker threads for the CPU backends (None: all cores); the
    serial backend ignores it.

    Raises:
        ValueError: unknown name (the message lists the registered ones).
    """
    target = PHYSICS_BACKENDS.get(name)
    if target is None:
        raise ValueError(f"unknown physics backend {name!r}; registered: {', '.join(sorted(PHYSICS_BACKENDS))}")
    module_name, _, class_name = target.partition(":")
    cls = getattr(importlib.import_module(module_name), class_name)
    if isinstance(models, mujoco.MjModel):
        if num_envs is None:
            raise ValueError("make_physics with a single base model needs num_envs")
        if name in SHARED_MODEL_BACKENDS:
            return cls(models, nthread=nthread, num_envs=num_envs)
        models = clone_models(models, num_envs)
    return cls(models, nthread=nthread)


# -- throughput -----------------------------------------------------------------------------------------------------


def bare_physics_throughput(
    model: mujoco.MjModel, num_envs: int, nthread: int | None = None, nstep: int = 4, seconds: float = 2.0
) -> dict[str, float]:
    """Policy steps per second of bare :class:`RolloutPhysics` stepping: the ceiling a training env can reach.

    Every env starts in the model's first keyframe (the G1's ``default_pose``, standing) and holds that
    keyframe's ctrl; no observations, rewards or resets. One step is run untimed first (warm-up).

    Returns:
        ``num_envs``, ``nthread``, ``nstep``, ``steps`` (calls timed), ``seconds`` (wall time timed),
        ``policy_steps_per_s`` (env·steps per second) and ``physics_steps_per_s`` (× nstep).
    """
    if model.nkey < 1:
        raise ValueError("the model needs a keyframe (e.g. the G1's default_pose) to start the envs from")
    if not (math.isfinite(seconds) and seconds > 0.0):
        raise ValueError(f"seconds must be a positive duration, got {seconds}")
    physics = RolloutPhysics(clone_models(model, num_envs), nthread=nthread)
    try:
        ids = np.arange(num_envs)
        ctrl = np.tile(model.key_ctrl[0], (num_envs, 1))
        physics.set_state(ids, np.tile(model.key_qpos[0], (num_envs, 1)), np.tile(model.key_qvel[0], (num_envs, 1)))
        physics.step(ctrl, nstep)  # warm-up: first-touch of the buffers
        steps, start = 0, time.perf_counter()
        while True:
            physics.step(ctrl, nstep)
            steps += 1
            elapsed = time.perf_counter() - start
            if elapsed >= seconds:
                break
    finally:
        physics.close()
    rate = steps * num_envs / elapsed
    return {
        "num_envs": float(num_envs),
        "nthread": float(physics.nthread),
        "nstep": float(nstep),
        "steps": float(steps),
        "seconds": elapsed,
        "policy_steps_per_s": rate,
        "physics_steps_per_s": rate * nstep,
    }

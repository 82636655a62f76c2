"""The ``"batch"`` physics backend: ``mujoco.batch.Batch`` with one persistent ``MjData`` per env.

What it does differently from :class:`~g1stack.train.env.physics.RolloutPhysics` (the reference it is compared
against), and why:

- **Warm start kept.** Each env's integration state (``mjSTATE_INTEGRATION``: FULLPHYSICS plus the solver warm
  start ``qacc_warmstart`` and the controls) lives in the batch's state rows and its ``MjData`` is its own, so every
  policy step continues the previous one exactly as one ``MjData`` stepped in a loop would. An env's trajectory
  still depends only on its own state, model and ctrl (not on threads or other envs), but it is a different
  trajectory from rollout's, which zeroes the warm start at every call: the Newton solver stops at its tolerance,
  so the two differ at the solver's tolerance and contacts can amplify that.
- **No sensors on substeps.** The batch's model is a copy of the env's with ``mjDSBL_SENSOR`` set; the bound fields
  ``xpos``, ``xquat``, ``cvel``, ``subtree_com``, ``geom_xpos`` and ``geom_xmat`` are copied out once per policy
  step and :class:`~g1stack.train.env.bound_sensors.BoundSensors` fills the env's ``sensordata`` layout from them
  (the tracking sensors; any other sensor's columns are NaN).
- **Sensors of the current state.** Every step ends with ``stage=mjSTAGE_VEL``: the position and velocity stages
  at the new state, which a persistent batch does not repeat at the start of the next step (it continues with
  ``mj_step2``), so the fields — and ``sensordata`` — describe the state ``get_qpos()``/``get_qvel()`` return,
  not the one a substep earlier as with rollout, at no extra cost.
- **One model, expanded fields.** Domain randomisation writes per-env values into expanded model fields
  (``Batch.expand``, (num_envs, …) arrays the batch copies into its model before each env's call) and
  ``Batch.set_const`` recomputes the derived constants of the envs whose masses or COMs changed: no cloned
  ``MjModel`` per env.
- **A diverging env** is handled by ``mj_step`` itself (it resets that env's data and raises a warning); the env's
  terminations end that episode. Rollout instead freezes it for the rest of the call.
"""

from __future__ import annotations

import os

import mujoco
import numpy as np
from mujoco import batch as mjbatch

from g1stack.train.env.bound_sensors import FIELDS, BoundSensors
from g1stack.train.env.physics import FULLPHYSICS, _check_array, _check_env_ids, _PhysicsViews, _signature

INTEGRATION = int(mujoco.mjtState.mjSTATE_INTEGRATION.value)
"""The state a batch row holds: FULLPHYSICS, warm start, ctrl and the other user inputs."""
_SETCONST_INPUTS = frozenset(mujoco.MjModel._setconst_inputs)
_VEL = int(mujoco.mjtStage.mjSTAGE_VEL.value)
_NONE = int(mujoco.mjtStage.mjSTAGE_NONE.value)


def _offset(model: mujoco.MjModel, component: int, spec: int) -> int:
    """Offset of ``component`` (one mjtState bit) in a state vector of ``spec`` (components in bit order)."""
    return mujoco.mj_stateSize(model, spec & (component - 1))


class BatchPhysics(_PhysicsViews):
    """N envs on ``mujoco.batch.Batch(persistent=True)``; implements :class:`~.physics.BatchedPhysics`.

    Args:
        models: either one model per env (as the other backends take; the fields in which they differ from
            ``models[0]`` become expanded fields, their values taken as they are), or a single base model with
            ``num_envs`` (every env starts on it; :meth:`set_model_fields` then gives envs their own values).
        nthread: threads including the caller's (default ``os.cpu_count()``), capped at num_envs.
        num_envs: number of envs when ``models`` is a single model.
    """

    def __init__(
        self,
        models: mujoco.MjModel | list[mujoco.MjModel],
        nthread: int | None = None,
        *,
        num_envs: int | None = None,
    ) -> None:
        if isinstance(models, mujoco.MjModel):
            if num_envs is None or num_envs < 1:
                raise ValueError(f"a single base model needs num_envs >= 1, got {num_envs!r}")
            base, per_env = models, None
        else:
            per_env = list(models)
            if not per_env or not all(isinstance(m, mujoco.MjModel) for m in per_env):
                raise ValueError("models must be an MjModel or a non-empty list of them, one per env")
            for i, m in enumerate(per_env):
                if _signature(m) != _signature(per_env[0]):
                    raise ValueError(f"models[{i}] differs in size from models[0]; every env must simulate one robot")
            base, num_envs = per_env[0], len(per_env)
        if nthread is None:
            nthread = os.cpu_count() or 1
        if isinstance(nthread, bool) or not isinstance(nthread, (int, np.integer)) or nthread < 1:
            raise ValueError(f"nthread must be a positive integer, got {nthread!r}")
        self.num_envs = int(num_envs)
        self.nthread = int(min(nthread, self.num_envs))
        self.nq, self.nv, self.nu, self.nsensordata = base.nq, base.nv, base.nu, base.nsensordata
        self.nstate = mujoco.mj_stateSize(base, FULLPHYSICS)
        self._sensors = BoundSensors(base)

        stepped = mujoco.MjModel.__copy__(base)  # the batch copies it again; this copy only carries the flag
        stepped.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
        self._batch: mjbatch.Batch | None = mjbatch.Batch(stepped, self.num_envs, self.nthread, persistent=True)
        del stepped
        b = self._batch
        self._rows = b.state
        """Integration state of every env (the batch's own rows). Shape: (num_envs, nintegration)."""
        self._qpos, self._qvel, self._ctrl = b.bind("qpos"), b.bind("qvel"), b.bind("ctrl")
        self._fields = {name: b.bind(name) for name in FIELDS}
        self._make_views(self._qpos, self._qvel)  # written through set_state, which also recomputes the fields
        self._last_ctrl = np.zeros((self.num_envs, self.nu))
        """ctrl of the last step (rad); set_state writes it into the rows it resets, as the protocol says."""
        fp = [mujoco.mjtState.mjSTATE_TIME, mujoco.mjtState.mjSTATE_QPOS, mujoco.mjtState.mjSTATE_QVEL,
              mujoco.mjtState.mjSTATE_ACT, mujoco.mjtState.mjSTATE_HISTORY, mujoco.mjtState.mjSTATE_PLUGIN,
              mujoco.mjtState.mjSTATE_PLASTIC]  # fmt: skip
        cols = []
        for c in fp:
            bit = int(c.value)
            start = _offset(base, bit, INTEGRATION)
            cols.append(np.arange(start, start + mujoco.mj_stateSize(base, bit)))
        self._fullphysics_cols = np.concatenate(cols)
        """Columns of the FULLPHYSICS components in a row, in FULLPHYSICS order. Shape: (nstate,)."""
        self._closed = False

        if per_env is not None:
            self._expand_differences(base, per_env)
        self.set_state(np.arange(self.num_envs), np.tile(base.qpos0, (self.num_envs, 1)),
                       np.zeros((self.num_envs, self.nv)))  # fmt: skip

    def _expand_differences(self, base: mujoco.MjModel, models: list[mujoco.MjModel]) -> None:
        """Expand every model field in which some env's model differs from ``base``, with that env's values (taken
        as given: derived constants included, so the envs simulate exactly the models they were handed)."""
        assert self._batch is not None
        for name in sorted(mjbatch.MODEL_FIELDS):
            if name.startswith("opt."):
                values = [getattr(m.opt, name[4:]) for m in models]
                if all(np.array_equal(v, values[0]) for v in values):
                    continue
            else:
                ref = getattr(base, name)
                values = [getattr(m, name) for m in models[1:]]
                if all(np.array_equal(v, ref) for v in values):
                    continue
                values = [ref, *values]
            self._batch.expand(name)[:] = np.asarray(values).reshape(self._batch.expand(name).shape)

    # -- reading --------------------------------------------------------------------------------------------------

    @property
    def sensordata(self) -> np.ndarray:
        """Read-only view of the tracking sensors of the CURRENT state, filled from bound fields (see the module
        docstring; unsupported sensors are NaN). Shape: (num_envs, nsensordata)."""
        return self._sensordata_ro

    @property
    def state(self) -> np.ndarray:
        """Read-only copy of the full-physics state of every env (no warm start). Shape: (num_envs, nstate)."""
        out = self._rows[:, self._fullphysics_cols]
        out.flags.writeable = False
        return out

    @property
    def integration_state(self) -> np.ndarray:
        """Copy of every env's integration state (full physics, warm start, ctrl, …): what :meth:`restore_rows`
        takes to replay a step exactly. Shape: (num_envs, mj_stateSize(model, mjSTATE_INTEGRATION))."""
        return self._rows.copy()

    def get_model(self, env: int) -> mujoco.MjModel:
        """A copy of env ``env``'s model (the batch's model with its expanded fields; sensors disabled)."""
        self._check_open()
        assert self._batch is not None
        return self._batch.get_model(int(env))

    # -- writing --------------------------------------------------------------------------------------------------

    def restore_rows(self, rows: np.ndarray) -> None:
        """Overwrite every env's integration state with ``rows`` (from :attr:`integration_state`), leaving the
        bound fields and sensors as they are (replays; the next step recomputes the stages). Shape: as given."""
        self._check_open()
        self._rows[...] = _check_array("rows", rows, self._rows.shape)

    def set_state(
        self, env_ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray, ctrl: np.ndarray | None = None
    ) -> None:
        """See :meth:`~.physics.BatchedPhysics.set_state`: ``Batch.reset`` (time, act, warm start, … zeroed) of the
        envs, their qpos/qvel/ctrl written into the rows, and the position and velocity stages computed there."""
        self._check_open()
        assert self._batch is not None
        ids = _check_env_ids(env_ids, self.num_envs)
        n = ids.size
        qpos = _check_array("qpos", qpos, (n, self.nq))
        qvel = _check_array("qvel", qvel, (n, self.nv))
        if ctrl is not None:
            self._last_ctrl[ids] = _check_array("ctrl", ctrl, (n, self.nu))
        if n == 0:
            return
        order = np.argsort(ids, kind="stable")  # the batch takes sorted ids
        ids, qpos, qvel = ids[order], qpos[order], qvel[order]
        self._batch.reset(ids, stage=_NONE)
        self._qpos[ids] = qpos
        self._qvel[ids] = qvel
        self._ctrl[ids] = self._last_ctrl[ids]
        self._batch.forward(ids, stage=_VEL)
        self._sensors.fill(self._fields, self._sensordata, ids)

    def set_model_fields(self, env_ids: np.ndarray, fields: dict[str, np.ndarray]) -> None:
        """Give the envs ``env_ids`` (shape (n,)) new model values: ``fields[name]`` has shape
        ``(n, *MjModel.<name>.shape)``. Writes them into the expanded fields in one vectorised assignment per
        field, then runs ``Batch.set_const`` on those envs if a field ``mj_setConst`` reads changed."""
        self._check_open()
        assert self._batch is not None
        ids = _check_env_ids(env_ids, self.num_envs)
        if ids.size == 0:
            return
        for name, values in fields.items():
            target = self._batch.expand(name)
            target[ids] = np.asarray(values).reshape((ids.size, *target.shape[1:]))
        if _SETCONST_INPUTS.intersection(fields):
            self._batch.set_const(np.sort(ids))

    def step(self, ctrl: np.ndarray, nstep: int) -> None:
        """See :meth:`~.physics.BatchedPhysics.step`; ends with the stages of the new state (module docstring)."""
        self._check_open()
        assert self._batch is not None
        if isinstance(nstep, bool) or not isinstance(nstep, (int, np.integer)) or nstep < 1:
            raise ValueError(f"nstep must be a positive integer number of physics steps, got {nstep!r}")
        self._last_ctrl[:] = _check_array("ctrl", ctrl, (self.num_envs, self.nu))
        self._ctrl[:] = self._last_ctrl
        self._batch.step(nstep=int(nstep), stage=_VEL)
        self._sensors.fill(self._fields, self._sensordata)

    def close(self) -> None:
        """Free the batch (its threads and every MjData)."""
        self._batch = None
        self._closed = True

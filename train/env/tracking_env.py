"""TrackingEnv: the batched DeepMimic-style imitation env on the MuJoCo G1 (N envs as arrays).

One policy step, all envs at once (no loop over envs except at resets)::

    raw actions (N, 29) → action latency (per-env delay in policy steps) → ActionSpec.decode → PD targets
    → BatchedPhysics.step (4 × 5 ms, per-env randomised models, physics threads)
    → robot state from qpos/qvel, tracked bodies / centre of mass / contacts from the sensors (MuJoCo's, or
      filled from bound fields of the current state by the batch backend)
    → imitation reward (preset) − regularisers, terminations, truncation at the clip's end + hold
    → (start_mode psi) the state of each env recorded; finished episodes scored into the PSI buffer
    → auto-reset of finished envs (reference or PSI state initialisation, reset noise, new randomisation draw)
    → pushes → ObsBuilder (the contract's term functions, as deploy) → actor obs; critic obs

The actor observation is built from exactly what a deploy RobotState carries (joint encoders with their bias, the
pelvis IMU orientation and gyro), the previous raw action and the reference rows deploy reads — so the deploy
runtime, given the RobotState of an env, rebuilds the same observation bit for bit (see ``robot_state``).

Phase: tick k of an episode reads reference row k (held at the last row past the clip's end), phase = k / K for a
clip of K rows — the deploy runtime's definition.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from g1stack.contract.g1_constants import g1_robot_spec
from g1stack.contract.motion import MotionClip, load_motion, quat_exp
from g1stack.contract.obs_builder import ObsBuilder
from g1stack.contract.obs_terms import ObsInputs, TermContext
from g1stack.contract.policy_spec import ActionSpec, MotionRef, PolicySpec, RobotContract
from g1stack.contract.robot_spec import RobotSpec
from g1stack.contract.rotations import quat_mul, quat_to_matrix
from g1stack.sim.physics import PhysicsSettings
from g1stack.train.env.config import TrackingEnvConfig
from g1stack.train.env.observations import COMMAND_TERM, OBS_ANCHOR_BODY, actor_obs_spec, critic_extra_dim
from g1stack.train.env.physics import make_physics
from g1stack.train.env.psi import PSIBuffer
from g1stack.train.env.randomization import (
    ModelRandomizer,
    PushSchedule,
    push_qvel_delta,
    sample_joint_offsets,
    sample_latency,
)
from g1stack.train.env.reference import ReferenceMotions
from g1stack.train.env.rewards import (
    TrackedBodies,
    TrackingState,
    composite_max,
    imitation_reward,
    relative_body_targets,
    tracking_errors,
)
from g1stack.train.env.start_states import StartSampler, reset_noise
from g1stack.train.env.terminations import check_terminations
from g1stack.train.env.tracking_model import END_EFFECTORS, build_tracking_model
from g1stack.train.ppo.vec_env import StepResult
from g1stack.version import __version__

TaskReward = Callable[["TrackingEnv"], np.ndarray]
"""A task reward r_G: called after each physics step with the env; returns (N,) float values."""

REWARD_ANCHOR_BODY = "torso_link"
"""Anchor of the anchor-relative reward and of the terminations (BeyondMimic's)."""


def load_clips(motions: Sequence[str]) -> tuple[list[MotionClip], list[str]]:
    """Clips named on the command line (bundled names or .npz paths) and their ids (file stems)."""
    from g1stack.train.motion.library import resolve_motion

    clips, names = [], []
    for spec in motions:
        path = resolve_motion(spec)
        clips.append(load_motion(path))
        names.append(Path(path).stem)
    return clips, names


class TrackingEnv:
    """Batched imitation env; implements the PPO ``VecEnv`` protocol (``reset``, ``step``, sizes)."""

    def __init__(
        self,
        cfg: TrackingEnvConfig,
        *,
        robot: RobotSpec | None = None,
        clips: Sequence[MotionClip] | None = None,
        clip_names: Sequence[str] | None = None,
        task_reward: TaskReward | None = None,
    ) -> None:
        """``clips``/``clip_names`` override ``cfg.motions`` (tests, retargeted clips in memory)."""
        self.cfg = cfg
        self.robot = robot if robot is not None else g1_robot_spec()
        self.task_reward = task_reward
        n = cfg.num_envs
        self.num_envs = n
        self.rng = np.random.default_rng(cfg.seed)

        # -- model, physics, randomisation --------------------------------------------------------------------
        self.tracking = build_tracking_model(self.robot, physics=PhysicsSettings(timestep=cfg.physics_dt))
        base = self.tracking.model
        self.base_model = base
        self.idx = self.tracking.idx
        threads = cfg.num_threads if cfg.num_threads is not None else (os.cpu_count() or 1)
        # One MjModel per env for rollout/serial; one model with expanded per-env fields for batch.
        self.physics = make_physics(cfg.physics_backend, base, threads, num_envs=n)
        self.randomizer = ModelRandomizer(base, cfg.randomization, self.idx)
        self.push_schedule = PushSchedule(cfg.randomization, n)

        # -- reference motions --------------------------------------------------------------------------------
        if clips is None:
            clips, clip_names = load_clips(cfg.motions)
        names = list(clip_names) if clip_names is not None else [f"clip{i}" for i in range(len(clips))]
        self.source_clips: tuple[MotionClip, ...] = tuple(clips)
        """The clips as given (before resampling): what export writes next to the policy."""
        self.reference = ReferenceMotions(
            clips,
            names,
            self.robot.joint_names,
            self.tracking.body_names,
            cfg.control_dt,
            base,
            self.idx.root_qpos_adr,
            self.idx.qpos_adr,
            weights=cfg.motion_weights,
        )
        body_names = self.tracking.body_names
        self.bodies = TrackedBodies(
            names=body_names,
            anchor=body_names.index(REWARD_ANCHOR_BODY),
            end_effectors=tuple(body_names.index(b) for b in END_EFFECTORS),
        )
        psi_mode = cfg.start_mode == "psi"
        # Under psi the StartSampler keeps its failure statistics (logging) and picks frames when psi.frames names
        # one of its modes (PSI complements it); with psi.frames == "psi" its draws are not used.
        sampler_mode = (cfg.psi.frames if cfg.psi.frames != "psi" else "uniform") if psi_mode else cfg.start_mode
        self.start_sampler = StartSampler(
            [c.duration_s for c in self.reference.clips],
            mode=sampler_mode,
            clip_weights=self.reference.weights,
            rng=self.rng,
        )

        # -- contract: observation and action -----------------------------------------------------------------
        j = self.robot.num_joints
        self.action_spec = ActionSpec.from_robot_spec(self.robot)
        self.num_actions = self.action_spec.num_actions
        extra = (COMMAND_TERM,) if cfg.command_input else ()
        terms = {"extra_terms": extra, "reference": cfg.reference_input}
        self.obs_spec = actor_obs_spec(j, self.num_actions, noise=True, **terms)
        ctx = TermContext(j, self.num_actions, np.asarray(self.robot.default_pos, dtype=np.float64))
        noisy = cfg.randomization.is_active("obs_noise")
        noise_rng = np.random.default_rng(cfg.seed + 1) if noisy else None
        self._obs_builder = ObsBuilder(self.obs_spec, ctx, n, rng=noise_rng, keep_clean_frame=True)
        self._critic_builder = ObsBuilder(actor_obs_spec(j, self.num_actions, noise=False, **terms), ctx, n)
        self._skill = cfg.skill_input and self.reference.num_clips > 1
        skill_dim = self.reference.num_clips if self._skill else 0
        self.obs_dim = self.obs_spec.dim + skill_dim
        self.critic_obs_dim = self.obs_spec.frame_dim + skill_dim + critic_extra_dim(len(body_names))

        # -- per-env state (preallocated) ---------------------------------------------------------------------
        self.clip_ids = np.zeros(n, dtype=np.int64)
        self.ticks = np.zeros(n, dtype=np.int64)
        """Reference row of each env (= policy steps since its reset)."""
        self.start_ticks = np.zeros(n, dtype=np.int64)
        self.episode_steps = np.zeros(n, dtype=np.int64)
        self.episode_return = np.zeros(n)
        self.joint_offsets = np.zeros((n, j))
        """Encoder bias per env and joint, rad: what the robot reports is q + offset."""
        self.latency = np.zeros(n, dtype=np.int64)
        latency = cfg.randomization.action_latency_steps
        lmax = latency.high if cfg.randomization.is_active("action_latency_steps") and latency is not None else 0
        self._action_hist = np.zeros((lmax + 1, n, self.num_actions))
        self._env_index = np.arange(n)
        self._no_env, self._no_time, self._no_fail = np.zeros(0, np.int64), np.zeros(0), np.zeros(0, bool)
        self.last_action = np.zeros((n, self.num_actions))
        self._prev_action = np.zeros((n, self.num_actions))
        self.ctrl = np.zeros((n, base.nu))
        self._targets = np.zeros((n, self.num_actions))
        self.sensordata = np.zeros((n, base.nsensordata))
        hold = round(cfg.hold_after_end_s / cfg.control_dt)
        self._end_tick = self.reference.num_ticks - 1 + hold  # per clip: truncate when the tick reaches it
        self._max_steps = max(1, round(cfg.max_episode_s / cfg.control_dt))
        self.inputs = ObsInputs(
            joint_pos=np.zeros((n, j)),
            joint_vel=np.zeros((n, j)),
            base_quat_wxyz=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
            base_ang_vel=np.zeros((n, 3)),
            last_action=self.last_action,
            phase=np.zeros(n),
            motion_joint_pos=np.zeros((n, j)),
            motion_joint_vel=np.zeros((n, j)),
            motion_anchor_quat_w=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
            robot_anchor_quat_w=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
            velocity_command=np.zeros((n, 3)),
        )
        self.command_source: Callable[[TrackingEnv], np.ndarray] | None = None
        """With ``cfg.command_input``: env → the velocity command each env follows now, (vx, vy) in its heading
        frame (m/s) and yaw rate (rad/s), read at every observation (the AMP task sets it). Shape: (N, 3)."""
        self._obs_anchor = body_names.index(OBS_ANCHOR_BODY)
        self.psi: PSIBuffer | None = None
        """Physical state initialisation's start-state buffer (``start_mode: psi``), else None."""
        if psi_mode:
            self._init_psi()
        soft_lo = np.asarray(self.robot.soft_lower, dtype=np.float64)
        soft_hi = np.asarray(self.robot.soft_upper, dtype=np.float64)
        self._soft_lo, self._soft_hi = soft_lo, soft_hi
        self._rel_pos: np.ndarray | None = None
        self.robot_state_now: TrackingState | None = None
        self.reference_now: TrackingState | None = None
        self.last_errors: dict[str, np.ndarray] = {}

    # -- the VecEnv protocol ----------------------------------------------------------------------------------

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Reset every env; returns (obs (N, obs_dim), critic_obs (N, critic_obs_dim)) float32."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
            self.start_sampler.rng = self.rng
            if self.psi is not None:
                self.psi.rng = self.rng
            if self._obs_builder.noise_enabled:  # a fresh noise stream too, so a reseeded run repeats exactly
                self._obs_builder = ObsBuilder(
                    self.obs_spec,
                    self._obs_builder.ctx,
                    self.num_envs,
                    rng=np.random.default_rng(seed + 1),
                    keep_clean_frame=True,
                )
        self._reset_envs(self._env_index)
        self._read_state()
        return self._observe()

    def step(self, actions: np.ndarray) -> StepResult:
        """Advance every env one policy step with raw actions (N, num_actions); finished envs are auto-reset."""
        cfg = self.cfg
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.num_envs, self.num_actions):
            raise ValueError(f"actions have shape {a.shape}, expected ({self.num_envs}, {self.num_actions})")
        np.copyto(self._prev_action, self.last_action)
        np.copyto(self.last_action, a)
        hist = self._action_hist
        if hist.shape[0] > 1:
            hist[1:] = hist[:-1].copy()
        hist[0] = a
        applied = hist[self.latency, self._env_index]  # (N, A): the action of `latency` steps ago
        self.action_spec.decode(applied, out=self._targets)
        self.ctrl[:, self.idx.actuator_ids] = self._targets  # action order = canonical = actuator order
        self.physics.step(self.ctrl, cfg.decimation)
        self.ticks += 1
        self.episode_steps += 1
        self._read_state()
        if self.psi is not None:
            self._psi_record()

        reward, terms = self._reward(a)
        self.episode_return += reward
        terminated, reasons = check_terminations(
            self.reference_now, self.robot_state_now, self.bodies, self._forbidden_contact(), cfg.terminations
        )
        end = self._end_tick[self.clip_ids]
        truncated = ((self.ticks >= end) | (self.episode_steps >= self._max_steps)) & ~terminated
        done = terminated | truncated

        info: dict[str, float] = {f"reward/{k}": float(np.mean(v)) for k, v in terms.items()}
        for k, v in self.last_errors.items():
            if np.ndim(v) == 1:  # (N,) figures; the per-joint / per-body arrays are for evaluation
                info[f"error/{k}"] = float(np.mean(v))
        final_critic = None
        if not np.any(done):
            self.start_sampler.record(self._no_env, self._no_time, self._no_fail)  # the EMA decays every step
        else:
            ids = np.flatnonzero(done)
            self._fill_inputs()
            final_critic = self._critic()
            info["episode/return"] = float(np.mean(self.episode_return[ids]))
            info["episode/length_s"] = float(np.mean(self.episode_steps[ids]) * cfg.control_dt)
            info["episode/terminated_frac"] = float(np.mean(terminated[ids]))
            for name, mask in reasons.items():
                info[f"termination/{name}"] = float(np.mean(mask[ids]))
            # Failures count in the bin where they happened (BeyondMimic): start-bin counting would spread the
            # weight of one hard moment over every earlier bin. Past the clip's end they count in its last bin.
            self.start_sampler.record(self.clip_ids[ids], self.ticks[ids] * cfg.control_dt, terminated[ids])
            if self.psi is not None:
                info.update(self._psi_update(ids))
            self._reset_envs(ids)
        if self._apply_pushes() or np.any(done):
            self._read_state()  # once, after resets and pushes changed some envs' states
        obs, critic = self._observe()
        if final_critic is None:
            final_critic = critic
        return StepResult(
            obs=obs,
            critic_obs=critic,
            reward=reward.astype(np.float32),
            terminated=terminated,
            truncated=truncated,
            final_critic_obs=final_critic,
            info=info,
        )

    @property
    def models(self) -> list:
        """Every env's model as it is now (``physics.get_model``: the models themselves for rollout/serial,
        copies for batch). For inspection and tests; the step never calls it."""
        return [self.physics.get_model(i) for i in range(self.num_envs)]

    def close(self) -> None:
        self.physics.close()

    # -- state --------------------------------------------------------------------------------------------------

    def _read_state(self) -> None:
        """Robot and reference TrackingStates of the current step (the physics refreshes the sensors of envs whose
        state was just set)."""
        np.copyto(self.sensordata, self.physics.sensordata)
        s, lay, idx = self.sensordata, self.tracking.sensors, self.idx
        qpos, qvel = self.physics.get_qpos(), self.physics.get_qvel()
        r, v = idx.root_qpos_adr, idx.root_qvel_adr
        root_quat = qpos[:, r + 3 : r + 7]
        self._rot = quat_to_matrix(root_quat)  # (N, 3, 3) pelvis → world, reused by the critic
        self.robot_state_now = TrackingState(
            joint_pos=qpos[:, idx.qpos_adr],
            joint_vel=qvel[:, idx.qvel_adr],
            root_pos=qpos[:, r : r + 3].copy(),
            root_quat=root_quat.copy(),
            root_ang_vel=np.einsum("nij,nj->ni", self._rot, qvel[:, v + 3 : v + 6]),  # qvel: in the pelvis frame
            body_pos=_columns(s, lay.body_pos),
            body_quat=_columns(s, lay.body_quat),
            body_lin_vel=_columns(s, lay.body_lin_vel),
            body_ang_vel=_columns(s, lay.body_ang_vel),
            com_pos=_columns(s, lay.com_pos),
        )
        self._root_lin_vel_w = qvel[:, v : v + 3].copy()
        self._gyro = qvel[:, v + 3 : v + 6].copy()
        self.reference_now = self.reference.state(self.clip_ids, self.ticks)
        self._rel_pos = None  # relative body targets of this state, computed on first use

    def _relative_targets(self) -> np.ndarray:
        """Reference body positions re-anchored to the robot (xy, yaw), this step's. Shape: (N, B, 3)."""
        if self._rel_pos is None:
            self._rel_pos = relative_body_targets(self.reference_now, self.robot_state_now, self.bodies)[0]
        return self._rel_pos

    def _forbidden_contact(self) -> np.ndarray:
        """Envs where a body other than the feet and hands touches the floor. Shape: (N,) bool."""
        return np.any(self.sensordata[:, self.tracking.sensors.forbidden_contacts] > 0.5, axis=1)

    # -- reward -------------------------------------------------------------------------------------------------

    def _reward(self, actions: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        cfg = self.cfg
        ref, rob = self.reference_now, self.robot_state_now
        preset_cfg = cfg.deepmimic if cfg.reward == "deepmimic" else cfg.anchor_tracking
        r_imitation, terms = imitation_reward(cfg.reward, ref, rob, self.bodies, preset_cfg)
        if cfg.composite_reward and self.reference.num_clips > 1:
            per_clip = [r_imitation]
            for c in range(self.reference.num_clips):
                ids = np.full(self.num_envs, c)
                other = self.reference.state(ids, self.ticks)
                per_clip.append(imitation_reward(cfg.reward, other, rob, self.bodies, preset_cfg)[0])
            r_imitation = composite_max(np.stack(per_clip, axis=1))
        reward = cfg.imitation_weight * r_imitation
        if self.task_reward is not None and cfg.task_weight > 0.0:
            r_task = np.asarray(self.task_reward(self), dtype=np.float64)
            terms["task"] = r_task
            reward = reward + cfg.task_weight * r_task
        action_rate = np.sum(np.square(actions - self._prev_action), axis=1)
        q = rob.joint_pos
        limit = np.sum(np.maximum(self._soft_lo - q, 0.0) + np.maximum(q - self._soft_hi, 0.0), axis=1)
        terms["action_rate"] = action_rate
        terms["joint_limit"] = limit
        terms["imitation"] = r_imitation
        reward = reward - cfg.action_rate_weight * action_rate - cfg.joint_limit_weight * limit
        self.last_errors = tracking_errors(ref, rob, self.bodies, rel_pos=self._relative_targets())
        return reward, terms

    # -- resets -------------------------------------------------------------------------------------------------

    def _reset_envs(self, ids: np.ndarray) -> None:
        cfg, idx, base = self.cfg, self.idx, self.base_model
        k = ids.size
        if self.psi is None:
            clip_ids, start_s = self.start_sampler.sample(k)
            clip_ids = np.asarray(clip_ids, dtype=np.int64)
            last = self.reference.num_ticks[clip_ids] - 1
            start = np.minimum(np.round(np.asarray(start_s) / cfg.control_dt).astype(np.int64), last)
            qpos, qvel = self.reference.qpos_qvel(
                clip_ids,
                start,
                base.nq,
                base.nv,
                idx.root_qpos_adr,
                idx.root_qvel_adr,
                idx.qpos_adr,
                idx.qvel_adr,
                base.qpos0,
            )
            noisy = np.ones(k, dtype=bool)
        else:
            clip_ids, start, qpos, qvel, noisy = self._psi_sample(ids)
        self.clip_ids[ids] = clip_ids
        self.ticks[ids] = start
        self.start_ticks[ids] = start
        self.episode_steps[ids] = 0
        self.episode_return[ids] = 0.0
        if cfg.reset_noise is not None:
            # Noise on reference starts only: a simulated PSI state is already physical (contacts resolved), and
            # noise would undo exactly that. The draw covers every reset so the stream does not depend on slots.
            dpos, drot, djoint = reset_noise(k, self.rng, cfg.reset_noise, num_joints=self.robot.num_joints)
            r = idx.root_qpos_adr
            m = noisy
            qpos[m, r : r + 3] += dpos[m]
            qpos[m, r + 3 : r + 7] = quat_mul(quat_exp(drot[m]), qpos[m, r + 3 : r + 7])
            qpos[np.ix_(m, idx.qpos_adr)] = np.clip(
                qpos[np.ix_(m, idx.qpos_adr)] + djoint[m], self._soft_lo, self._soft_hi
            )
        dr = cfg.randomization
        if dr.enabled:
            self.randomizer.apply_to(self.physics, ids, self.rng)
            self.joint_offsets[ids] = sample_joint_offsets(dr, k, self.robot.num_joints, self.rng)
            self.latency[ids] = sample_latency(dr, k, self.rng)
            self.push_schedule.reset(ids, self.rng)
        self.physics.set_state(ids, qpos, qvel)
        if self.psi is not None:
            self._psi_rollout[ids, 0, : base.nq] = qpos
            self._psi_rollout[ids, 0, base.nq :] = qvel
        self._action_hist[:, ids] = 0.0
        self.last_action[ids] = 0.0
        self._prev_action[ids] = 0.0
        self._obs_builder.reset(ids)
        self._critic_builder.reset(ids)

    # -- physical state initialisation (start_mode psi) ----------------------------------------------------------

    def _init_psi(self) -> None:
        """The PSI buffer (slot 0: every frame's reference qpos/qvel) and the per-env recorder of visited states."""
        cfg, base, idx = self.cfg, self.base_model, self.idx
        self._psi_horizon, self._psi_min_rollout, self._psi_margin = cfg.psi.ticks(cfg.control_dt)
        frames = self.reference.num_ticks
        nq, size = base.nq, base.nq + base.nv
        ref = np.zeros((self.reference.num_clips, int(frames.max()), size))
        for c, count in enumerate(frames):  # once per clip, at construction
            ticks = np.arange(count)
            qpos, qvel = self.reference.qpos_qvel(
                np.full(count, c), ticks, nq, base.nv, idx.root_qpos_adr, idx.root_qvel_adr, idx.qpos_adr,
                idx.qvel_adr, base.qpos0,
            )  # fmt: skip
            ref[c, :count, :nq], ref[c, :count, nq:] = qpos, qvel
        self.psi = PSIBuffer(ref, frames, cfg.psi, clip_weights=self.reference.weights, rng=self.rng)
        self._psi_rollout = np.zeros((self.num_envs, self._psi_horizon + 1, size))
        """States each env's episode visited: [env, k] = (qpos, qvel) at frame start + k, k = 0 … horizon.
        Shape: (N, H + 1, nq + nv)."""
        self._psi_slots = np.zeros(self.num_envs, dtype=np.int64)
        """The slot each env's episode started from (0 = the reference)."""

    def _psi_record(self) -> None:
        """Store this step's state of every env whose episode is still within the horizon (one scatter)."""
        nq = self.base_model.nq
        k = self.episode_steps
        qpos, qvel = self.physics.get_qpos(), self.physics.get_qvel()
        if k.max() <= self._psi_horizon:
            rows, cols = self._env_index, k
        else:
            rows = np.flatnonzero(k <= self._psi_horizon)
            cols = k[rows]
        self._psi_rollout[rows, cols, :nq] = qpos[rows]
        self._psi_rollout[rows, cols, nq:] = qvel[rows]

    def _psi_update(self, ids: np.ndarray) -> dict[str, float]:
        """Score the episodes of envs ``ids`` that just ended into the buffer; returns their log figures."""
        clip_ids, starts = self.clip_ids[ids], self.start_ticks[ids]
        # The horizon ends H ticks after the start, or earlier where the episode itself must end (clip end + hold,
        # max_episode_s): surviving to there scores 1.
        limits = np.minimum(np.minimum(starts + self._psi_horizon, self._end_tick[clip_ids]), starts + self._max_steps)
        replaced = self.psi.update(
            clip_ids,
            starts,
            self.ticks[ids],
            limits,
            self._psi_rollout,
            ids,
            min_rollout=self._psi_min_rollout,
            margin=self._psi_margin,
        )
        return {
            "psi/replaced": float(replaced),
            "psi/filled_frac": self.psi.filled_fraction(),
            "psi/simulated_start_frac": float(np.mean(self._psi_slots[ids] > 0)),
        }

    def _psi_sample(self, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Starts of envs ``ids`` from the buffer: (clip ids, frames, qpos (n, nq), qvel (n, nv), from-reference
        mask (n,))."""
        psi, k, nq = self.psi, ids.size, self.base_model.nq
        if self.cfg.psi.frames == "psi":
            clip_ids, frames, slots = psi.sample(k)
        else:  # PSI complements the adaptive / uniform sampler: it picks the frame, PSI the slot
            clip_ids, start_s = self.start_sampler.sample(k)
            frames = np.round(np.asarray(start_s) / self.cfg.control_dt).astype(np.int64)
            clip_ids, frames, slots = psi.sample(k, clip_ids, frames)
        self._psi_slots[ids] = slots
        state = psi.start_states(clip_ids, frames, slots)
        return clip_ids, frames, np.ascontiguousarray(state[:, :nq]), np.ascontiguousarray(state[:, nq:]), slots == 0

    def state_dict(self) -> dict:
        """The env's learnt state a checkpoint keeps: ``{"psi": buffer}`` under start_mode psi, else empty."""
        return {} if self.psi is None else {"psi": self.psi.state_dict()}

    def load_state_dict(self, state: dict | None) -> None:
        """Restore :meth:`state_dict`; ValueError when the checkpoint and this env disagree about PSI."""
        state = state or {}
        if self.psi is None:
            if "psi" in state:
                raise ValueError(
                    f"the checkpoint holds a PSI buffer but this env's start_mode is {self.cfg.start_mode!r}"
                )
            return
        if "psi" not in state:
            raise ValueError(
                "this env starts episodes with PSI (start_mode psi) but the checkpoint holds no PSI buffer"
            )
        self.psi.load_state_dict(state["psi"])

    def _apply_pushes(self) -> bool:
        """Push the envs that are due (root velocity change); True if any was pushed."""
        if not self.push_schedule.enabled:
            return False
        ids, deltas = self.push_schedule.pop_due(self.episode_steps * self.cfg.control_dt, self.rng)
        if ids.size == 0:
            return False
        qpos, qvel = self.physics.get_qpos()[ids].copy(), self.physics.get_qvel()[ids].copy()
        r, v = self.idx.root_qpos_adr, self.idx.root_qvel_adr
        qvel[:, v : v + 6] += push_qvel_delta(qpos[:, r + 3 : r + 7], deltas)
        self.physics.set_state(ids, qpos, qvel)
        return True

    # -- observations ---------------------------------------------------------------------------------------------

    def _fill_inputs(self) -> None:
        inp, rob, ref = self.inputs, self.robot_state_now, self.reference_now
        np.add(rob.joint_pos, self.joint_offsets, out=inp.joint_pos)
        np.copyto(inp.joint_vel, rob.joint_vel)
        np.copyto(inp.base_quat_wxyz, rob.root_quat)
        np.copyto(inp.base_ang_vel, self._gyro)
        np.copyto(inp.robot_anchor_quat_w, rob.root_quat)  # pelvis anchor: the IMU orientation
        np.copyto(inp.motion_joint_pos, ref.joint_pos)
        np.copyto(inp.motion_joint_vel, ref.joint_vel)
        np.copyto(inp.motion_anchor_quat_w, ref.body_quat[:, self._obs_anchor])
        rows = self.reference.num_ticks[self.clip_ids]
        np.divide(np.minimum(self.ticks, rows - 1), rows, out=inp.phase)  # k / K, held at (K − 1) / K
        if self.cfg.command_input:
            if self.command_source is None:
                raise RuntimeError("env.command_input is on but nothing sets the env's command_source (an AMP task)")
            np.copyto(inp.velocity_command, self.command_source(self))

    def _observe(self) -> tuple[np.ndarray, np.ndarray]:
        """(actor obs, critic obs) of the current state; pushes one frame into the actor's history."""
        self._fill_inputs()
        actor = self._obs_builder.compute(self.inputs)
        if self._skill:
            return np.concatenate([actor, self._onehot()], axis=1), self._critic(self._obs_builder.clean_frame)
        return actor.copy(), self._critic(self._obs_builder.clean_frame)

    def _onehot(self) -> np.ndarray:
        onehot = np.zeros((self.num_envs, self.reference.num_clips), dtype=np.float32)
        onehot[self._env_index, self.clip_ids] = 1.0
        return onehot

    def _critic(self, frame: np.ndarray | None = None) -> np.ndarray:
        """The privileged critic observation of the current state (no noise, no history). Call after
        ``_fill_inputs``. ``frame``: the actor builder's noise-free frame of this very state, when it just computed
        one; without it the critic's own builder computes the terms (leaving the actor's history alone, so the
        final state of finished envs can be observed before their reset)."""
        if frame is None:
            frame = self._critic_builder.compute(self.inputs)
        rob, n = self.robot_state_now, self.num_envs
        rot = self._rot  # pelvis → world; vectors into the pelvis frame are Rᵀ·v
        lin_b = np.einsum("nji,nj->ni", rot, self._root_lin_vel_w)
        rel_b = np.einsum("nji,nbj->nbi", rot, rob.body_pos - rob.root_pos[:, None, :]).reshape(n, -1)
        err_b = np.einsum("nji,nbj->nbi", rot, self._relative_targets() - rob.body_pos).reshape(n, -1)
        parts = [frame, lin_b, rob.root_pos[:, 2:3], rel_b, err_b]
        if self._skill:
            parts.insert(1, self._onehot())
        return np.concatenate(parts, axis=1).astype(np.float32)

    # -- contract and deploy parity -------------------------------------------------------------------------------

    def policy_spec(self, motion: MotionRef | None = None, *, extra: dict | None = None) -> PolicySpec:
        """The PolicySpec to export with (``motion``: the MotionRef of the file written next to the ONNX)."""
        if self._skill:
            raise NotImplementedError(
                "multi-clip policies with a skill input cannot be exported yet: deploy has no skill observation term"
            )
        return PolicySpec(
            robot=RobotContract.from_robot_spec(self.robot),
            obs=self.obs_spec,
            action=self.action_spec,
            control_dt=self.cfg.control_dt,
            physics_dt=self.cfg.physics_dt,
            g1stack_version=__version__,
            motion=motion,
            extra=dict(extra or {}),
        )

    def robot_state(self, env: int):
        """The deploy RobotState of env ``env`` now: encoders (with the env's bias), IMU orientation and gyro."""
        from g1stack.hw_drivers.types import RobotState

        rob = self.robot_state_now
        state = RobotState.allocate(self.robot.joint_names, has_imu=True)
        state.q[:] = rob.joint_pos[env] + self.joint_offsets[env]
        state.dq[:] = rob.joint_vel[env]
        state.imu_quat[:] = rob.root_quat[env]
        state.imu_gyro[:] = self._gyro[env]
        state.has_imu = True
        return state


def _columns(data: np.ndarray, index: np.ndarray) -> np.ndarray:
    """``data[:, index]`` (index: (…) column numbers), as a view when the columns are one contiguous run (the
    tracking model lays each sensor kind out that way), else gathered. Shape: (N, *index.shape)."""
    first = int(index.flat[0])
    if np.array_equal(index.ravel(), np.arange(first, first + index.size)):
        return data[:, first : first + index.size].reshape(data.shape[0], *index.shape)
    return data[:, index]

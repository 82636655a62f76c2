"""ObsBuilder: turns batched state into the policy's observation vector, exactly as the ObsSpec prescribes.

One object serves training (num_envs = 4096, noise on) and deploy (num_envs = 1, noise off). Per ``compute``:

1. every term writes its raw value into one float64 frame, shape (num_envs, frame_dim);
2. + uniform noise of half-width ``noise`` (only when the builder was given an ``rng``);
3. clip each term to ±``clip`` (raw units);
4. × ``scale``;
5. the processed frame (float32) enters a ring buffer of the last ``max_history_length`` frames;
6. the ring buffer is copied into the float32 output in the spec's layout (term_major or frame_major).

All buffers are allocated once; the steady-state path writes into them (the quaternion terms use a few
(num_envs, 3)-sized temporaries). The returned array is the builder's own buffer, overwritten by the next call:
copy it if you keep it.

History after a reset is filled with the first frame computed for those envs (IsaacLab/mjlab behaviour), so a
fresh episode never sees zeros or another episode's frames.
"""

from __future__ import annotations

import numpy as np

from g1stack.contract.compat import obs_term_mismatches
from g1stack.contract.obs_terms import ObsInputs, TermContext, check_inputs, get_term
from g1stack.contract.policy_spec import ObsSpec, PolicySpec


class ObsBuilder:
    """Batched observation builder for one ObsSpec; see the module docstring for the processing steps."""

    def __init__(
        self, obs: ObsSpec, ctx: TermContext, num_envs: int, *, rng: np.random.Generator | None = None
    ) -> None:
        """``rng`` enables the training-time noise; deploy passes none (noise off).

        Raises ContractMismatch for an unknown term or a size that disagrees with the registry.
        """
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        problems = obs_term_mismatches(obs, ctx.num_joints, ctx.num_actions)
        if problems:
            raise problems[0]
        if ctx.default_pos.shape != (ctx.num_joints,):
            raise ValueError(f"default_pos has shape {ctx.default_pos.shape}, expected ({ctx.num_joints},)")
        self.spec = obs
        self.ctx = ctx
        self.num_envs = num_envs
        self._terms = [(get_term(t.name), s) for t, s in zip(obs.terms, obs.frame_slices(), strict=True)]

        frame_dim, history = obs.frame_dim, obs.max_history_length
        self._frame = np.zeros((num_envs, frame_dim), dtype=np.float64)
        self._scale = np.concatenate([t.scale_array() for t in obs.terms])
        self._any_scale = bool(np.any(self._scale != 1.0))
        self._lo = np.concatenate([np.full(t.size, -np.inf if t.clip is None else -t.clip) for t in obs.terms])
        self._hi = -self._lo
        self._any_clip = any(t.clip is not None for t in obs.terms)
        self._half_width = np.concatenate([np.full(t.size, t.noise) for t in obs.terms])
        self._rng = rng
        noisy = rng is not None and bool(np.any(self._half_width > 0.0))
        self._noise = np.empty((num_envs, frame_dim), dtype=np.float64) if noisy else None

        self._ring = np.zeros((history, num_envs, frame_dim), dtype=np.float32)
        self._head = history - 1  # ring slot of the newest frame
        self._pending = np.ones(num_envs, dtype=bool)  # envs whose whole history the next frame fills
        self._any_pending = True
        self._out = np.zeros((num_envs, obs.dim), dtype=np.float32)
        frame_slices = obs.frame_slices()
        self._slots = [(s.age, frame_slices[s.term_index], slice(s.start, s.stop)) for s in obs.layout()]

    @classmethod
    def from_policy(cls, spec: PolicySpec, num_envs: int, *, rng: np.random.Generator | None = None) -> ObsBuilder:
        """Builder for a policy's actor observation (default pose from its robot section)."""
        return cls(spec.obs, TermContext.from_policy(spec), num_envs, rng=rng)

    @property
    def obs_dim(self) -> int:
        return self.spec.dim

    @property
    def out(self) -> np.ndarray:
        """The latest observation (the buffer ``compute`` returns). Shape: (num_envs, obs_dim), float32."""
        return self._out

    @property
    def noise_enabled(self) -> bool:
        return self._noise is not None

    def required_inputs(self) -> frozenset[str]:
        """ObsInputs fields ``compute`` reads."""
        return frozenset(r for term, _ in self._terms for r in term.requires)

    # -- per step -------------------------------------------------------------------------------------------------

    def _process_frame(self, inputs: ObsInputs) -> np.ndarray:
        frame = self._frame
        for term, cols in self._terms:
            check_inputs(inputs, term.requires, self.ctx, self.num_envs, term.name)
            term.fn(inputs, self.ctx, frame[:, cols])
        noise, rng = self._noise, self._rng
        if noise is not None and rng is not None:
            rng.random(out=noise)  # U[0, 1)
            np.multiply(noise, 2.0, out=noise)
            np.subtract(noise, 1.0, out=noise)
            np.multiply(noise, self._half_width, out=noise)  # U[−w, w) per element
            np.add(frame, noise, out=frame)
        if self._any_clip:
            np.clip(frame, self._lo, self._hi, out=frame)
        if self._any_scale:
            np.multiply(frame, self._scale, out=frame)
        return frame

    def _assemble(self) -> np.ndarray:
        history = self._ring.shape[0]
        for age, frame_cols, out_cols in self._slots:
            np.copyto(self._out[:, out_cols], self._ring[(self._head - age) % history][:, frame_cols])
        return self._out

    def compute(self, inputs: ObsInputs) -> np.ndarray:
        """Push the current frame into the history and return the observation.

        Shape: (num_envs, obs_dim), float32 (the builder's buffer; overwritten by the next call).
        """
        frame = self._process_frame(inputs)
        self._head = (self._head + 1) % self._ring.shape[0]
        np.copyto(self._ring[self._head], frame, casting="same_kind")
        if self._any_pending:
            self._ring[:, self._pending] = self._ring[self._head][self._pending]
            self._pending[:] = False
            self._any_pending = False
        return self._assemble()

    def reset(self, env_ids: np.ndarray | slice | None = None, inputs: ObsInputs | None = None) -> np.ndarray | None:
        """Forget the history of ``env_ids`` (all envs if None; int indices or a boolean mask).

        Without ``inputs`` the next ``compute`` fills their whole history with its frame. With ``inputs`` (the
        state right after the reset) it is filled now, the other envs' history is left as it was, and the
        refreshed observation is returned.
        """
        ids = slice(None) if env_ids is None else env_ids
        if inputs is None:
            self._pending[ids] = True
            self._any_pending = bool(self._pending.any())
            return None
        frame = self._process_frame(inputs)
        self._ring[:, ids] = frame[ids].astype(np.float32)
        self._pending[ids] = False
        self._any_pending = bool(self._pending.any())
        return self._assemble()

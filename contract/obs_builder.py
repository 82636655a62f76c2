"""ObsBuilder: turns batched state into the policy's observation vector, exactly as the ObsSpec prescribes.

One object serves training (num_envs = 4096, noise on) and deploy (num_envs = 1, noise off). Per ``compute``:

1. every term writes its raw value into one float64 frame, shape (num_envs, frame_dim);
2. + uniform noise of half-width ``noise`` (only when the builder was given an ``rng``);
3. clip each term to ±``clip`` (raw units);
4. × ``scale``;
5. the processed frame (float32) enters a ring buffer of the last ``max_history_length`` frames;
6. the ring buffer is copied into the float32 output in the spec's layout (term_major or frame_major).

All buffers are allocated once; the steady-state path writes into them (the batched quaternion terms use a few
(num_envs, 3)-sized temporaries; at N = 1 they work on Python floats). The returned array is the builder's own
buffer, overwritten by the next call: copy it if you keep it.

Deploy calls ``compute`` with N = 1 every tick, where each numpy call (~0.4 µs) costs far more than its arithmetic.
So everything that does not change between calls is prepared at construction: the expected input shapes, the
frame column view of every term, the ring slot views, and the gather that assembles the output. The arithmetic is
the same in every case (N = 1 and N = 4096 agree bit for bit).

History after a reset is filled with the first frame computed for those envs (IsaacLab/mjlab behaviour), so a
fresh episode never sees zeros or another episode's frames.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from g1stack.contract.compat import obs_term_mismatches
from g1stack.contract.obs_terms import ObsInputs, TermContext, check_inputs, get_term
from g1stack.contract.policy_spec import ObsSpec, PolicySpec

# The ufunc np.clip dispatches to (np._core.umath in numpy 2, np.core.umath in 1.x): calling it directly gives
# np.clip's exact result without its ~2 µs of Python wrapper. np.clip itself if neither exists.
_umath_clip = getattr(getattr(getattr(np, "_core", None), "umath", None), "clip", None)
if _umath_clip is None:
    try:
        _umath_clip = np.core.umath.clip  # type: ignore[attr-defined]
    except AttributeError:
        _umath_clip = np.clip
_clip: Callable[..., np.ndarray] = _umath_clip


class ObsBuilder:
    """Batched observation builder for one ObsSpec; see the module docstring for the processing steps."""

    def __init__(
        self,
        obs: ObsSpec,
        ctx: TermContext,
        num_envs: int,
        *,
        rng: np.random.Generator | None = None,
        keep_clean_frame: bool = False,
    ) -> None:
        """``rng`` enables the training-time noise; deploy passes none (noise off).

        ``keep_clean_frame``: also keep the current frame processed WITHOUT the noise (clip and scale applied), in
        :attr:`clean_frame` — what a privileged critic reads, without computing every term a second time.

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
        frame_slices = obs.frame_slices()
        self._terms = [(get_term(t.name), s) for t, s in zip(obs.terms, frame_slices, strict=True)]

        frame_dim, history = obs.frame_dim, obs.max_history_length
        self._frame = np.zeros((num_envs, frame_dim), dtype=np.float64)
        # Each term's (fn, frame view): slicing the frame anew costs ~0.25 µs per term per call.
        self._calls = [(term.fn, self._frame[:, cols]) for term, cols in self._terms]
        # Every input read, once, with its expected shape (check_inputs would rebuild the shape for every term and
        # every call); on a mismatch, check_inputs runs term by term to raise its usual message.
        expected: dict[str, tuple[int, ...]] = {}
        for term, _ in self._terms:
            for name in term.requires:
                expected.setdefault(name, ctx.shape_of(name, num_envs))
        self._expected = tuple(expected.items())

        self._scale = np.concatenate([t.scale_array() for t in obs.terms])
        self._any_scale = bool(np.any(self._scale != 1.0))
        self._lo = np.concatenate([np.full(t.size, -np.inf if t.clip is None else -t.clip) for t in obs.terms])
        self._hi = -self._lo
        self._any_clip = any(t.clip is not None for t in obs.terms)
        self._half_width = np.concatenate([np.full(t.size, t.noise) for t in obs.terms])
        self._rng = rng
        noisy = rng is not None and bool(np.any(self._half_width > 0.0))
        self._noise = np.empty((num_envs, frame_dim), dtype=np.float64) if noisy else None
        self._clean = np.zeros((num_envs, frame_dim), dtype=np.float64) if keep_clean_frame else None

        self._out = np.zeros((num_envs, obs.dim), dtype=np.float32)
        if history == 1:
            # One frame of history: the layout is the frame itself (term_major and frame_major coincide), so the
            # ring's only slot *is* the output and nothing needs assembling.
            self._ring = self._out.reshape(1, num_envs, frame_dim)
        else:
            self._ring = np.zeros((history, num_envs, frame_dim), dtype=np.float32)
        self._ring_slots = list(self._ring)  # views, one per slot
        self._head = history - 1  # ring slot of the newest frame
        self._pending = np.ones(num_envs, dtype=bool)  # envs whose whole history the next frame fills
        self._any_pending = True
        self._slots = [(s.age, frame_slices[s.term_index], slice(s.start, s.stop)) for s in obs.layout()]
        # Assembly per head position. N = 1: one gather from the flat ring (ring slot h holds frame columns at
        # h·frame_dim). N > 1: one block copy per (term, age), views prepared.
        self._gather: list[np.ndarray] = []
        self._copies: list[list[tuple[np.ndarray, np.ndarray]]] = []
        if history > 1 and num_envs == 1:
            self._ring_flat = self._ring.reshape(-1)
            self._out_flat = self._out.reshape(-1)
            for head in range(history):
                index = [
                    np.arange(cols.start, cols.stop) + ((head - age) % history) * frame_dim
                    for age, cols, _ in self._slots
                ]
                self._gather.append(np.concatenate(index).astype(np.intp))
        elif history > 1:
            for head in range(history):
                self._copies.append(
                    [
                        (self._ring[(head - age) % history][:, cols], self._out[:, out_cols])
                        for age, cols, out_cols in self._slots
                    ]
                )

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
    def clean_frame(self) -> np.ndarray:
        """The latest frame without noise (clip and scale applied), float64; needs ``keep_clean_frame``.

        Shape: (num_envs, frame_dim). The builder's buffer, overwritten by the next frame.
        """
        if self._clean is None:
            raise ValueError("this ObsBuilder was made without keep_clean_frame=True")
        return self._clean

    @property
    def noise_enabled(self) -> bool:
        return self._noise is not None

    def required_inputs(self) -> frozenset[str]:
        """ObsInputs fields ``compute`` reads."""
        return frozenset(r for term, _ in self._terms for r in term.requires)

    # -- per step -------------------------------------------------------------------------------------------------

    def _check(self, inputs: ObsInputs) -> None:
        for name, shape in self._expected:
            value = getattr(inputs, name)
            if value is None or value.shape != shape:
                for term, _ in self._terms:  # the first term, in order, that cannot run names the problem
                    check_inputs(inputs, term.requires, self.ctx, self.num_envs, term.name)

    def _process_frame(self, inputs: ObsInputs) -> np.ndarray:
        self._check(inputs)
        frame, ctx = self._frame, self.ctx
        for fn, cols in self._calls:
            fn(inputs, ctx, cols)
        clean = self._clean
        if clean is not None:
            clean[...] = frame  # before the noise; processed like the frame below
            if self._any_clip:
                _clip(clean, self._lo, self._hi, out=clean)
            if self._any_scale:
                np.multiply(clean, self._scale, out=clean)
        noise, rng = self._noise, self._rng
        if noise is not None and rng is not None:
            rng.random(out=noise)  # U[0, 1)
            np.multiply(noise, 2.0, out=noise)
            np.subtract(noise, 1.0, out=noise)
            np.multiply(noise, self._half_width, out=noise)  # U[−w, w) per element
            np.add(frame, noise, out=frame)
        if self._any_clip:
            _clip(frame, self._lo, self._hi, out=frame)  # what np.clip(frame, lo, hi, out=frame) runs
        if self._any_scale:
            np.multiply(frame, self._scale, out=frame)
        return frame

    def _assemble(self) -> np.ndarray:
        if self._gather:
            self._ring_flat.take(self._gather[self._head], out=self._out_flat, mode="clip")  # indices are valid
        elif self._copies:
            for src, dst in self._copies[self._head]:
                dst[...] = src
        return self._out  # history 1: the ring slot is the output

    def compute(self, inputs: ObsInputs) -> np.ndarray:
        """Push the current frame into the history and return the observation.

        Shape: (num_envs, obs_dim), float32 (the builder's buffer; overwritten by the next call).
        """
        frame = self._process_frame(inputs)
        head = self._head + 1
        if head == len(self._ring_slots):
            head = 0
        self._head = head
        self._ring_slots[head][...] = frame  # float64 → float32, as np.copyto(casting="same_kind")
        if self._any_pending:
            self._ring[:, self._pending] = self._ring[head][self._pending]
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

"""The command filter in numpy: every command made finite, clipped, rate-limited and torque-capped into the limits.

``CommandFilter.reference`` is the filter (steps 1–5 of the package docstring; docs/deploy/safety.md works the
numbers). It is what runs without numba and when the compiled filter declines a tick, and the reference the
compiled filter (``fast_path.py``, ``kernels.safety_filter``) is tested against, bit for bit. Its constants are the
rows of the fused block (``layout.py``) that the compiled filter reads too.
"""

from __future__ import annotations

import numpy as np

from g1stack.contract.robot_spec import RobotSpec
from g1stack.deploy.safety.config import SafetyConfig
from g1stack.deploy.safety.layout import FusedBlock, command_block
from g1stack.deploy.safety.ufuncs import ONE_BYTE, ZERO_BYTE, clip, max_of
from g1stack.hw_drivers.types import JointCommand, JointLimits, RobotState

STATE_Q_BOUND = 1e3
"""|q| at or beyond this many rad is not a measurement (the filter then damps the joint), rad."""
STATE_DQ_BOUND = 1e4
"""|dq| at or beyond this many rad/s is not a measurement, rad/s."""
KP_EPSILON = 1e-9
"""Position gains at or below this are treated as 0 when the torque cap moves targets, N·m/rad."""


class CommandFilter:
    """The filter's limits, buffers and numpy steps, for one JointLimits (every array in its joint order).

    ``robot``, when given, supplies the default pose used as the first hold target for a joint whose state is
    unusable, and must know every joint. The output lives in the fused block's command rows (``out``).
    """

    def __init__(self, config: SafetyConfig, limits: JointLimits, robot: RobotSpec | None, fused: FusedBlock) -> None:
        self.config = config
        self.joint_names = limits.joint_names
        self.fused = fused
        n = limits.num_joints
        c = config
        lower, upper = np.asarray(limits.lower, dtype=np.float64), np.asarray(limits.upper, dtype=np.float64)
        centre, half = 0.5 * (upper + lower), 0.5 * (upper - lower)
        factor = c.soft_limit_factor if c.soft_limit_enabled else 1.0
        self.soft_lower = np.maximum(centre - factor * half, lower)
        """Position targets are clamped to [soft_lower, soft_upper], rad. Shape: (n,)."""
        self.soft_upper = np.minimum(centre + factor * half, upper)
        effort = np.asarray(limits.effort, dtype=np.float64)
        self.torque_cap = effort * (c.torque_cap_factor if c.torque_cap_enabled else 1.0)
        """|estimated torque| the filter allows, N·m. Shape: (n,)."""
        self._cap_safe = np.maximum(self.torque_cap, 1e-12)  # divisor that is never 0
        self._neg_cap = -self.torque_cap
        kd_damp = np.minimum(c.damping_kd, np.asarray(limits.kd_max, dtype=np.float64))
        if robot is not None:
            missing = [name for name in self.joint_names if name not in robot.joint_names]
            if missing:
                raise ValueError(f"robot {robot.variant!r} has no joints {missing}")
            home = np.array([robot.joint(name).default_pos for name in self.joint_names])
        else:
            home = centre.copy()
        self._home = np.clip(home, self.soft_lower, self.soft_upper)

        # The command is the (5, n) block of the fused array's COMMAND rows: clips of every field are then one numpy
        # call. The MEASURED rows below it hold the measured q and dq, so that one comparison screens the command
        # and the state, and one subtraction gives both q* − q and dq* − dq (see reference).
        self.block = fused.command
        self.out = JointCommand(self.joint_names, fused.q_target, fused.dq_target, fused.kp, fused.kd, fused.tau)
        """The filtered command: views of the command rows, overwritten by every call."""
        self._work_abs = np.zeros((7, n))
        self._work_ok = np.zeros((7, n), dtype=bool)
        # |x| < bound: inf for the command (= finite), the "usable measurement" bounds for q and dq.
        fused.bounds[...] = np.concatenate(
            [np.full((5, n), np.inf), np.full((1, n), STATE_Q_BOUND), np.full((1, n), STATE_DQ_BOUND)]
        )
        self._error = np.zeros((2, n))  # q* − q, dq* − dq
        self._terms = np.zeros((2, n))  # P = kp·(q* − q), D = kd·(dq* − dq)
        self._terms_rows = tuple(self._terms)
        fused.soft_low[...] = np.stack([self.soft_lower, -limits.velocity, np.zeros(n), np.zeros(n), self._neg_cap])
        fused.soft_high[...] = np.stack(
            [self.soft_upper, limits.velocity, limits.kp_max, limits.kd_max, self.torque_cap]
        )
        fused.hard_low[...] = np.stack([lower, -limits.velocity, np.zeros(n), np.zeros(n), -effort])
        fused.hard_high[...] = np.stack([upper, limits.velocity, limits.kp_max, limits.kd_max, effort])
        fused.rate[...] = c.max_target_rate  # the rate as an array: cheaper than a scalar operand
        fused.torque_cap[...] = self.torque_cap
        # Every soft bound lies inside its hard bound (true unless the limits are inconsistent): then, when the
        # torque cap did not act, the final clip to the hard limits cannot change anything and is skipped (steps
        # 2–3 only select values between bounds and the previous target, which is itself inside the soft limits).
        self.soft_in_hard = bool(
            np.all(fused.soft_low >= fused.hard_low)
            and np.all(fused.soft_high <= fused.hard_high)
            and np.all(fused.soft_low <= fused.soft_high)
        )
        self._src_rows: tuple[np.ndarray, ...] | None = None  # the latest command's fields (see source_block)
        self._src_block: np.ndarray | None = None
        self._fallback = np.zeros((5, n))  # row 0 refreshed with the previous target before use
        self._fallback[3] = kd_damp
        self._finite5 = np.zeros((5, n), dtype=bool)
        self._prev = fused.prev_target  # previous filtered target, rad
        self._prev[...] = self._home
        self.have_prev = False
        """Whether the previous target is set (by ``init_prev``, or by a filtered command)."""
        self._win_lo, self._win_hi = np.zeros(n), np.zeros(n)  # rate window, rad
        self._t = [np.zeros(n) for _ in range(6)]  # scratch
        self._m = [np.zeros(n, dtype=bool) for _ in range(3)]
        self._qm, self._dqm = np.zeros(n), np.zeros(n)

        self.damping = JointCommand.damping(self.joint_names, kd_damp)
        """The DAMP command: kp = 0, dq* = 0, τ = 0, kd = damping_kd (≤ kd_max)."""
        np.clip(0.0, lower, upper, out=self.damping.q)  # irrelevant with kp = 0; kept inside the range
        self.stats = {"torque_capped": 0, "sanitized": 0}
        """Filter interventions since construction, counted per command (telemetry)."""

    def init_prev(self, state: RobotState) -> None:
        """Start the rate limit from ``state.q`` (the home pose where it is unusable), clipped to the soft limits."""
        q = state.q
        ok = np.isfinite(q) & (np.abs(q) < STATE_Q_BOUND)
        np.copyto(self._prev, np.clip(np.where(ok, q, self._home), self.soft_lower, self.soft_upper))
        self.have_prev = True

    def source_block(self, cmd: JointCommand) -> np.ndarray | None:
        """The (5, n) float64 array whose rows are ``cmd``'s q, dq, kp, kd, tau, in that order, or None.

        Checked once per command object (its field arrays are remembered, by identity, with the answer).
        """
        rows = self._src_rows
        if (
            rows is not None
            and cmd.q is rows[0]
            and cmd.dq is rows[1]
            and cmd.kp is rows[2]
            and cmd.kd is rows[3]
            and cmd.tau is rows[4]
        ):
            return self._src_block
        fields = (cmd.q, cmd.dq, cmd.kp, cmd.kd, cmd.tau)
        block = command_block(fields, self.block.shape)
        self._src_rows, self._src_block = fields, block
        return block

    def copy_in(self, cmd: JointCommand) -> None:
        """Copy ``cmd``'s fields into the command rows, one row each (for a command that is not one block)."""
        f = self.fused
        f.q_target[...] = cmd.q
        f.dq_target[...] = cmd.dq
        f.kp[...] = cmd.kp
        f.kd[...] = cmd.kd
        f.tau[...] = cmd.tau

    def reference(self, cmd: JointCommand, state: RobotState) -> JointCommand:
        """``SafetyLayer.filter`` in numpy (without numba, when the compiled path declines, and as the tests'
        reference). ``cmd`` and ``state`` in the layer's joint order; the result is ``out``."""
        c, block, out, fused = self.config, self.block, self.out, self.fused
        if not self.have_prev:
            self.init_prev(state)

        # 1. Copy in (one copy when the command's fields are the rows of one block, as the runtime's are), and the
        # measured state below it.
        source = self.source_block(cmd)
        if source is not None:
            block[...] = source
        else:
            self.copy_in(cmd)
        fused.q_measured[...] = state.q
        fused.dq_measured[...] = state.dq
        # Screen, one comparison: every command field finite (|x| < inf) and the state usable (|q| < 1000 rad,
        # |dq| < 10⁴ rad/s; NaN compares False). Otherwise the exact steps below decide what to replace.
        np.abs(fused.work, out=self._work_abs)
        np.less(self._work_abs, fused.bounds, out=self._work_ok)
        if self._work_ok.tobytes().strip(ONE_BYTE):
            self._sanitize(state)

        # 2. One clip: soft position limits, velocity, gains, feed-forward within the cap.
        clip(block, fused.soft_low, fused.soft_high, block)
        q_t, kp, kd, tau = out.q, out.kp, out.kd, out.tau

        # 3. Rate limit against the previous filtered target. q* is already inside the soft limits and so is the
        # previous target, so clipping into [prev − r, prev + r] cannot leave them.
        if c.rate_limit_enabled:
            np.subtract(self._prev, fused.rate, out=self._win_lo)
            np.add(self._prev, fused.rate, out=self._win_hi)
            clip(q_t, self._win_lo, self._win_hi, q_t)

        # 4. Torque cap on τ̂ = kp·(q* − q) + kd·(dq* − dq) + τ. Fast path: nothing to do when every joint is within.
        # The position and velocity terms are computed together on (2, n) rows of the fused array.
        capped = False
        if c.torque_cap_enabled:
            t4, changed = self._t[4], self._m[2]
            p_term, d_term = self._terms_rows
            np.subtract(fused.targets, fused.measured, out=self._error)
            np.multiply(fused.gains, self._error, out=self._terms)  # P = kp·(q* − q), D = kd·(dq* − dq)
            np.add(p_term, d_term, out=t4)
            np.add(t4, tau, out=t4)
            np.abs(t4, out=t4)
            np.greater(t4, self.torque_cap, out=changed)
            if changed.tobytes().strip(ZERO_BYTE):
                capped = True
                self.stats["torque_capped"] += 1
                self._cap(q_t, kp, kd, tau, fused.q_measured, d_term)

        # 5. Final clip to the hard limits: whatever happened above, nothing beyond them leaves. Without the torque
        # cap's arithmetic every value is already inside the soft limits, which lie inside the hard ones
        # (soft_in_hard), so the clip would return its input unchanged.
        if capped or not self.soft_in_hard:
            clip(block, fused.hard_low, fused.hard_high, block)
        self._prev[...] = q_t
        return out

    def _sanitize(self, state: RobotState) -> None:
        """The exact steps 0 and 1 when the screen failed: replace non-finite command fields; find joints whose
        measurement is unusable, damp them, and put their held target and dq = 0 in the state rows (what the torque
        estimate uses for them)."""
        block, t0, t1 = self.block, self._t[0], self._t[1]
        finite = self._finite5
        np.isfinite(block, out=finite)
        if np.count_nonzero(finite) != finite.size:
            np.copyto(self._fallback[0], self._prev)
            np.logical_not(finite, out=finite)
            np.copyto(block, self._fallback, where=finite)
            self.stats["sanitized"] += 1
        # Measured state: max |q| below the bound (maximum.reduce propagates NaN, which fails the test).
        qm, dqm = state.q, state.dq
        np.abs(qm, out=t0)
        np.abs(dqm, out=t1)
        state_ok = max_of(t0) < STATE_Q_BOUND and max_of(t1) < STATE_DQ_BOUND
        if not state_ok:
            state_ok = self._mask_unusable(qm, dqm)
            if not state_ok:
                self.fused.q_measured[...] = self._qm
                self.fused.dq_measured[...] = self._dqm
                np.copyto(self._fallback[0], self._prev)
                np.copyto(block, self._fallback, where=self._m[0])  # unusable joints: pure damping, hold the target

    def _mask_unusable(self, qm: np.ndarray, dqm: np.ndarray) -> bool:
        """Slow path: mark joints with a non-finite or absurd measurement in ``self._m[0]``; True if there are none.

        For the torque estimate, unusable joints sit at the held target with dq = 0 (``self._qm`` / ``self._dqm``).
        """
        bad, tmp, t = self._m[0], self._m[1], self._t[0]
        np.abs(qm, out=t)
        np.less(t, STATE_Q_BOUND, out=bad)  # NaN compares False
        np.abs(dqm, out=t)
        np.less(t, STATE_DQ_BOUND, out=tmp)
        np.logical_and(bad, tmp, out=bad)
        np.logical_not(bad, out=bad)
        if not np.count_nonzero(bad):
            return True
        np.copyto(self._qm, qm)
        np.copyto(self._qm, self._prev, where=bad)
        np.copyto(self._dqm, dqm)
        np.copyto(self._dqm, 0.0, where=bad)
        return False

    def _cap(
        self, q_t: np.ndarray, kp: np.ndarray, kd: np.ndarray, tau: np.ndarray, qm: np.ndarray, d: np.ndarray
    ) -> None:
        """The slow path of the torque cap (``d`` holds D = kd·(dq* − dq) on entry). See docs/deploy/safety.md."""
        cap, t = self.torque_cap, self._t
        s, lo, hi, e = t[1], t[4], t[5], t[0]
        kp_pos, changed = self._m[1], self._m[2]
        # a. |D| ≤ cap: kd ← kd·min(1, cap / |D|). The motor would saturate at this torque anyway.
        np.abs(d, out=s)
        np.maximum(s, self._cap_safe, out=s)
        np.divide(cap, s, out=s)
        np.multiply(kd, s, out=kd)
        np.multiply(d, s, out=d)
        # b. |D + τ| ≤ cap: τ clipped into [−cap − D, cap − D] (an interval holding 0: τ only shrinks towards 0).
        np.subtract(self._neg_cap, d, out=lo)
        np.subtract(cap, d, out=hi)
        self._hold_zero(lo, hi)
        clip(tau, lo, hi, tau)
        np.add(d, tau, out=d)  # R = D + τ, |R| ≤ cap
        # c. The position term may use P ∈ [−cap − R, cap − R] (holds 0): q* ∈ [q + lo/kp, q + hi/kp] for kp > 0.
        np.subtract(self._neg_cap, d, out=lo)
        np.subtract(cap, d, out=hi)
        self._hold_zero(lo, hi)
        # A kp at or below KP_EPSILON counts as 0 here (an unbounded interval): dividing by it could overflow.
        np.greater(kp, KP_EPSILON, out=kp_pos)
        s.fill(-np.inf)
        np.divide(lo, kp, out=s, where=kp_pos)
        np.add(s, qm, out=s)
        np.maximum(q_t, s, out=q_t)
        s.fill(np.inf)
        np.divide(hi, kp, out=s, where=kp_pos)
        np.add(s, qm, out=s)
        np.minimum(q_t, s, out=q_t)
        # … but never out of the soft limits or the rate window: where q itself is outside them, q* stops at the edge.
        if self.config.rate_limit_enabled:
            np.maximum(self._win_lo, self.soft_lower, out=self._win_lo)
            np.minimum(self._win_hi, self.soft_upper, out=self._win_hi)
            clip(q_t, self._win_lo, self._win_hi, q_t)
        else:
            clip(q_t, self.soft_lower, self.soft_upper, q_t)
        # d. Where the window kept q* too far from q, lower kp: kp ← P_allowed / (q* − q) (≤ kp, same sign).
        np.subtract(q_t, qm, out=e)
        np.multiply(kp, e, out=s)
        clip(s, lo, hi, lo)
        np.not_equal(s, lo, out=changed)
        if np.count_nonzero(changed):
            np.divide(lo, e, out=kp, where=changed)  # e ≠ 0 there: P = 0 is always allowed

    @staticmethod
    def _hold_zero(lo: np.ndarray, hi: np.ndarray) -> None:
        """Widen [lo, hi] to contain 0. It does mathematically (|D| ≤ cap, |R| ≤ cap); rounding can put an end a few
        ulp past 0 when |R| equals the cap, and then P = 0 (q* = q) would look out of bounds."""
        np.minimum(lo, 0.0, out=lo)
        np.maximum(hi, 0.0, out=hi)

"""The safety layer: independent of the policy, between every command and the backend.

Two jobs, both once per policy tick, both on buffers allocated at construction:

``check(state, obs, action)`` → SafetyVerdict. Triggers, each with an enable flag, a threshold and an action
(DAMP or ESTOP) in SafetyConfig. A trigger fires when its value *reaches* the threshold (≥; ≤ for a minimum):

==================  =========================================================================================
trigger             fires when
==================  =========================================================================================
``nonfinite``       NaN/Inf in the state (q, dq, and the IMU when ``has_imu``), the observation or the raw action
``stale``           the state is ``stale_max_age_ms`` old, or ``seq`` (or ``device_tick``) has not advanced for
                    ``stale_max_repeats`` consecutive checks
``bus``             ``state.healthy`` is False for ``bus_max_unhealthy_ticks`` consecutive checks, or any joint
                    reports a fault listed in ``bus_immediate_faults`` (DISCONNECTED by default)
``motor_error``     any joint's ``motor_error`` has a bit of ``motor_error_mask`` set
``temperature``     any motor reports ``max_temperature_c`` or more (NaN = not reported, ignored)
``joint_limit``     a measured joint is ``joint_limit_margin`` or more beyond its hard range
``fall``            the tilt from the IMU's projected gravity reaches ``fall_max_tilt``, or the pelvis height given
                    to ``check`` drops to ``fall_min_height``
``action_limit``    a raw action element reaches ``max_abs_action`` in magnitude (a runaway policy)
==================  =========================================================================================

Three more triggers need more than one state and are evaluated on the policy tick by ``deploy.monitors``
(``LOOP_TRIGGERS``, configured here like the others): ``writer`` (the command writer's heartbeat is
``writer_max_gap_ms`` old), ``overrun`` (``overrun_max_late`` of the last ``overrun_window`` ticks overran) and
``frozen_encoder`` (a joint commanded to move reads a bit-identical position ``frozen_encoder_ticks`` times).

When several fire in one tick the verdict reports the most severe action (ESTOP over DAMP) and, among equals, the
first in the table; ``verdict.fired`` marks all of them. The caller sends ``damping_command()`` (DAMP) or latches
an emergency stop (ESTOP) in the same tick, so a trigger acts within one policy period.

``filter(cmd, state)`` → JointCommand in its own buffer, in this order (docs/deploy/safety.md works the numbers):

1. non-finite fields are replaced (q* → the previous filtered target, dq* → 0, kp → 0, kd → ``damping_kd``,
   τ → 0); joints whose *measured* q or dq is non-finite or absurd (|q| ≥ 1000 rad, |dq| ≥ 10⁴ rad/s) get pure
   damping (kp = 0, kd = ``damping_kd``);
2. one clip: q* to the soft limits, |dq*| to the velocity limit, kp to [0, kp_max], kd to [0, kd_max], |τ| to the cap;
3. rate limit: |q*ₖ − q*ₖ₋₁| ≤ ``max_target_rate`` against the previous *filtered* target;
4. torque cap on the estimate τ̂ = kp·(q* − q) + kd·(dq* − dq) + τ (cap = ``torque_cap_factor``·effort): scale kd
   down until |kd·(dq* − dq)| ≤ cap, shrink τ towards 0, move q* towards q (staying inside the soft and rate
   windows), and where that is not enough reduce kp;
5. a final clip of every field to the hard JointLimits, so nothing beyond the limits can leave.

All arrays are in the JointLimits' (the backend's) joint order.

The package, one responsibility per module (each check and the filter exists in numpy, the readable reference, and
compiled; tests/deploy/test_kernels.py compares the two bit for bit):

=================  ================================================================================================
``config``         SafetyConfig: every limit and trigger, validated at construction
``verdict``        SafetyAction, Trigger (and the trigger tuples), SafetyVerdict
``triggers``       the exact checks, in table order, with their messages; the seq / tick / health counters
``screen``         the numpy screen: proves no trigger can fire on the healthy tick, else hands it to the exact checks
``filter``         the numpy command filter (steps 1–5 above)
``fast_path``      the compiled screen, filter and fused screen + filter (``deploy.kernels``)
``layout``         the one (40, n) block the kernels take, by named rows; recognising a command that is one block
``ufuncs``         numpy calls without numpy's Python dispatch
``layer``          SafetyLayer, which wires them together in the per-tick order
=================  ================================================================================================
"""

from g1stack.deploy.safety.config import SafetyConfig
from g1stack.deploy.safety.filter import KP_EPSILON, STATE_DQ_BOUND, STATE_Q_BOUND
from g1stack.deploy.safety.layer import SafetyLayer
from g1stack.deploy.safety.layout import command_block
from g1stack.deploy.safety.verdict import (
    LOOP_TRIGGERS,
    STATE_TRIGGERS,
    TRIGGERS,
    SafetyAction,
    SafetyVerdict,
    Trigger,
)

__all__ = [
    "KP_EPSILON",
    "LOOP_TRIGGERS",
    "STATE_DQ_BOUND",
    "STATE_Q_BOUND",
    "STATE_TRIGGERS",
    "TRIGGERS",
    "SafetyAction",
    "SafetyConfig",
    "SafetyLayer",
    "SafetyVerdict",
    "Trigger",
    "command_block",
]

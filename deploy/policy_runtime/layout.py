"""The runtime's float64 inputs buffer and motion row, laid out by name: where each ObsInputs field sits.

One buffer holds every float64 ObsInputs field of the one robot (N = 1); ``deploy.kernels.observation`` fills it in
one call and the ObsBuilder path reads column views of it::

    inputs:     [q J | dq J | base quat 4 | gyro 3 | velocity command 3 | motion row W | torso anchor quat 4]
    motion row: [joint_pos J | joint_vel J | anchor position 3 | anchor orientation 4 | phase 1 | tabulated …]

The motion row is one row of the motion table (``motion_table.build_motion_table``), copied in each tick; its tail
holds the raw per-tick values of the policy's "tabulated" terms (``tabulated_columns``). Each offset below is the
previous one plus the previous field's size, so no offset is written as a bare number.
"""

from __future__ import annotations

from dataclasses import dataclass

from g1stack.contract.obs_terms import OBS_TERMS
from g1stack.contract.policy_spec import ObsSpec

QUAT_SIZE = 4
"""Floats of a (w, x, y, z) quaternion."""
VEC3_SIZE = 3
"""Floats of a 3-vector: the gyro (rad/s), the velocity command (vx m/s, vy m/s, yaw rate rad/s), a position (m)."""
PHASE_SIZE = 1
"""Floats of the motion phase (tick / num_ticks)."""


@dataclass(frozen=True)
class MotionRowLayout:
    """Columns of one motion-table row, for a policy of ``num_joints`` joints (float64)."""

    num_joints: int
    """J, the policy's joints."""

    @property
    def joint_pos(self) -> int:
        """Reference joint positions, rad: J columns."""
        return 0

    @property
    def joint_vel(self) -> int:
        """Reference joint velocities, rad/s: J columns."""
        return self.joint_pos + self.num_joints

    @property
    def anchor_pos_w(self) -> int:
        """Reference anchor position in the world, m: 3 columns."""
        return self.joint_vel + self.num_joints

    @property
    def anchor_quat_w(self) -> int:
        """Reference anchor orientation in the world, (w, x, y, z): 4 columns."""
        return self.anchor_pos_w + VEC3_SIZE

    @property
    def phase(self) -> int:
        """Motion phase k / K: 1 column."""
        return self.anchor_quat_w + QUAT_SIZE

    @property
    def tabulated(self) -> int:
        """First column of the tabulated terms' values: the width of the motion inputs alone (2J + 8)."""
        return self.phase + PHASE_SIZE


@dataclass(frozen=True)
class InputsLayout:
    """Offsets in the runtime's float64 inputs buffer, for ``num_joints`` joints and a motion row ``motion_width``
    wide (``tabulated_columns``' width)."""

    num_joints: int
    """J, the policy's joints."""
    motion_width: int
    """W, the motion row's columns."""

    @property
    def joint_pos(self) -> int:
        """Measured joint positions q, rad, policy order: J floats."""
        return 0

    @property
    def joint_vel(self) -> int:
        """Measured joint velocities dq, rad/s: J floats."""
        return self.joint_pos + self.num_joints

    @property
    def base_quat_wxyz(self) -> int:
        """The IMU orientation, (w, x, y, z): 4 floats."""
        return self.joint_vel + self.num_joints

    @property
    def base_ang_vel(self) -> int:
        """The IMU angular velocity, rad/s: 3 floats."""
        return self.base_quat_wxyz + QUAT_SIZE

    @property
    def velocity_command(self) -> int:
        """The commanded (vx m/s, vy m/s, yaw rate rad/s): 3 floats."""
        return self.base_ang_vel + VEC3_SIZE

    @property
    def motion(self) -> int:
        """Start of the motion row (``MotionRowLayout``): W floats."""
        return self.velocity_command + VEC3_SIZE

    @property
    def torso_anchor_quat_w(self) -> int:
        """The torso's orientation (a torso anchor: the IMU's carried up the waist), (w, x, y, z): the last 4."""
        return self.motion + self.motion_width

    @property
    def size(self) -> int:
        """Floats in the whole buffer."""
        return self.torso_anchor_quat_w + QUAT_SIZE

    @property
    def row(self) -> MotionRowLayout:
        """The motion row's own columns (relative to ``motion``)."""
        return MotionRowLayout(self.num_joints)


def input_layout(j: int, width: int) -> dict[str, int]:
    """Offset of each float64 ObsInputs field in the runtime's inputs buffer (``width``: the motion row's).

    The buffer, the layout kernels.observation fills: [q J | dq J | quat 4 | gyro 3 | velocity 3 | motion row W |
    torso anchor 4]; the motion row: joint_pos J, joint_vel J, anchor position 3, anchor orientation 4, phase 1, then
    the raw values of the policy's tabulated terms (``tabulated_columns``). ``robot_anchor_quat_w`` is the IMU's
    slot for a pelvis anchor, the last 4 for a torso anchor.
    """
    layout = InputsLayout(j, width)
    m, row = layout.motion, layout.row
    return {
        "joint_pos": layout.joint_pos,
        "joint_vel": layout.joint_vel,
        "base_quat_wxyz": layout.base_quat_wxyz,
        "base_ang_vel": layout.base_ang_vel,
        "velocity_command": layout.velocity_command,
        "motion_joint_pos": m + row.joint_pos,
        "motion_joint_vel": m + row.joint_vel,
        "motion_anchor_pos_w": m + row.anchor_pos_w,
        "motion_anchor_quat_w": m + row.anchor_quat_w,
        "phase": m + row.phase,
        "torso_anchor_quat_w": layout.torso_anchor_quat_w,
    }


def tabulated_columns(obs: ObsSpec, j: int, a: int) -> tuple[dict[str, int], int]:
    """Column in the motion row of each of ``obs``'s terms whose compiled form is "tabulated" (its raw value for
    each tick, computed at load by the term's own function: ``motion_table.tabulate``), after the 2J + 8 motion
    inputs; and the motion row's width."""
    columns: dict[str, int] = {}
    col = MotionRowLayout(j).tabulated
    for term in obs.terms:
        known = OBS_TERMS.get(term.name)
        if known is None:
            continue
        form = known.compiled
        if form is not None and form.op == "tabulated" and term.name not in columns:
            columns[term.name] = col
            col += known.size_for(j, a)
    return columns, col

"""g1stack.contract: the observation/action contract and the robot constants.

numpy + the standard library only: this package is imported by training (batched, shape ``[N, …]``) and
by the deploy daemon on the robot (N = 1) alike, so nothing heavier may enter it.
"""

from g1stack.contract.g1_constants import G1_JOINT_NAMES_SDK_ORDER, g1_robot_spec, g1_variants
from g1stack.contract.robot_spec import JointSpec, RobotSpec

__all__ = ["G1_JOINT_NAMES_SDK_ORDER", "JointSpec", "RobotSpec", "g1_robot_spec", "g1_variants"]

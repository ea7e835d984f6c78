"""ROS-free robot layer: dual-arm Baxter model, trajectory IK and computed-torque control.

- :mod:`symlearn_ros.robot.model`: :class:`DualArmModel` (URDF + config, FK,
  Jacobians, M, h, RNEA per arm);
- :mod:`symlearn_ros.robot.ik`: :class:`ArmIK` for Cartesian position
  trajectories with the orientation held as a secondary task;
- :mod:`symlearn_ros.robot.computed_torque`: :class:`JointReference` and
  :class:`ComputedTorqueController`.
"""

from symlearn_ros.robot.computed_torque import ComputedTorqueController, JointReference, TrajectoryLimitError
from symlearn_ros.robot.ik import ArmIK, IKError, IKResult
from symlearn_ros.robot.model import (
    ARMS,
    JOINT_MIRROR_SIGNS,
    ArmConfig,
    Box,
    DualArmModel,
    Table,
    find_robot_dir,
)

__all__ = [
    "ARMS",
    "JOINT_MIRROR_SIGNS",
    "ArmConfig",
    "ArmIK",
    "Box",
    "ComputedTorqueController",
    "DualArmModel",
    "IKError",
    "IKResult",
    "JointReference",
    "Table",
    "TrajectoryLimitError",
    "find_robot_dir",
]

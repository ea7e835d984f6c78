"""Gripper commands on ``/<arm>/gripper_command``: open or close at a given sim time.

A command is a ``trajectory_msgs/JointTrajectory`` of the one joint
``<arm>_gripper`` with one point, as a ``joint_trajectory_controller`` of a
gripper takes it: position :data:`GRIPPER_CLOSED` (close on what lies there)
or :data:`GRIPPER_OPEN`, reached at ``header.stamp + time_from_start`` (a zero
stamp: at once). The time is what makes a grasp reproducible: the executor
sends the close of a rollout when it plans it, for the rollout's start time,
and the simulator applies it at the step of that time, not when the message
arrives (see :class:`~symlearn_ros.nodes.sim_bridge_node.StepEvents`).
"""

from __future__ import annotations

from builtin_interfaces.msg import Duration, Time
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from symlearn_ros.nodes.common import time_to_ns

#: The gripper joint's positions: closed (pinching what lies under it) and open.
GRIPPER_CLOSED, GRIPPER_OPEN = 0.0, 1.0


def gripper_command(arm: str, open_: bool, at: Time) -> JointTrajectory:
    """The command opening (``open_``) or closing ``arm``'s gripper at sim time ``at`` (zero: at once)."""
    msg = JointTrajectory(joint_names=[f"{arm}_gripper"])
    msg.header.stamp = at
    msg.points = [
        JointTrajectoryPoint(positions=[GRIPPER_OPEN if open_ else GRIPPER_CLOSED], time_from_start=Duration())
    ]
    return msg


def read_gripper_command(arm: str, msg: JointTrajectory) -> tuple[bool, int]:
    """``(open, due)`` of a command for ``arm``'s gripper: whether it opens, and its time [ns] (0: at once).

    Raises
    ------
    ValueError
        If it is not one point of the joint ``<arm>_gripper``.
    """
    if list(msg.joint_names) != [f"{arm}_gripper"] or len(msg.points) != 1 or len(msg.points[0].positions) != 1:
        raise ValueError(f"a gripper command is one point of the joint {arm}_gripper")
    point = msg.points[0]
    stamp_ns = time_to_ns(msg.header.stamp)
    offset_ns = time_to_ns(point.time_from_start)
    return point.positions[0] > 0.5 * (GRIPPER_CLOSED + GRIPPER_OPEN), stamp_ns + offset_ns if stamp_ns else 0

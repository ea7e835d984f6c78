"""robot_state_publisher: /tf from /joint_states by Pinocchio's forward kinematics, /tf_static from the URDF.

What ROS's robot_state_publisher does, for the robot description the other
nodes load: every fixed joint of the URDF (the torso, the grippers' tips, the
table, ``base`` -> ``camera_link`` -> ``camera_optical_frame`` with the REP 103
optical axes) once on ``/tf_static`` (transient local, as tf2's static
broadcaster offers it), and the 14 arm joints on ``/tf`` from the newest
``/joint_states`` at ``publish_frequency`` Hz of sim time, stamped with that
joint state's stamp. Messages are ``tf2_msgs/msg/TFMessage``, the standard type.

A node of its own rather than a part of ``sim_bridge``: TF is the robot
description's business, not the simulator's, so the frames are there for any
source of ``/joint_states`` (this simulator, the real arms' driver, a bag played
back), as with ROS's node; and the simulator's lockstep loop, which the arm
executors wait on every 2 ms, keeps no forward kinematics and no TF messages
on its path. On a full ROS 2 install ROS's own robot_state_publisher, fed the
same URDF, publishes the same frames.
"""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import TransformStamped
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from tf2_msgs.msg import TFMessage

from symlearn_ros.nodes.cdr import JointStateCodec
from symlearn_ros.nodes.common import CONTROL_SUB_QOS, Param, declare_parameters, ns_to_time, run_node
from symlearn_ros.nodes.rt_loop import FastTake, RtLoopNode
from symlearn_ros.robot.link_transforms import LinkTransform, LinkTransforms
from symlearn_ros.robot.model import DualArmModel, find_robot_dir

PARAMS = [
    Param(
        "publish_frequency",
        50.0,
        "rate of /tf [Hz of sim time] (the joint states come at the control rate)",
        range=(0.1, 1000.0),
    ),
    Param("robot_dir", "", "folder with baxter_dual_arm.urdf/.yaml (default: installed share/symlearn_ros/urdf)"),
]

#: tf2_ros's profiles: /tf_static latched (depth 1, transient local), /tf a reliable stream (depth 100).
TF_STATIC_QOS = QoSProfile(
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
    history=HistoryPolicy.KEEP_LAST,
)
TF_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)


def tf_message(transforms: list[LinkTransform], stamp: Time) -> TFMessage:
    """A TFMessage of ``transforms``, each stamped ``stamp``."""
    msg = TFMessage()
    for t in transforms:
        out = TransformStamped(child_frame_id=t.child)
        out.header.stamp, out.header.frame_id = stamp, t.parent
        out.transform.translation.x, out.transform.translation.y, out.transform.translation.z = (
            float(v) for v in t.translation
        )
        r = out.transform.rotation
        r.x, r.y, r.z, r.w = (float(v) for v in t.rotation)
        msg.transforms.append(out)
    return msg


class RobotStatePublisher(RtLoopNode):
    """TF of the dual-arm robot (see module docstring)."""

    def __init__(self) -> None:
        super().__init__("robot_state_publisher")
        self.p = declare_parameters(self, PARAMS)
        model = DualArmModel(find_robot_dir(self.p["robot_dir"] or None))
        self.tree = LinkTransforms(model)
        self.joint_names = list(model.joint_names)
        self.pub_static = self.create_publisher(TFMessage, "/tf_static", TF_STATIC_QOS)
        self.pub_static.publish(tf_message(self.tree.static(), Time()))
        self._create_rt_node()
        self.pub_tf = self.rt_node.create_publisher(TFMessage, "/tf", TF_QOS)
        sub = self.rt_node.create_subscription(JointState, "/joint_states", lambda _m: None, CONTROL_SUB_QOS, raw=True)
        self.fast = FastTake(self.rt_node, [sub])
        self.codec = JointStateCodec(self.joint_names)
        self._start_loop("tf_loop")
        self.get_logger().info(
            f"/tf_static: {len(self.tree.fixed_joints)} fixed joints; /tf: {len(self.tree.moving_joints)} arm joints "
            f"at {self.p['publish_frequency']:g} Hz of sim time"
        )

    def _positions(self, names: list[str], position: np.ndarray) -> np.ndarray | None:
        """The 14 arm joint positions in model order, or None (logged) if the message lacks one."""
        if names is self.codec.names:
            return position
        index = {n: i for i, n in enumerate(names)}
        missing = [n for n in self.joint_names if n not in index]
        if missing or position.size != len(names):
            self.get_logger().error(
                f"/joint_states lacks the joints {missing} or their positions: no /tf", throttle_duration_sec=5.0
            )
            return None
        return position[[index[n] for n in self.joint_names]]

    def _run_loop(self) -> None:
        period = 1.0 / self.p["publish_frequency"]
        next_t = -np.inf
        while self.running:
            taken = self.fast.take(0.1)
            if not taken:
                continue
            stamp_ns, names, position, _ = self.codec.decode(taken[-1][1])  # only the newest state is published
            t = stamp_ns * 1e-9
            if t < next_t - period:  # the clock went back (the simulator restarted)
                next_t = -np.inf
            if t + 1e-9 < next_t:
                continue
            q = self._positions(names, position)
            if q is None or not np.all(np.isfinite(q)):
                continue
            self.pub_tf.publish(tf_message(self.tree.moving(q), ns_to_time(stamp_ns)))
            next_t = t + period


def main(argv: list[str] | None = None) -> int:
    """Entry point (``ros2 run symlearn_ros robot_state_publisher``)."""
    return run_node(RobotStatePublisher, "robot_state_publisher", __doc__, PARAMS, argv)


if __name__ == "__main__":
    raise SystemExit(main())

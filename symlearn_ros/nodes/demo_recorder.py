"""demo_recorder: records kinesthetic demonstrations from /joint_states.

Services ``~/start`` and ``~/stop`` (std_srvs/Trigger) bracket one
demonstration of the task named by the parameter ``task``. Every message in
between of ``/joint_states``, ``/tf``, ``/tf_static`` and
``/robot_description`` goes into a rosbag2 bag (MCAP storage) exactly as it
arrived, so that the bag can be shown on its own; the latched two are
received as their publishers keep them (transient local) and recorded with
the QoS those publishers offer. On stop, the motion is cut from the rest
around it by the end-effector speed and resampled at ``sample_rate``
(:mod:`symlearn_ros.demo_motion`, as ``symlearn demo import`` does), both
end-effector paths are computed by forward kinematics and saved as the
arrays the learner reads (``<data_dir>/demos/<task>_<NNN>/``): the same
motion gives the same arrays whenever the recording started and stopped.
``~/list`` (ListDemos) and ``~/delete`` (DeleteDemo) manage them, and
``~/get`` (GetDemo) serves one's arrays to a learner on any host
(:mod:`symlearn_ros.nodes.demo_source`); ``~/demo_paths``
(visualization_msgs/MarkerArray, latched) shows the recorded paths in RViz.

With several robots (``robots``: their namespaces, set by ``symlearn up --robots N``) the recorder follows
each robot's topics (``/robot1/joint_states`` ...) and records the one the parameter ``robot`` names
(``symlearn demo record --robot K`` sets it; "" is the first); the bag keeps the names of one robot
(``/joint_states`` ...), so that it plays as any recording does.
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from symlearn_msgs.srv import DeleteDemo, GetDemo, ListDemos
from symlearn_ros.demo_motion import demo_from_joints
from symlearn_ros.demos import MIN_SAMPLES, BagRecorder, DemoRecording, DemoStore
from symlearn_ros.nodes.cdr import JointStateCodec
from symlearn_ros.nodes.common import LATCHED_QOS, Param, declare_parameters, run_node
from symlearn_ros.nodes.demo_source import fill_demo_response
from symlearn_ros.nodes.markers import path_markers
from symlearn_ros.nodes.rt_loop import FastTake, RtLoopNode
from symlearn_ros.robot.model import DualArmModel, find_robot_dir
from symlearn_ros.robot_names import robot_name
from symlearn_ros.tasks import check_task

PARAMS = [
    Param("data_dir", "symlearn_data", "data directory; demonstrations go to <data_dir>/demos"),
    Param(
        "task",
        "",
        "task of the next recording (path_plane, path_sphere, path_cylinder, valve, towel_fold)",
        read_only=False,
    ),
    Param(
        "sample_rate",
        100.0,
        "rate of the saved arrays [Hz of sim time]; the bag keeps every message",
        range=(1.0, 10000.0),
    ),
    Param("min_samples", MIN_SAMPLES, "recordings with fewer kept samples are refused", range=(2, 1_000_000)),
    Param("robot_dir", "", "folder with baxter_dual_arm.urdf/.yaml (default: installed share/symlearn_ros/urdf)"),
    Param(
        "robots",
        [""],
        "namespaces of the robots whose topics are followed (robot1: /robot1/joint_states ...); [''] is the only "
        "robot's names (/joint_states ...); symlearn up --robots N sets it",
    ),
    Param(
        "robot",
        "",
        "the robot (one of robots) the next recording records; '' is the first (symlearn demo record --robot K "
        "sets it)",
        read_only=False,
    ),
]

#: Queue of the recording subscriptions: nothing is lost while the bag writer catches up.
RECORD_QOS = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
#: The latched topics: what their publishers keep is delivered to a late (transient-local) reader.
RECORD_LATCHED_QOS = QoSProfile(
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
    history=HistoryPolicy.KEEP_LAST,
)
#: Recorded topics: (name, type as rosbag2 names it, message class, subscription QoS); /joint_states first.
TOPICS = [
    ("/joint_states", "sensor_msgs/msg/JointState", JointState, RECORD_QOS),
    ("/tf", "tf2_msgs/msg/TFMessage", TFMessage, RECORD_QOS),
    ("/tf_static", "tf2_msgs/msg/TFMessage", TFMessage, RECORD_LATCHED_QOS),
    ("/robot_description", "std_msgs/msg/String", String, RECORD_LATCHED_QOS),
]


def _bag_time(duration) -> QosTime:
    ns = duration.nanoseconds
    return QosTime(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


def bag_qos(profile: QoSProfile) -> Qos:
    """An rclpy QoS profile as rosbag2's metadata writes an offered QoS (rosbags' Qos; rmw's enum values)."""
    return Qos(
        history=QosHistory(int(profile.history)),
        depth=int(profile.depth),
        reliability=QosReliability(int(profile.reliability)),
        durability=QosDurability(int(profile.durability)),
        deadline=_bag_time(profile.deadline),
        lifespan=_bag_time(profile.lifespan),
        liveliness=QosLiveliness(int(profile.liveliness)),
        liveliness_lease_duration=_bag_time(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


class DemoRecorder(RtLoopNode):
    """Demonstration recorder (see module docstring).

    The subscriptions live as long as the node, on a hidden node read by a thread of its own (see
    rt_loop): a recording then has every message from its start on, instead of those after its
    subscriptions were discovered, and the latched topics, delivered once, are kept for every bag.
    """

    def __init__(self) -> None:
        super().__init__("demo_recorder")
        self.p = declare_parameters(self, PARAMS)
        self.store = DemoStore(Path(self.p["data_dir"]))
        self.model = DualArmModel(find_robot_dir(self.p["robot_dir"] or None))
        self.lock = threading.Lock()  # the recording in progress (services and the record loop)
        self.recording: DemoRecording | None = None
        self.bag: BagRecorder | None = None
        self.robots: list[str] = list(self.p["robots"])
        self.latched: dict[tuple[int, int], bytes] = {}  # newest message of each robot's latched topic (robot, TOPICS)
        self.recorded_robot = 0  # the robots index of the recording in progress
        self.stamp_ns: int | None = None  # newest joint state's stamp in this recording: the log time of the rest
        self.n_messages = 0
        group = MutuallyExclusiveCallbackGroup()
        self.create_service(Trigger, "~/start", self._on_start, callback_group=group)
        self.create_service(Trigger, "~/stop", self._on_stop, callback_group=group)
        self.create_service(ListDemos, "~/list", self._on_list, callback_group=group)
        self.create_service(DeleteDemo, "~/delete", self._on_delete, callback_group=group)
        self.create_service(GetDemo, "~/get", self._on_get, callback_group=group)
        self.pub_markers = self.create_publisher(MarkerArray, "~/demo_paths", LATCHED_QOS)
        for info in self.store.list():
            if info.partial:
                self.get_logger().warning(
                    f"demo {info.name!r} is partial ({info.problem}) and will not be used; delete it with ~/delete"
                )
        self._create_rt_node()
        subs = [
            self.rt_node.create_subscription(cls, robot_name(robot, topic), lambda _m: None, qos, raw=True)
            for robot in self.robots
            for topic, _, cls, qos in TOPICS
        ]
        self.fast = FastTake(self.rt_node, subs)
        self.codec = JointStateCodec(self.model.joint_names)
        self._start_loop("record_loop")
        self.get_logger().info(f"recording demonstrations into {self.store.root}")

    # ------------------------------------------------------------ record
    def _run_loop(self) -> None:
        while self.running:
            for sub, raw in self.fast.take(0.05):
                robot, index = divmod(sub, len(TOPICS))
                with self.lock:
                    if TOPICS[index][3] is RECORD_LATCHED_QOS:
                        self.latched[robot, index] = raw
                    if self.recording is not None and robot == self.recorded_robot:
                        self._record(index, raw)

    def _record(self, index: int, raw: bytes) -> None:
        """Put one message into the recording (lock held); the latched ones open the bag at the first joint state."""
        self.n_messages += 1
        if index != 0:
            if self.stamp_ns is not None:
                self._write(index, self.stamp_ns, raw)
            return
        stamp_ns, names, position, _ = self.codec.decode(raw)
        first = self.stamp_ns is None
        self.stamp_ns = stamp_ns
        if first:
            for (robot, latched), message in self.latched.items():
                if robot == self.recorded_robot:
                    self._write(latched, self.stamp_ns, message)
        self._write(0, self.stamp_ns, raw)  # the message exactly as it arrived
        rec = self.recording
        if names != rec.joint_names or position.size != len(rec.joint_names):
            self.get_logger().error(
                f"/joint_states joints {names} do not match the robot's: sample ignored", throttle_duration_sec=5.0
            )
            return
        rec.add(self.stamp_ns, position)

    def _write(self, index: int, stamp_ns: int, raw: bytes) -> None:
        """Append a message of ``TOPICS[index]``, its connection made with the QoS its publishers offer."""
        topic, msgtype = TOPICS[index][:2]
        source = robot_name(self.robots[self.recorded_robot], topic)
        offered = (
            None
            if topic in self.bag
            else [bag_qos(i.qos_profile) for i in self.rt_node.get_publishers_info_by_topic(source)]
        )
        self.bag.write(topic, msgtype, stamp_ns, raw, offered)  # type: ignore[union-attr]

    def _on_start(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self.lock:
            if self.recording is not None:
                response.success, response.message = (
                    False,
                    f"already recording {self.recording.name!r}; call ~/stop first",
                )
                return response
            robot = self.get_parameter("robot").value or self.robots[0]
            if robot not in self.robots:
                response.success = False
                response.message = f"cannot start: no robot {robot!r}; the recorder follows {self.robots}"
                return response
            try:
                task = check_task(self.get_parameter("task").value)
                name = self.store.next_name(task)
                self.bag = self.store.begin(name)
            except ValueError as exc:
                response.success, response.message = False, f"cannot start: {exc} (set the parameter 'task')"
                return response
            self.recording = DemoRecording(name, task, list(self.model.joint_names))
            self.recorded_robot = self.robots.index(robot)
            self.stamp_ns, self.n_messages = None, 0
        on = f" on {robot}" if robot else ""
        response.success, response.message = True, f"recording {name}{on}"
        self.get_logger().info(response.message)
        return response

    def _finish(self) -> str:
        with self.lock:
            rec, bag, n_messages = self.recording, self.bag, self.n_messages
            self.recording = self.bag = None
        bag.close()  # type: ignore[union-attr]
        q = np.stack(rec.positions) if rec.positions else np.zeros((0, len(rec.joint_names)))
        try:
            demo = demo_from_joints(self.model, rec.stamps, q, self.p["sample_rate"])
            path = self.store.finish(rec.name, rec.task, demo, self.p["min_samples"])
        except ValueError as exc:  # too few samples, no motion: nothing is kept
            self.store.discard(rec.name)
            raise ValueError(f"demo {rec.name!r} ({len(rec.stamps)} joint state samples) was not saved: {exc}") from exc
        self._publish_markers(rec.task)
        return (
            f"saved demo {rec.name}: {demo.t.size} samples over {demo.t[-1]:.2f} s of motion (cut from "
            f"{len(rec.stamps)} "
            f"joint states; {n_messages} messages in the bag) at {path}"
        )

    def _on_stop(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.recording is None:  # the services share one mutually exclusive group: no start meanwhile
            response.success, response.message = False, "not recording"
            return response
        try:
            response.message = self._finish()
            response.success = True
        except ValueError as exc:
            response.success, response.message = False, str(exc)
        if response.success:  # one call site per severity: an rclpy logger raises if a call site's changes
            self.get_logger().info(response.message)
        else:
            self.get_logger().warning(response.message)
        return response

    # ------------------------------------------------------------ manage
    def _on_list(self, request: ListDemos.Request, response: ListDemos.Response) -> ListDemos.Response:
        for info in self.store.list(request.task):
            response.names.append(info.name)
            response.tasks.append(info.task or ("(partial)" if info.partial else f"(unreadable: {info.problem})"))
            response.n_samples.append(info.n_samples)
            response.durations.append(info.duration)
            response.bag_paths.append(info.bag_path)
        return response

    def _on_get(self, request: GetDemo.Request, response: GetDemo.Response) -> GetDemo.Response:
        try:
            fill_demo_response(response, *self.store.get(request.name))
            response.success, response.message = True, f"demo {request.name}: {len(response.arrays)} arrays"
        except (ValueError, OSError) as exc:  # unknown, partial or unusable: refused with the reason, naming it
            response.success, response.message = False, str(exc)
        return response

    def _on_delete(self, request: DeleteDemo.Request, response: DeleteDemo.Response) -> DeleteDemo.Response:
        try:
            partial = self.store.partial_dir(request.name)
            if partial.exists() and (self.recording is None or self.recording.name != request.name):
                self.store.discard(request.name)
            else:
                self.store.delete(request.name)
            response.success, response.message = True, f"deleted {request.name}"
        except (ValueError, OSError) as exc:  # a bad name, a symlink, a file system error: refused, the node goes on
            response.success, response.message = False, str(exc)
        return response

    def _publish_markers(self, task: str) -> None:
        paths = []
        for info in self.store.list(task):
            if not info.partial and not info.problem:
                data = self.store.load(info.name)
                paths.append((info.name, data["ee_left"], data["ee_right"]))
        self.pub_markers.publish(path_markers(paths, self.get_clock().now().to_msg(), "demo"))

    def close(self) -> None:
        """Shut down: a recording in progress is closed but stays partial (never used)."""
        super().close()
        with self.lock:
            if self.recording is not None:
                self.bag.close()  # type: ignore[union-attr]
                self.get_logger().warning(
                    f"shut down while recording {self.recording.name!r}: kept as a partial demo, not used"
                )


def main(argv: list[str] | None = None) -> int:
    """Entry point (``ros2 run symlearn_ros demo_recorder``)."""
    return run_node(DemoRecorder, "demo_recorder", __doc__, PARAMS, argv)


if __name__ == "__main__":
    raise SystemExit(main())

"""Shared pieces of the rclpy nodes: parameters, conversions, QoS, future waits, main().

Each node module declares its parameters as a list of :class:`Param` (name,
default, description, range) so that ``--help`` can print them without
starting ROS, and calls :func:`run_node` from its ``main``, which handles
``--ros-args``, ``use_sim_time`` (see :class:`~symlearn_ros.nodes.rt_loop.FollowedTimeSource`),
a ``MultiThreadedExecutor`` and a clean shutdown on Ctrl-C / SIGTERM; a node
started by the launcher also ends when the launcher dies.
"""

from __future__ import annotations

import ctypes
import gc
import os
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from itertools import zip_longest
from typing import Any

import numpy as np
import rclpy
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription
from rclpy.task import Future

from symlearn_ros.launcher import LAUNCHER_PID_ENV
from symlearn_ros.parent_death import end_with_parent

#: Control path publishers (joint states, effort commands): reliable, as ros2_control's
#: joint_state_broadcaster and forward command controllers expect, with a small queue.
CONTROL_QOS = QoSProfile(depth=20, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
#: Control path subscriptions: best effort, which matches reliable and best-effort publishers alike.
#: In lockstep a lost sample is not repaired before the next one anyway (the sim waits for the
#: command its state asks for), and the reader then acknowledges nothing: ~30% less CPU per sample
#: (93 -> 64 us per round trip in a ping-pong here; lockstep RTF 2.60 -> 2.85, 5 paired runs).
CONTROL_SUB_QOS = QoSProfile(depth=20, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)
#: Latched topics (robot description, demo markers): late joiners get the last message.
LATCHED_QOS = QoSProfile(
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
    history=HistoryPolicy.KEEP_LAST,
)
#: Camera streams (subscriptions: see MatchedSubscription), 25 frames deep: 5 s at the simulated Kinect's 5 Hz,
#: more than the reward evaluator's 4 s frame_window. It scores the frame 1 s after a rollout's end and may
#: ask seconds later (a loaded machine, a video being written); with the 2 newest frames only, frames were
#: lost meanwhile and a later frame, with other depth noise, was scored (issue 14).
IMAGE_QOS = QoSProfile(depth=25, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
#: ``prctl`` option that names the calling thread (``/proc/<pid>/task/<tid>/comm``, ``top -H``; linux/prctl.h).
PR_SET_NAME = 15
#: Seconds a node has, after SIGTERM, to shut down cleanly before it exits regardless.
SHUTDOWN_GRACE = 5.0
#: Longest wait [s] of the main thread in the executor. Python runs a signal handler (SIGTERM's) only when the
#: main thread runs Python code, and ``executor.spin()`` keeps it in C until the next event, which an idle
#: node may never have. Each wait costs the executor's wait-set rebuild: at 0.25 s, 0.1-0.4 % of a core per
#: idle node (measured, issue 12); at 1 s a SIGTERM is acted on within a second, well inside SHUTDOWN_GRACE.
SIGNAL_CHECK = 1.0


@dataclass(frozen=True)
class Param:
    """A node parameter: name, default value (its type is the parameter's), a description for users.

    A node reads its parameters once, at start-up, so they are read-only (``ros2 param set`` is refused)
    unless ``read_only`` is false, for a parameter the node reads again whenever it uses it. ``range``
    (inclusive bounds of a number) and ``choices`` (the accepted strings) go into the descriptor, and rcl
    refuses a value outside them.
    """

    name: str
    default: Any
    description: str
    read_only: bool = True
    range: tuple[float, float] | None = None
    choices: tuple[str, ...] = ()

    def descriptor(self) -> ParameterDescriptor:
        """The ParameterDescriptor the parameter is declared with."""
        desc = ParameterDescriptor(description=self.description, read_only=self.read_only)
        if self.range is not None:
            low, high = self.range
            if isinstance(self.default, float):
                desc.floating_point_range = [FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]
            else:
                desc.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=0)]
        if self.choices:
            desc.additional_constraints = "one of: " + ", ".join(self.choices)
        return desc


def declare_parameters(node: Node, params: Sequence[Param]) -> dict[str, Any]:
    """Declare ``params`` on ``node`` with their descriptors; return their values.

    Raises
    ------
    ValueError
        If a value is not one of its parameter's ``choices`` (rcl itself refuses a wrong type or range).
    """
    values = {}
    for p in params:
        values[p.name] = node.declare_parameter(p.name, p.default, p.descriptor()).value
        if p.choices and values[p.name] not in p.choices:
            raise ValueError(f"parameter {p.name} must be one of {', '.join(p.choices)}; got {values[p.name]!r}")
    return values


def destroyable_subscription_events() -> SubscriptionEventCallbacks:
    """Event callbacks of a subscription that one thread may destroy while another spins its executor: none.

    rclpy gives every subscription a QoS event handler (it logs an incompatible publisher), which the
    executor's thread enters twice while it builds a wait set; a destroy from another thread in between makes
    the second enter raise InvalidHandle out of ``spin_once`` (ros2/rclpy#1206, #1284; it ended the reward
    evaluator in a CI run). Without it only the subscription is waited on, and the executor skips a destroyed one.
    """
    return SubscriptionEventCallbacks(use_default_callbacks=False)


class MatchedSubscription:
    """A subscription whose reliability matches its topic's publishers: reliable while all are, else best effort.

    Camera drivers publish with the sensor-data profile (best effort), which a reliable subscription does not
    match. The simulated Kinect publishes reliably, and a best-effort subscription would lose its frames under
    load (a megabyte image is dozens of UDP datagrams, none repaired), and with them the lockstep's
    determinism. So the subscription starts reliable and is made again whenever the publishers call for the
    other kind; a timer of ``group`` looks at them every ``period`` wall seconds, and ``callback`` must be in
    ``group`` too, so that the subscription is never replaced while a message is being handled.

    Parameters
    ----------
    node : rclpy.node.Node
    msg_type, topic, callback
        As for ``Node.create_subscription``.
    qos : QoSProfile
        History and depth (its reliability is replaced).
    group : rclpy.callback_groups.MutuallyExclusiveCallbackGroup
    period : float
        Wall seconds between two looks at the publishers.
    """

    def __init__(self, node: Node, msg_type: type, topic: str, callback: Callable[[Any], None], qos: QoSProfile,
                 group: MutuallyExclusiveCallbackGroup, period: float = 1.0) -> None:  # fmt: skip
        self._node, self._args, self._qos, self._group = node, (msg_type, topic, callback), qos, group
        self.reliability = ReliabilityPolicy.RELIABLE
        self.subscription = self._subscribe()
        node.create_timer(period, self._match, callback_group=group, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _subscribe(self) -> Subscription:
        qos = QoSProfile(history=self._qos.history, depth=self._qos.depth, reliability=self.reliability)
        return self._node.create_subscription(
            *self._args, qos, callback_group=self._group, event_callbacks=destroyable_subscription_events()
        )

    def _match(self) -> None:
        offered = {
            info.qos_profile.reliability
            for info in self._node.get_publishers_info_by_topic(self.subscription.topic_name)
        }
        wanted = (
            ReliabilityPolicy.BEST_EFFORT if ReliabilityPolicy.BEST_EFFORT in offered else ReliabilityPolicy.RELIABLE
        )
        if offered and wanted != self.reliability:
            self._node.destroy_subscription(self.subscription)
            self.reliability = wanted
            self.subscription = self._subscribe()
            self._node.get_logger().info(
                f"{self.subscription.topic_name}: subscribed {wanted.name.lower()}, as its publishers offer"
            )


def print_help(name: str, doc: str, params: Sequence[Param]) -> None:
    """Print what ``--help`` shows: the node's purpose and its parameters."""
    print(f"{name}: {doc.strip().splitlines()[0]}")
    print(f"\nusage: ros2 run symlearn_ros {name} [--ros-args -p NAME:=VALUE ...]\n\nparameters:")
    for p in params:
        accepted = (
            f", {p.range[0]} to {p.range[1]}" if p.range else (f", one of {', '.join(p.choices)}" if p.choices else "")
        )
        print(
            f"  {p.name} (default {p.default!r}{accepted}{'' if p.read_only else ', settable while running'}): "
            f"{p.description}"
        )


def die_with_launcher() -> None:
    """End this process with SIGTERM when the launcher that started it dies, however it dies.

    The launcher (:class:`symlearn_ros.launcher.NodeProcess`) names itself in
    ``SYMLEARN_LAUNCHER_PID``; a node started by hand has no such variable and
    is unaffected. The variable is removed so that a process this node starts
    does not take the node for its launcher.

    Raises
    ------
    SystemExit
        If the launcher died before the kernel was asked (this process has another parent already).
    OSError
        If ``prctl`` fails.
    """
    launcher = os.environ.pop(LAUNCHER_PID_ENV, None)
    if launcher is None:
        return
    end_with_parent(int(launcher), "the launcher")


_TERMINATING = threading.Event()


def name_os_thread(name: str) -> None:
    """Give the calling thread the kernel name ``name`` (its first 15 bytes), as ``top -H`` and
    ``/proc/<pid>/task/<tid>/comm`` show it: the loops of a composed process are then told apart
    (Python 3.11 names its threads for itself only). A failure is ignored: the name is for people."""
    ctypes.CDLL(None).prctl(PR_SET_NAME, name.encode()[:15], 0, 0, 0)


def _shut_down_on_sigterm(_signum: int, _frame: object) -> None:
    """SIGTERM (from the launcher, a supervisor or the launcher's death) shuts down as Ctrl-C, within SHUTDOWN_GRACE.

    Once, and in a thread: the handler runs in the main thread between two bytecodes, possibly inside rclpy
    code holding the lock that shutting down takes. A second SIGTERM (the launcher's, then its death's)
    whose handler called ``try_shutdown`` inside the first one's hung a node for good before its deadline
    was set.
    """
    if _TERMINATING.is_set():
        return
    _TERMINATING.set()
    deadline = threading.Timer(SHUTDOWN_GRACE, os._exit, args=(128 + signal.SIGTERM,))
    deadline.daemon = True
    deadline.start()
    threading.Thread(target=rclpy.try_shutdown, name="sigterm_shutdown", daemon=True).start()


def run_node(
    factory: Callable[[], Node], name: str, doc: str, params: Sequence[Param], argv: Sequence[str] | None = None
) -> int:
    """Run a node until Ctrl-C/SIGTERM with a multi-threaded executor.

    The node's clock then follows ``/clock`` when its read-only parameter ``use_sim_time`` is true
    (:class:`~symlearn_ros.nodes.rt_loop.FollowedTimeSource`).

    Parameters
    ----------
    factory : callable
        Builds the node (called after ``rclpy.init``).
    name, doc, params
        Used for ``--help``.
    argv : sequence of str, optional
        Command line (default ``sys.argv``); ROS arguments after ``--ros-args``.

    Returns
    -------
    int
        Process exit code.
    """
    args = list(sys.argv if argv is None else argv)
    if _asks_for_help(args):
        print_help(name, doc, params)
        return 0
    return run_nodes([factory], args)


def run_nodes(factories: Sequence[Callable[[], Node]], args: Sequence[str]) -> int:
    """Run the nodes ``factories`` build, in this process under one executor, until Ctrl-C/SIGTERM.

    Composition (one process, one rclpy context, one multi-threaded executor for all); each node's clock
    follows ``/clock`` as :func:`run_node` describes, and a node built from a later factory is closed first.

    Parameters
    ----------
    factories : sequence of callable
        Build the nodes (called in order, after ``rclpy.init``).
    args : sequence of str
        Command line (program name first); ROS arguments after ``--ros-args`` apply to every node.

    Returns
    -------
    int
        Process exit code.
    """
    from symlearn_ros.nodes.rt_loop import FollowedTimeSource  # rt_loop imports this module

    die_with_launcher()
    # Control threads must get the interpreter within a fraction of a control
    # period while another thread plans (IK) or serves: 1 ms instead of 5 ms.
    sys.setswitchinterval(0.001)
    rclpy.init(args=list(args))
    signal.signal(signal.SIGTERM, _shut_down_on_sigterm)
    nodes: list[Node] = []
    time_sources: list[FollowedTimeSource] = []  # nodes[i]'s, once made
    try:
        for factory in factories:
            nodes.append(factory())
            time_sources.append(FollowedTimeSource.take_over(nodes[-1]))
        # Everything made so far (modules, the Pinocchio model, the node) is long-lived: keep it out of the
        # garbage collector's full collections, which otherwise scan all of it (a pause of 0.1-0.2 s, see
        # docs/nodes.md) while the control loop waits for the interpreter.
        gc.freeze()
        _spin(nodes)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for node, time_source in reversed(list(zip_longest(nodes, time_sources))):
            _close(node, time_source)
        rclpy.try_shutdown()
    return 0


def _asks_for_help(args: Sequence[str]) -> bool:
    """Whether the command line ``args`` (program name first) has ``-h``/``--help`` before any ``--ros-args``."""
    user_args = args[1 : args.index("--ros-args")] if "--ros-args" in args else args[1:]
    return "-h" in user_args or "--help" in user_args


def _spin(nodes: Sequence[Node]) -> None:
    """Spin ``nodes`` on one 4-thread executor until their context shuts down."""
    executor = MultiThreadedExecutor(num_threads=4)
    for node in nodes:
        executor.add_node(node)
    while nodes[0].context.ok():  # not spin(): see SIGNAL_CHECK
        executor.spin_once(timeout_sec=SIGNAL_CHECK)


def _close(node: Node, time_source: Any) -> None:
    """Close (its ``close()``, if it has one) and destroy ``node``, and close its time source, if it was made."""
    close = getattr(node, "close", None)
    if close is not None:
        close()
    if time_source is not None:
        time_source.close()
    node.destroy_node()


def wait_future(future: Future, timeout: float, what: str, error: type[Exception]) -> Any:
    """Block until ``future`` is done (another thread spins its node); return its result.

    Parameters
    ----------
    future : rclpy.task.Future
        A service response, goal handle or action result to come.
    timeout : float
        Longest wait [s, wall time].
    what : str
        The call, as error messages name it.
    error : type of Exception
        Raised (with ``what`` and the reason) on a time-out, or when the future holds an exception.

    Returns
    -------
    object
        ``future.result()``.

    Raises
    ------
    Exception
        ``error``; the future is cancelled on a time-out.
    """
    done = threading.Event()
    future.add_done_callback(lambda _f: done.set())
    if not done.wait(timeout):
        future.cancel()
        raise error(f"{what}: no answer within {timeout:.0f} s")
    if future.exception() is not None:
        raise error(f"{what}: {future.exception()}")
    return future.result()


def points_to_array(points: Sequence[Point]) -> np.ndarray:
    """geometry_msgs/Point list → array (N, 3) [m]."""
    return np.array([(p.x, p.y, p.z) for p in points], dtype=float).reshape(-1, 3)


def array_to_points(arr: np.ndarray) -> list[Point]:
    """Array (N, 3) [m] → geometry_msgs/Point list."""
    return [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in np.asarray(arr, dtype=float).reshape(-1, 3)]


def time_to_sec(t: Time | Duration) -> float:
    """builtin_interfaces/Time (or Duration) → seconds."""
    return t.sec + t.nanosec * 1e-9


def sec_to_time(seconds: float) -> Time:
    """Seconds (>= 0) → builtin_interfaces/Time, rounded to the nanosecond."""
    return ns_to_time(int(round(seconds * 1e9)))


def ns_to_time(ns: int) -> Time:
    """Integer nanoseconds (>= 0) → builtin_interfaces/Time, exactly."""
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def time_to_ns(t: Time | Duration) -> int:
    """builtin_interfaces/Time (or Duration) → integer nanoseconds, exactly."""
    return t.sec * 1_000_000_000 + t.nanosec


class MotionClock:
    """Sim time as seconds from an origin stamp, for a controller that must repeat step for step.

    The float of an absolute sim time rounds differently at different times (1e-13 s after 1000 s): a motion
    planned and tracked in absolute seconds after a reset at another absolute time gets commands that differ
    in their last bits, and the cloth amplifies such differences into another fold. Seconds counted from an
    integer-nanosecond origin (a motion's own start, :meth:`move_origin`) are the same floats whenever the
    motion runs.
    """

    def __init__(self) -> None:
        self.origin_ns = 0

    def seconds(self, stamp_ns: int) -> float:
        """Seconds from the origin of the stamp ``stamp_ns`` [ns]."""
        return (stamp_ns - self.origin_ns) * 1e-9

    def from_msg(self, stamp: Time) -> float:
        """Seconds from the origin of a builtin_interfaces/Time."""
        return self.seconds(time_to_ns(stamp))

    def to_msg(self, seconds: float) -> Time:
        """The builtin_interfaces/Time ``seconds`` after the origin, rounded to the nanosecond."""
        return ns_to_time(self.origin_ns + int(round(seconds * 1e9)))

    def move_origin(self, stamp_ns: int) -> float:
        """Count from ``stamp_ns`` [ns] on; returns by how many seconds every time went down."""
        shift = self.seconds(stamp_ns)
        self.origin_ns = stamp_ns
        return shift

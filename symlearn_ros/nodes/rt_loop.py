"""A lean wait-and-take loop for the lockstep control path.

The rclpy executors rebuild their wait set and walk every entity of every node
on each ``spin_once``; at a 500 Hz control rate with three processes in
lockstep that overhead, not DDS, dominates (measured here: ~1,250 cycles/s
through ``SingleThreadedExecutor`` versus ~3,150 cycles/s with this loop for
the same sim -> two executors -> sim round trip). The control-path
subscriptions therefore live on a small hidden node (name starting with
``_``, hidden from graph listings as ROS 2 convention has it) that no
executor spins; a dedicated thread waits on them with :class:`FastTake`.
Services, actions and parameters stay on the public node and its executor.
:class:`RtLoopNode` is the public node that owns the hidden node and the thread;
:class:`ClockFollower` follows ``/clock`` the same way, and
:class:`FollowedTimeSource` drives a node's ROS clock (``use_sim_time``) from one.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.subscription import Subscription
from rclpy.time_source import USE_SIM_TIME_NAME, TimeSource
from rosgraph_msgs.msg import Clock

from symlearn_ros.nodes.common import name_os_thread, sec_to_time, time_to_sec


def hidden_node(owner: Node, role: str) -> Node:
    """The hidden node ``_<owner's name>_<role>`` in ``owner``'s context and namespace.

    Nothing spins it and nothing reads its clock, so it never follows ``/clock``, whatever ``use_sim_time``
    the command line gives every node of the process (a subscription nobody takes from still costs its
    DDS deliveries).
    """
    return Node(
        f"_{owner.get_name()}_{role}",
        namespace=owner.get_namespace(),
        context=owner.context,
        parameter_overrides=[Parameter(USE_SIM_TIME_NAME, value=False)],
    )


class FastTake:
    """Wait on a fixed set of subscriptions and take every ready message.

    Parameters
    ----------
    node : rclpy.node.Node
        The node owning ``subscriptions`` (it must not be added to an executor).
    subscriptions : sequence of rclpy.subscription.Subscription
        Subscriptions whose callbacks are never called; messages are returned.
    """

    def __init__(self, node: Node, subscriptions: Sequence[Subscription]) -> None:
        self._subs = list(subscriptions)
        self._context = node.context
        self._wait_set = _rclpy.WaitSet(len(self._subs), 0, 0, 0, 0, 0, self._context.handle)

    def take(self, timeout: float) -> list[tuple[int, Any]]:
        """Wait up to ``timeout`` seconds; return ``(index, message)`` pairs.

        All messages queued on a ready subscription are returned in arrival
        order; an empty list means the time-out passed.
        """
        ws = self._wait_set
        ws.clear_entities()
        for sub in self._subs:
            ws.add_subscription(sub.handle)
        ws.wait(int(timeout * 1e9))
        ready = ws.get_ready_entities("subscription")
        return self._take_from(i for i, sub in enumerate(self._subs) if sub.handle.pointer in ready)

    def poll(self) -> list[tuple[int, Any]]:
        """Take every queued message without waiting (as :meth:`take` with no time-out, without a wait set:
        a loop that looks every step saves the wait set's cost)."""
        return self._take_from(range(len(self._subs)))

    def _take_from(self, indices: Iterable[int]) -> list[tuple[int, Any]]:
        """``(index, message)`` pairs of every message queued on the subscriptions ``indices``, in arrival order."""
        out: list[tuple[int, Any]] = []
        for i in indices:
            sub = self._subs[i]
            while True:
                taken = sub.handle.take_message(sub.msg_type, sub.raw)
                if taken is None:
                    break
                out.append((i, taken[0]))
        return out


class RtLoopNode(Node):
    """A node whose control path runs on a hidden node, in a thread of its own.

    A subclass creates the hidden node with :meth:`_create_rt_node`, its
    control-path subscriptions and publishers on it, implements
    :meth:`_run_loop` (which must return soon after ``running`` turns false)
    and calls :meth:`_start_loop` at the end of its constructor;
    :meth:`close` stops the thread and destroys the hidden node.

    Attributes
    ----------
    rt_node : rclpy.node.Node
        The hidden node ``_<name>_rt`` in this node's namespace.
    running : bool
        True from :meth:`_start_loop` until :meth:`close`.
    thread : threading.Thread or None
        The loop thread (from :meth:`_start_loop`); None for a node whose control path another node's loop
        calls in-process (set ``running`` instead).
    """

    rt_node: Node
    running: bool
    thread: threading.Thread | None = None

    def _create_rt_node(self) -> None:
        """Create :attr:`rt_node`, which no executor spins."""
        self.rt_node = hidden_node(self, "rt")

    def _start_loop(self, thread_name: str) -> None:
        """Set ``running`` and start :meth:`_run_loop` in a daemon thread named ``thread_name`` (for the kernel too)."""
        self.running = True
        self.thread = threading.Thread(target=self._loop, name=thread_name, daemon=True)
        self.thread.start()

    def _run_loop(self) -> None:
        """The control loop, run in :attr:`thread` while ``running``."""
        raise NotImplementedError

    def _loop(self) -> None:
        name_os_thread(self.thread.name)
        try:
            self._run_loop()
        except Exception:
            if self.context.ok() and self.running:
                raise

    def close(self) -> None:
        """Stop the loop thread (waiting up to 5 s) and destroy the hidden node."""
        self.running = False
        if self.thread is not None:
            self.thread.join(timeout=5.0)
        self.rt_node.destroy_node()


class ClockFollower:
    """Follows ``/clock`` on a hidden node, in a thread of its own.

    A ``/clock`` subscription on a node spun by a ``MultiThreadedExecutor``
    wakes the executor 100 times per sim second, and rclpy's executor overhead
    then costs a quarter of a core (measured on the learner), CPU the lockstep
    simulation needs. Here a thread blocks on the subscription alone
    (:class:`FastTake`) and hands every time to ``on_time``.

    Parameters
    ----------
    node : rclpy.node.Node
        The public node; the hidden node ``_<name>_<role>`` shares its context
        and namespace.
    on_time : callable
        Called with each sim time [s] (from the follower's thread).
    role : str
        Names the hidden node (one follower per role in a node).
    min_period : float
        Shortest wall time [s] from one wait for ``/clock`` to the next: 0 wakes for every message; more
        hands over what came meanwhile, in order, at fewer wake-ups (each costs the thread's wake and wait).
        The sleep of ``min_period`` after each batch is this rate limit, not a poll: the wait itself blocks
        on the subscription and ends when a message comes.
    topic : str
        The clock's topic (one robot's of several: ``/robot1/clock``).
    """

    def __init__(
        self,
        node: Node,
        on_time: Callable[[float], None],
        role: str = "clock",
        min_period: float = 0.0,
        topic: str = "/clock",
    ) -> None:
        self._node = hidden_node(node, role)
        sub = self._node.create_subscription(Clock, topic, lambda _m: None, 10)
        self._take = FastTake(self._node, [sub])
        self._on_time = on_time
        self._min_period = min_period
        self._running = True
        self._thread = threading.Thread(target=self._follow, name="clock", daemon=True)
        self._thread.start()

    def _follow(self) -> None:
        try:
            while self._running:
                for _, msg in self._take.take(0.5):  # the time-out only bounds close(): few idle wake-ups
                    self._on_time(time_to_sec(msg.clock))
                if self._min_period:
                    time.sleep(self._min_period)
        except Exception:
            if self._node.context.ok() and self._running:
                raise

    def close(self) -> None:
        """Stop the thread (waiting up to 2 s) and destroy the hidden node."""
        self._running = False
        self._thread.join(timeout=2.0)
        self._node.destroy_node()


#: Shortest wall time [s] between two updates of a node's clock from ``/clock`` (FollowedTimeSource).
TIME_SOURCE_PERIOD = 0.01


class FollowedTimeSource(TimeSource):
    """A node's time source: its ROS clock follows ``/clock`` through a :class:`ClockFollower`.

    rclpy's own time source subscribes to ``/clock`` on the node, so the node's executor wakes for every
    clock message, as the ``/clock`` subscription of :class:`ClockFollower` explains; this one takes them
    on a follower's thread, at most every :data:`TIME_SOURCE_PERIOD` of wall time: the node's clock stamps
    parameter events, action goals and markers, which need no finer time. :meth:`take_over` also declares
    ``use_sim_time`` read-only: a node's clock is chosen at start-up.
    """

    def __init__(self) -> None:
        self._follower: ClockFollower | None = None
        super().__init__()

    @classmethod
    def take_over(cls, node: Node) -> FollowedTimeSource:
        """Replace ``node``'s time source (rclpy's) by one of this class; returns it.

        ``use_sim_time`` keeps the value the command line or the params file gave it.

        Raises
        ------
        rclpy.exceptions.InvalidParameterTypeException
            If that value is not a bool.
        """
        rclpy_source = node._time_source
        node.remove_on_set_parameters_callback(rclpy_source._on_parameter_event)
        rclpy_source.detach_node()  # drops its /clock subscription, if it had one
        node.undeclare_parameter(USE_SIM_TIME_NAME)
        description = (
            "the node's clock follows /clock (the simulator's time) instead of the system clock; read at start-up"
        )
        node.declare_parameter(USE_SIM_TIME_NAME, False, ParameterDescriptor(description=description, read_only=True))
        source = cls()
        source.attach_node(node)
        source.attach_clock(node.get_clock())
        node._time_source = source
        return source

    def _subscribe_to_clock_topic(self) -> None:
        node = self._get_node()
        if self._follower is None and node is not None:
            self._follower = ClockFollower(node, self._on_time, "time", TIME_SOURCE_PERIOD)

    def _on_time(self, seconds: float) -> None:
        self.clock_callback(Clock(clock=sec_to_time(seconds)))

    def close(self) -> None:
        """Stop following ``/clock`` (the node's clock keeps the last time)."""
        if self._follower is not None:
            self._follower.close()
            self._follower = None

"""A blocking client of the node system for scripts, the CLI and tests.

:class:`RosClient` owns one rclpy node spun by a background
``MultiThreadedExecutor``, so calls can simply block on futures with a
time-out: services, actions, topic waits and the sim clock.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable
from typing import Any

import rclpy
from rcl_interfaces.srv import SetParameters
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.context import Context
from rclpy.executors import MultiThreadedExecutor
from rclpy.parameter import Parameter

from symlearn_ros.nodes.action_client import ThreadSafeActionClient
from symlearn_ros.nodes.common import destroyable_subscription_events, wait_future
from symlearn_ros.nodes.rt_loop import ClockFollower


class RosError(RuntimeError):
    """The node system did not answer, or answered with an error."""


class RosClient:
    """Blocking access to services, actions and topics.

    Parameters
    ----------
    name : str
        Node name of the client.
    """

    def __init__(self, name: str = "symlearn_cli") -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.group = ReentrantCallbackGroup()
        self.executor = MultiThreadedExecutor(num_threads=4, context=self.context)
        self.executor.add_node(self.node)
        self._sim_time: float | None = None
        self._first_clock = threading.Event()
        self._clock: ClockFollower | None = None  # /clock is followed from the first sim_time() on
        self._clients: dict[tuple[str, str], Any] = {}
        # Clients are made on first use, possibly by two threads at once (one per arm): rclpy's entity creation
        # is not safe from several threads (seen: an action client whose handle was None at its first goal).
        self._clients_lock = threading.Lock()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        # rclpy re-raises a callback's exception out of spin(); one bad callback (a subscriber's
        # bug, a malformed message) must not silently stop every other call, wait and topic.
        while self.context.ok():
            try:
                self.executor.spin()
                return
            except Exception as exc:
                if not self.context.ok():
                    return
                print(f"RosClient: a callback raised {type(exc).__name__}: {exc}; still spinning", file=sys.stderr)

    def _on_clock(self, sim_time: float) -> None:
        self._sim_time = sim_time
        if not self._first_clock.is_set():
            self._first_clock.set()

    def sim_time(self, timeout: float = 10.0) -> float:
        """Latest sim time from ``/clock`` [s] (subscribes on the first call and waits for the first message)."""
        if self._clock is None:
            self._clock = ClockFollower(self.node, self._on_clock)  # a thread of its own, not the executor
        if not self._first_clock.wait(timeout):
            raise RosError("no /clock: is sim_bridge running on this ROS_DOMAIN_ID?")
        return self._sim_time

    def _wait(self, future, timeout: float, what: str):
        return wait_future(future, timeout, what, RosError)

    def call(self, srv_type, name: str, request, timeout: float = 30.0):
        """Call a service and return its response.

        Raises
        ------
        RosError
            If the service does not exist or does not answer within ``timeout``.
        """
        with self._clients_lock:
            key = (name, srv_type.__name__)
            client = self._clients.get(key)
            if client is None:
                client = self._clients[key] = self.node.create_client(srv_type, name, callback_group=self.group)
        if not client.wait_for_service(timeout_sec=timeout):
            raise RosError(f"service {name} is not available (is the node running on this ROS_DOMAIN_ID?)")
        return self._wait(client.call_async(request), timeout, f"service {name}")

    def wait_for_action_server(self, action_type, name: str, timeout: float = 30.0) -> ThreadSafeActionClient:
        """Discover the action server ``name`` and return this client's action client for it.

        Raises
        ------
        RosError
            If the server is not discovered within ``timeout`` [s].
        """
        with self._clients_lock:
            key = (name, action_type.__name__)
            client = self._clients.get(key)
            if client is None:
                client = self._clients[key] = ThreadSafeActionClient(
                    self.node, action_type, name, callback_group=self.group
                )
        if not client.wait_for_server(timeout_sec=timeout):
            raise RosError(f"action server {name} is not available")
        return client

    def send_goal(
        self,
        action_type,
        name: str,
        goal,
        timeout: float = 300.0,
        feedback: Callable[[Any], None] | None = None,
    ):
        """Send an action goal and wait for its result.

        Returns
        -------
        (status, result)
            The goal's final status code and the action's Result message.

        Raises
        ------
        RosError
            If the server is missing, rejects the goal, or does not finish in time.
        """
        client = self.wait_for_action_server(action_type, name, min(timeout, 30.0))
        cb = (lambda msg: feedback(msg.feedback)) if feedback else None
        handle = self._wait(client.send_goal_async(goal, feedback_callback=cb), 30.0, f"goal to {name}")
        if not handle.accepted:
            raise RosError(f"{name} rejected the goal")
        response = self._wait(handle.get_result_async(), timeout, f"action {name}")
        return response.status, response.result

    def set_parameters(self, node_name: str, values: dict[str, Any], timeout: float = 30.0) -> None:
        """Set parameters of another node (``<node>/set_parameters``)."""
        request = SetParameters.Request(
            parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        )
        response = self.call(SetParameters, f"{node_name}/set_parameters", request, timeout)
        failed = [r.reason for r in response.results if not r.successful]
        if failed:
            raise RosError(f"{node_name} refused parameters: {'; '.join(failed)}")

    def subscribe(self, msg_type, topic: str, callback: Callable[[Any], None], qos: Any = 10) -> Any:
        """Subscribe with a callback run on the client's executor (no QoS event handler: callers destroy it while
        the executor spins, see :func:`~symlearn_ros.nodes.common.destroyable_subscription_events`)."""
        return self.node.create_subscription(
            msg_type, topic, callback, qos, callback_group=self.group, event_callbacks=destroyable_subscription_events()
        )

    def close(self) -> None:
        """Destroy the node and shut its context down."""
        if self._clock is not None:
            self._clock.close()
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self._thread.join(timeout=2.0)

    def __enter__(self) -> RosClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

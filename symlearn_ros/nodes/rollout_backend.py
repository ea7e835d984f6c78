"""The rollout orchestration's backend over ROS: the executors' actions, the scene reset, the reward service.

:class:`RosRolloutBackend` fills
:class:`~symlearn_ros.rollout_orchestration.RolloutBackend` for the learner
node and translates between its plain values and the messages:
``/<arm>/arm_executor/execute_rollout`` (ExecuteRollout),
``/sim_bridge/reset`` (ResetSim) and ``/reward_evaluator/evaluate``
(EvaluateRollout), each of them in a robot's namespace when there are several
(:func:`~symlearn_ros.robot_names.robot_name`). A goal's rclpy futures are mirrored into
``concurrent.futures`` futures by done-callbacks.
"""

from __future__ import annotations

import threading
from concurrent import futures

from geometry_msgs.msg import Quaternion
from rclpy.callback_groups import CallbackGroup
from rclpy.node import Node
from rclpy.task import Future

from symlearn_msgs.action import ExecuteRollout
from symlearn_msgs.msg import CartesianRollout, RolloutResult
from symlearn_msgs.srv import EvaluateRollout, ResetSim
from symlearn_ros.nodes.action_client import ThreadSafeActionClient
from symlearn_ros.nodes.common import array_to_points, sec_to_time, time_to_sec, wait_future
from symlearn_ros.robot.model import ARMS
from symlearn_ros.robot_names import robot_name
from symlearn_ros.rollout_orchestration import ArmGoal, ArmResult, Failure, GoalInFlight, RolloutFailed, Score


def goal_message(goal: ArmGoal) -> ExecuteRollout.Goal:
    """An :class:`ArmGoal` as the executor's action goal (frame ``base``, orientation held)."""
    q = goal.orientation
    msg = ExecuteRollout.Goal()
    msg.rollout = CartesianRollout(
        rollout_id=goal.rollout_id,
        arm=goal.arm,
        start_time=sec_to_time(goal.start_time),
        dt=goal.dt,
        positions=array_to_points(goal.positions),
        use_orientation=True,
        orientation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])),
        release_at_end=goal.release_at_end,
    )
    msg.rollout.header.frame_id = "base"
    msg.rollout.header.stamp = sec_to_time(goal.motion_start)
    return msg


def arm_result(msg: RolloutResult) -> ArmResult:
    """A RolloutResult as an :class:`ArmResult` (an unknown failure kind counts as transient)."""
    known = msg.failure in Failure._value2member_map_
    return ArmResult(bool(msg.success), msg.message, Failure(msg.failure) if known else Failure.TRANSIENT, msg)


class _Goal:
    """One goal's rclpy futures (goal response, then result) mirrored into a :class:`GoalInFlight`."""

    def __init__(self, goal_future: Future) -> None:
        self.in_flight = GoalInFlight(futures.Future(), futures.Future(), self.cancel)
        self._lock = threading.Lock()
        self._handle = None
        self._cancel_requested = False
        goal_future.add_done_callback(self._on_response)

    def _on_response(self, future: Future) -> None:
        # Run by the executor: whatever happens goes into the futures, never out of the callback.
        accepted, result = self.in_flight.accepted, self.in_flight.result
        handle = future.result() if future.exception() is None else None
        if handle is None:
            accepted.set_exception(RuntimeError(str(future.exception() or "no goal response")))
            return
        accepted.set_result(bool(handle.accepted))
        if not handle.accepted:
            result.set_result(ArmResult(False, "goal rejected", Failure.BUSY))
            return
        with self._lock:
            self._handle, cancel = handle, self._cancel_requested
        try:
            handle.get_result_async().add_done_callback(self._on_result)
            if cancel:
                handle.cancel_goal_async()
        except Exception as exc:
            result.set_exception(exc)

    def _on_result(self, future: Future) -> None:
        response = future.result() if future.exception() is None else None
        if response is None:
            self.in_flight.result.set_exception(RuntimeError(str(future.exception() or "no result")))
        else:
            self.in_flight.result.set_result(arm_result(response.result.result))

    def cancel(self) -> None:
        """Cancel the goal now if it was accepted, else as soon as it is."""
        with self._lock:
            self._cancel_requested, handle = True, self._handle
        if handle is not None and not self.in_flight.result.done():
            handle.cancel_goal_async()


class RosRolloutBackend:
    """:class:`~symlearn_ros.rollout_orchestration.RolloutBackend` over ROS (see module docstring).

    Parameters
    ----------
    node : rclpy.node.Node
        The node the clients are created on (spun by a multi-threaded executor).
    service_timeout : float
        Wall seconds to wait for a server to be available and for a service to answer.
    group : rclpy.callback_groups.CallbackGroup
        Callback group of the clients.
    robot : str
        The robot's namespace ("": the only robot's names, ``/sim_bridge/reset`` ...).
    """

    def __init__(self, node: Node, service_timeout: float, group: CallbackGroup, robot: str = "") -> None:
        self.timeout = service_timeout
        self.names = {
            **{arm: robot_name(robot, f"/{arm}/arm_executor") for arm in ARMS},
            "reset": robot_name(robot, "/sim_bridge/reset"),
            "evaluate": robot_name(robot, "/reward_evaluator/evaluate"),
        }
        self.executors = {
            arm: ThreadSafeActionClient(
                node, ExecuteRollout, f"{self.names[arm]}/execute_rollout", callback_group=group
            )
            for arm in ARMS
        }
        self.reset_client = node.create_client(ResetSim, self.names["reset"], callback_group=group)
        self.reward_client = node.create_client(EvaluateRollout, self.names["evaluate"], callback_group=group)

    def reset(self, task: str, seed: int) -> float:
        """Reset the sim to the task's initial state; return the sim time of its first state [s].

        Both executors' action servers are waited for first: the rollout's start is counted from the reset, and
        a goal that waited for its server's discovery after it (a learner's first rollout) came up to 6.5 sim-s
        late in lockstep, and was tried again with another approach time, which moves its reward.
        """
        for arm, client in self.executors.items():
            if not client.wait_for_server(timeout_sec=self.timeout):
                raise RolloutFailed(f"{self.names[arm]} is not available")
        reset = self._call(self.reset_client, ResetSim.Request(task=task, seed=seed), self.names["reset"])
        if not reset.success:
            raise RolloutFailed(f"reset refused: {reset.message}")
        return time_to_sec(reset.stamp)

    def send_goal(self, goal: ArmGoal) -> GoalInFlight:
        """Send a goal to the arm's executor."""
        client = self.executors[goal.arm]
        if not client.wait_for_server(timeout_sec=self.timeout):
            raise RolloutFailed(f"{self.names[goal.arm]} is not available")
        return _Goal(client.send_goal_async(goal_message(goal))).in_flight

    def evaluate(self, task: str, left: ArmResult, right: ArmResult) -> Score:
        """Have the reward evaluator score both arms' results."""
        request = EvaluateRollout.Request(task=task, left=left.data, right=right.data)
        reward = self._call(self.reward_client, request, self.names["evaluate"]).reward
        if not reward.success:
            raise RolloutFailed(f"not scored: {reward.message}")
        return Score(
            reward.reward,
            dict(zip(reward.term_names, reward.term_values)),
            dict(zip(reward.metric_names, reward.metric_values)),
        )

    def servers_ready(self) -> bool:
        """Whether both executors' action servers are in the ROS graph (rclpy's ``server_is_ready``)."""
        return all(client.server_is_ready() for client in self.executors.values())

    def _call(self, client, request, what: str):
        if not client.wait_for_service(timeout_sec=self.timeout):
            raise RolloutFailed(f"{what} is not available")
        return wait_future(client.call_async(request), self.timeout, what, RolloutFailed)

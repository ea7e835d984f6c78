"""The arm executor's ``control_msgs/action/FollowJointTrajectory`` server.

Takes goals on ``/<arm>_arm_controller/follow_joint_trajectory`` as a
ros2_controllers JointTrajectoryController does (joint names in any order,
waypoints with positions and optional velocities and accelerations,
``time_from_start``, ``header.stamp`` as the start time with zero meaning now,
path and goal tolerances, the action's error codes; see
:mod:`symlearn_ros.robot.joint_trajectory`), executed by the
:class:`~symlearn_ros.nodes.arm_executor.ArmExecutor`'s computed-torque loop.
Differences: a goal that is invalid (unknown joints, a start in the past,
limits) is accepted and aborted with its error code rather than rejected, so
that the client learns why; a trajectory must start now or later
(``start_slack``), since joining one under way would make the arm jump; and a
goal arriving while the arm moves is rejected, not preempting the motion.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np
from builtin_interfaces.msg import Duration, Time
from control_msgs.action import FollowJointTrajectory
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from trajectory_msgs.msg import JointTrajectoryPoint

from symlearn_ros.nodes.common import time_to_ns, time_to_sec
from symlearn_ros.robot.joint_trajectory import (
    INVALID_GOAL,
    INVALID_JOINTS,
    OLD_HEADER_TIMESTAMP,
    SUCCESSFUL,
    JointTrajectoryReference,
    JointTrajectoryRun,
    Tolerances,
    TrajectoryRefused,
    Waypoint,
    order_waypoints,
)

if TYPE_CHECKING:
    from symlearn_ros.nodes.arm_executor import ArmExecutor


class FollowJointTrajectoryServer:
    """One arm's FollowJointTrajectory action, run on its executor's control loop (see module docstring).

    Parameters
    ----------
    executor : ArmExecutor
        The arm's executor node: its parameters, state, lock, goal slot and ROS-free core.
    """

    def __init__(self, executor: ArmExecutor) -> None:
        self.ex = executor
        p = executor.p
        self.path_defaults = Tolerances(np.full(7, p["path_tolerance"]), np.full(7, np.inf))
        self.goal_defaults = Tolerances(np.full(7, p["goal_tolerance"]), np.full(7, p["goal_velocity_tolerance"]))
        self.run: JointTrajectoryRun | None = None  # the joint trajectory being executed (under the executor's lock)
        self.server = ActionServer(
            executor,
            FollowJointTrajectory,
            f"/{executor.arm}_arm_controller/follow_joint_trajectory",
            self._follow,
            goal_callback=self._check,
            handle_accepted_callback=executor.slot.accept,
            cancel_callback=lambda _g: CancelResponse.ACCEPT,
            callback_group=executor.group,
        )

    def ended(self) -> bool:
        """Whether the trajectory being executed has its result (call under the executor's lock)."""
        return self.run is not None and self.run.code is not None

    def _check(self, goal: FollowJointTrajectory.Goal) -> GoalResponse:
        if self.ex.executor_core.active:
            self.ex.get_logger().warning("rejected a joint trajectory: the arm is moving")
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def _refuse(self, goal_handle, code: int, message: str) -> FollowJointTrajectory.Result:
        """Abort a FollowJointTrajectory goal with the action's error ``code`` and the reason."""
        self.ex.get_logger().warning(f"joint trajectory refused: {message}")
        goal_handle.abort()
        return FollowJointTrajectory.Result(error_code=code, error_string=message)

    def _follow(self, goal_handle) -> FollowJointTrajectory.Result:
        ex = self.ex
        if not ex.slot.holds(goal_handle):
            return self._refuse(goal_handle, INVALID_GOAL, "another motion is being planned or executed")
        if not ex.wait_fresh_state():
            return self._refuse(goal_handle, INVALID_GOAL, "no recent /joint_states")
        try:
            run = self._plan(goal_handle.request)
        except TrajectoryRefused as exc:
            return self._refuse(goal_handle, exc.code, str(exc))
        with ex.lock:
            ex.finished.clear()
            self.run = run
            ex.executor_core.begin_joint_trajectory(run)
        stopped = self._track(goal_handle, run)
        if stopped is not None:
            return stopped
        result = FollowJointTrajectory.Result(error_code=run.code, error_string=run.message)
        if run.code == SUCCESSFUL:
            goal_handle.succeed()
            ex.get_logger().info(f"joint trajectory done: {run.message}")
        else:
            goal_handle.abort()
            ex.get_logger().warning(f"joint trajectory aborted ({run.code}): {run.message}")
        return result

    def _track(self, goal_handle, run: JointTrajectoryRun) -> FollowJointTrajectory.Result | None:
        """Publish feedback until ``run`` ends (None), or cancel or abort it (its result)."""
        ex = self.ex
        feedback = FollowJointTrajectory.Feedback(joint_names=ex.joint_names)
        period = 1.0 / max(ex.p["feedback_rate"], 0.1)
        while not ex.finished.wait(period):
            stale = time.monotonic() - ex.state_wall > ex.p["state_timeout"]
            if goal_handle.is_cancel_requested or not ex.running or stale:
                with ex.lock:
                    ex.executor_core.cancel()
                    self.run = None
                if goal_handle.is_cancel_requested:
                    goal_handle.canceled()
                    return FollowJointTrajectory.Result(error_code=SUCCESSFUL, error_string="canceled")
                message = f"no /joint_states for {ex.p['state_timeout']} s: trajectory aborted"
                return self._refuse(goal_handle, INVALID_GOAL, message)
            with ex.lock:
                state = run.feedback
            if state is not None:
                _fill_feedback(feedback, state, ex.clock.to_msg(ex.state[0]))
                goal_handle.publish_feedback(feedback)
        with ex.lock:
            self.run = None
        return None

    def _plan(self, goal: FollowJointTrajectory.Goal) -> JointTrajectoryRun:
        """The run of a goal from the current state (raises TrajectoryRefused with the error code)."""
        ex, p = self.ex, self.ex.p
        if goal.multi_dof_trajectory.joint_names or goal.component_path_tolerance or goal.component_goal_tolerance:
            message = "this arm has no multi-DOF joints (multi_dof_trajectory and component tolerances must be empty)"
            raise TrajectoryRefused(INVALID_JOINTS, message)
        if len(goal.trajectory.points) > p["max_points"]:
            message = f"a trajectory has at most {p['max_points']} points, got {len(goal.trajectory.points)}"
            raise TrajectoryRefused(INVALID_GOAL, message)
        if any(len(point.effort) for point in goal.trajectory.points):
            raise TrajectoryRefused(INVALID_GOAL, "efforts in trajectory points are not supported")
        with ex.lock:
            t_now, q_now, _ = ex.state
        path = self.path_defaults.resolve(_tolerances(goal.path_tolerance), ex.joint_names, "path_tolerance")
        target = self.goal_defaults.resolve(_tolerances(goal.goal_tolerance), ex.joint_names, "goal_tolerance")
        points = [
            Waypoint(pt.positions, pt.velocities, pt.accelerations, time_to_sec(pt.time_from_start))
            for pt in goal.trajectory.points
        ]
        waypoints = order_waypoints(goal.trajectory.joint_names, ex.joint_names, points, q_now, path.position)
        given = time_to_ns(goal.trajectory.header.stamp) != 0
        stamp = ex.clock.from_msg(goal.trajectory.header.stamp) if given else t_now
        if stamp < t_now - p["start_slack"]:
            raise TrajectoryRefused(
                OLD_HEADER_TIMESTAMP,
                f"the trajectory starts at {stamp:.3f} s, {t_now - stamp:.3f} s before now "
                f"({t_now:.3f} s of sim time); it must start now or later (stamp 0 means now)",
            )
        reference = JointTrajectoryReference(max(stamp, t_now), q_now, waypoints)  # on ex.clock
        time_tolerance = time_to_sec(goal.goal_time_tolerance) or p["goal_time_tolerance"]
        return JointTrajectoryRun(ex.model, ex.arm, reference, path, target, time_tolerance)

    def destroy(self) -> None:
        """Destroy the action server."""
        self.server.destroy()


def _tolerances(tolerances) -> list[tuple[str, float, float]]:
    """``(name, position, velocity)`` of ``control_msgs/JointTolerance`` messages."""
    return [(t.name, t.position, t.velocity) for t in tolerances]


def _point(
    positions: np.ndarray, velocities: np.ndarray, accelerations: np.ndarray | None, time_from_start: float
) -> JointTrajectoryPoint:
    point = JointTrajectoryPoint(positions=positions.tolist(), velocities=velocities.tolist())
    if accelerations is not None:
        point.accelerations = accelerations.tolist()
    ns = int(round(time_from_start * 1e9))
    point.time_from_start = Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
    return point


def _fill_feedback(feedback: FollowJointTrajectory.Feedback, state, now: Time) -> None:
    """Desired, actual and error (desired - actual) joint states of the latest command, stamped ``now``."""
    (q_ref, dq_ref, ddq_ref), (q, dq) = state.desired, state.actual
    t = max(state.time_from_start, 0.0)
    feedback.header.stamp = now
    feedback.desired = _point(q_ref, dq_ref, ddq_ref, t)
    feedback.actual = _point(q, dq, None, t)
    feedback.error = _point(q_ref - q, dq_ref - dq, None, t)

"""arm_executor: IK and computed-torque execution of one arm's Cartesian rollouts and joint trajectories.

Run once per arm, in namespace ``left`` or ``right`` (ROS names
``/left/arm_executor`` and ``/right/arm_executor``). Action
``~/execute_rollout`` (symlearn_msgs/ExecuteRollout) takes a
CartesianRollout: end-effector positions every ``dt`` from a common start
time on sim time. The executor solves IK (damped least squares, position
first, gripper orientation held to the given one, joint limits), approaches
the first point so that it arrives exactly at the start time, and tracks the
joint reference with computed-torque control
``τ = M(q)(q̈_ref + K_d ė + K_p e) + h(q, q̇)`` on every ``/joint_states``
message, publishing ``/<arm>_effort_controller/commands``. Between rollouts
it holds the arm where it is. A rollout that releases what it holds at the
end (``release_at_end``) carries it from its start: planning it, the executor
sends the gripper's close for the start time and its open for the last point's
(``/<arm>/gripper_command``, timed: :mod:`~symlearn_ros.nodes.gripper`); one
that ends early opens it at once. The result reports the executed path, the
tracking error and the trajectory's joint accelerations; a point the arm
cannot reach or a reference above the joint limits is a failed result with
the reason, and the arm keeps holding. The feedback's ``tracking_error`` is
the end-effector distance [m] from the commanded point at the latest sample time.

The same arm takes ``control_msgs/action/FollowJointTrajectory`` goals on
``/<arm>_arm_controller/follow_joint_trajectory``
(:mod:`symlearn_ros.nodes.follow_joint_trajectory`), on the same loop. One
motion per arm at a time across both actions: the goal being planned or
executed, of either action, holds the arm's single goal slot (see
:class:`GoalSlot`), and a goal of either action is rejected
while the ROS-free core has a motion (:attr:`ArmRolloutExecutor.active`).
"""

from __future__ import annotations

import threading
import time

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Quaternion
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.impl.rcutils_logger import RcutilsLogger
from scipy.spatial.transform import Rotation
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from symlearn_msgs.action import ExecuteRollout
from symlearn_msgs.msg import RolloutResult
from symlearn_ros.nodes.cdr import EffortCommandCodec, JointStateCodec
from symlearn_ros.nodes.common import (
    CONTROL_QOS,
    CONTROL_SUB_QOS,
    MotionClock,
    Param,
    array_to_points,
    declare_parameters,
    points_to_array,
    run_node,
    time_to_ns,
)
from symlearn_ros.nodes.follow_joint_trajectory import FollowJointTrajectoryServer
from symlearn_ros.nodes.gripper import gripper_command
from symlearn_ros.nodes.rt_loop import FastTake, RtLoopNode
from symlearn_ros.robot.model import ARMS, DualArmModel, find_robot_dir
from symlearn_ros.robot.rollout_execution import ArmRolloutExecutor, RolloutOutcome, StartTooSoon

#: In-process (composed): control steps between two looks at whether the effort topic has a subscriber (the
#: publication follows a new one within 0.1 s at 500 Hz; the look is a graph query, too dear for every step).
MATCH_CHECK_PERIOD = 50
#: In-process (composed): longest wall time [s] the control step of a state past a goal's motion start waits for
#: that goal to be planned (:class:`PlanGate`). A liveness bound, not a model value: a plan takes tens to hundreds
#: of ms, and one slower than this (a stalled process) starts late, as without the gate, and is logged so. Under
#: the learner's 3 s of silent clock after which a robot counts as down (``rollout_orchestration.DOWN_AFTER``).
PLAN_WAIT = 2.0

PARAMS = [
    Param(
        "arm",
        "",
        "left or right (default: the last part of the node's namespace, /left or /robot1/left)",
        choices=("", "left", "right"),
    ),
    Param("robot_dir", "", "folder with baxter_dual_arm.urdf/.yaml (default: installed share/symlearn_ros/urdf)"),
    Param("ik_tolerance", 0.001, "largest accepted IK position error [m]", range=(1e-6, 0.1)),
    Param("feedback_rate", 10.0, "action feedback rate [Hz, wall time]", range=(0.1, 1000.0)),
    Param(
        "state_timeout", 5.0, "wall seconds without /joint_states after which a rollout is aborted", range=(0.0, 3600.0)
    ),
    Param(
        "max_points", 10000, "largest accepted number of points in a rollout or joint trajectory", range=(2, 1_000_000)
    ),
    Param(
        "path_tolerance",
        0.1,
        "FollowJointTrajectory: default largest joint position error while the trajectory runs [rad]",
        range=(0.0, 10.0),
    ),
    Param(
        "goal_tolerance",
        0.01,
        "FollowJointTrajectory: default largest joint position error at the goal [rad]",
        range=(0.0, 10.0),
    ),
    Param(
        "goal_velocity_tolerance",
        0.01,
        "FollowJointTrajectory: default largest joint speed at the goal [rad/s]",
        range=(0.0, 100.0),
    ),
    Param(
        "goal_time_tolerance",
        1.0,
        "FollowJointTrajectory: default time after the end by which the goal must be reached [s]",
        range=(0.0, 3600.0),
    ),
    Param(
        "start_slack",
        0.1,
        "FollowJointTrajectory: a start stamp at most this far in the past [s of sim time] means now",
        range=(0.0, 60.0),
    ),
]


class PlanGate:
    """A rollout goal accepted in-process and not yet planned: the sim bridge's loop, which calls
    :meth:`ArmExecutor.control`, holds at the first state past the goal's motion start until the plan is in.

    In lockstep the next state waits for both arms' answers; in the composed process the answer is a call, so
    waiting in it holds the simulation. A goal timed from a reset is then planned from its hold point however
    long its scheduling and IK take in wall time, and a run with a seed repeats step for step (without the gate,
    a lockstep at 5x real time passed the motion start during planning in about 1 of 15 rollouts of the main
    job). Separate processes keep answering while they plan (a robot's control loop must not wait).
    """

    def __init__(self, rollout_id: str, start_ns: int) -> None:
        self.rollout_id, self.start_ns = rollout_id, start_ns
        self.planned = threading.Event()
        self.waiting = False  # the loop waits at it: its state is fresh, however long ago it came

    def holds(self, stamp_ns: int) -> bool:
        """Whether the state of ``stamp_ns`` [ns of sim time] must wait for the plan (it is past the start)."""
        return stamp_ns > self.start_ns and not self.planned.is_set()


class GoalSlot:
    """One goal planned or executed at a time, across actions (ros2/examples' ``server_single_goal``).

    :meth:`accept` is the action servers' ``handle_accepted_callback``: the first goal accepted while
    none is active takes the slot; a goal accepted meanwhile is executed only to be refused as busy
    (an accepted goal must be executing before it can be aborted).
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._goal_handle = None  # the goal being planned or executed

    def accept(self, goal_handle) -> None:
        """Give ``goal_handle`` the slot if it is free, and execute it."""
        with self._lock:
            if self._goal_handle is None or not self._goal_handle.is_active:
                self._goal_handle = goal_handle
        goal_handle.execute()

    def holds(self, goal_handle) -> bool:
        """Whether ``goal_handle`` holds the slot (the others are refused as busy)."""
        with self._lock:
            return goal_handle is self._goal_handle


class ArmJointStates:
    """Picks one arm's joints out of ``/joint_states`` messages and refuses malformed ones (logged).

    Parameters
    ----------
    arm : str
        ``"left"`` or ``"right"``, for the log.
    joint_names : list of str
        The arm's 7 joint names, in the order of its states.
    logger : RcutilsLogger
        Where refused messages are logged.
    """

    def __init__(self, arm: str, joint_names: list[str], logger: RcutilsLogger) -> None:
        self.arm, self.joint_names, self.logger = arm, joint_names, logger
        self._index: np.ndarray | None = None
        self._names_seen: list[str] = []  # the names of the last /joint_states (identity: the fast path)

    def select(self, names: list[str], pos: np.ndarray, vel: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """The arm's ``(q, dq)`` from one message's names, positions and velocities, or None if unusable."""
        if names is not self._names_seen and names != self._names_seen:
            self._names_seen = names
            try:
                self._index = np.array([names.index(n) for n in self.joint_names])
            except ValueError:
                self._index = None
                missing = [n for n in self.joint_names if n not in names]
                self.logger.error(
                    f"/joint_states does not carry the {self.arm} arm's joints {missing}: not controlling"
                )
        if self._index is None:
            return None
        if pos.size != len(names) or vel.size != len(names):
            self.logger.error(
                "/joint_states with position/velocity of the wrong length: ignored", throttle_duration_sec=5.0
            )
            return None
        q, dq = pos[self._index], vel[self._index]
        if not np.isfinite(q.sum() + dq.sum()):
            self.logger.error("/joint_states with NaN/inf: ignored", throttle_duration_sec=5.0)
            return None
        return q, dq


class ArmExecutor(RtLoopNode):
    """One arm's executor (see module docstring).

    Parameters
    ----------
    namespace : str
        The node's namespace, ``left`` or ``right`` (a robot's ``robot1/left``; a ``__ns`` remapping of the
        command line wins).
    in_process : bool
        The sim bridge of this process calls :meth:`control` with each joint state and applies its torques
        (:mod:`~symlearn_ros.nodes.composed_robot`): no ``/joint_states`` subscription and no loop thread
        of its own; the effort commands are published only while a subscriber is matched (rclcpp's
        intra-process rule). False: the executor's loop takes ``/joint_states`` and publishes every command.
    """

    def __init__(self, namespace: str = "", in_process: bool = False) -> None:
        super().__init__("arm_executor", namespace=namespace)
        p = declare_parameters(self, PARAMS)
        arm = p["arm"] or self.get_namespace().rsplit("/", 1)[-1]  # /left, or a robot's /robot1/left
        if arm not in ARMS:
            raise ValueError(f"arm must be 'left' or 'right' (parameter arm or namespace), got {arm!r}")
        self.arm, self.p = arm, p
        self.model = DualArmModel(find_robot_dir(p["robot_dir"] or None))
        self.executor_core = ArmRolloutExecutor(self.model, arm, p["ik_tolerance"])
        self.home_rotation = self.model.fk(arm, self.model.config(arm).home)[1]
        self.joint_names = list(self.model.config(arm).joint_names)
        self.lock = threading.Lock()
        self.finished = threading.Event()
        self.state_arrived = threading.Event()  # set by the control loop on a joint state (see wait_fresh_state)
        self.slot = GoalSlot()  # one motion of either action at a time
        self.clock = MotionClock()  # the core's time: seconds from the latest rollout's motion start
        self.state: tuple[float, np.ndarray, np.ndarray] | None = None  # t [s of self.clock], q, dq
        self.state_ns = 0
        self.state_wall = 0.0
        self.arm_states = ArmJointStates(arm, self.joint_names, self.get_logger())

        self.group = ReentrantCallbackGroup()
        self.pub_gripper = self.create_publisher(JointTrajectory, f"/{arm}/gripper_command", 10)
        self._server = ActionServer(
            self,
            ExecuteRollout,
            "~/execute_rollout",
            self._execute,
            goal_callback=self._check_goal,
            handle_accepted_callback=self.slot.accept,
            cancel_callback=lambda _g: CancelResponse.ACCEPT,
            callback_group=self.group,
        )
        self.trajectories = FollowJointTrajectoryServer(self)
        # Control path on a hidden node that no executor spins (see rt_loop).
        self._create_rt_node()
        self.effort_codec = EffortCommandCodec(7)
        self.pub_effort = self.rt_node.create_publisher(
            Float64MultiArray, f"/{arm}_effort_controller/commands", CONTROL_QOS
        )
        self.in_process = in_process
        self.gate: PlanGate | None = None  # in-process: the rollout goal accepted and not yet planned
        self.controls = 0  # calls of control()
        self.effort_matched = False  # in-process: whether the effort topic had a subscriber at the last look
        if in_process:
            self.running = True
        else:
            self.sub_state = self.rt_node.create_subscription(
                JointState, "/joint_states", lambda _m: None, CONTROL_SUB_QOS, raw=True
            )
            self.state_codec = JointStateCodec(self.model.joint_names)
            self.fast = FastTake(self.rt_node, [self.sub_state])
            self._start_loop(f"{arm}_control")
        states = "the sim bridge's joint states, in-process" if in_process else "/joint_states"
        self.get_logger().info(
            f"{arm} arm executor ready: computed-torque control on {states}, "
            f"/{arm}_arm_controller/follow_joint_trajectory"
        )

    # ---------------------------------------------------------------- loop
    def _run_loop(self) -> None:
        while self.running:
            for _, raw in self.fast.take(0.1):
                self.control(*self.state_codec.decode(raw))

    def control(self, stamp_ns: int, names: list[str], pos: np.ndarray, vel: np.ndarray) -> np.ndarray | None:
        """Answer one joint state: the arm's torques (7,) [N m], published as its effort command (in-process: while
        a subscriber is matched); None if the state is unusable (:class:`ArmJointStates`: nothing published).

        Parameters
        ----------
        stamp_ns : int
            The state's stamp [ns of sim time], which the command answers.
        names : list of str
            The joint names of ``pos`` and ``vel`` (both arms').
        pos, vel : numpy.ndarray
            Joint positions [rad] and velocities [rad/s], shape (len(names),).
        """
        state = self.arm_states.select(names, pos, vel)
        if state is None:
            return None
        gate = self.gate
        if gate is not None and gate.holds(stamp_ns):
            gate.waiting = True  # the state source is alive, and waits (see wait_fresh_state)
            self.state_arrived.set()
            if not gate.planned.wait(PLAN_WAIT):
                self._close_gate(gate)  # late: planned from the hold point, the arm held past its start (logged)
        with self.lock:
            t = self.clock.seconds(stamp_ns)
            tau = self.executor_core.command(t, *state)
            self.state, self.state_ns = (t, state[0], state[1]), stamp_ns
            self.state_wall = time.monotonic()
            if not self.state_arrived.is_set():
                self.state_arrived.set()
            if self.executor_core.done or self.executor_core.failure or self.trajectories.ended():
                self.finished.set()
        if self.in_process and self.controls % MATCH_CHECK_PERIOD == 0:  # a graph query: not every step
            self.effort_matched = self.pub_effort.get_subscription_count() > 0
        self.controls += 1
        if not self.in_process or self.effort_matched:
            self.pub_effort.publish(self.effort_codec.encode(tau, stamp_ns))
        return tau

    # -------------------------------------------------------------- action
    def _check_goal(self, goal: ExecuteRollout.Goal) -> GoalResponse:
        r = goal.rollout
        if r.arm and r.arm != self.arm:
            self.get_logger().warning(
                f"rejected rollout {r.rollout_id!r} for arm {r.arm!r}: this is the {self.arm} executor"
            )
            return GoalResponse.REJECT
        if self.executor_core.active:
            self.get_logger().warning(f"rejected rollout {r.rollout_id!r}: rollout still running")
            return GoalResponse.REJECT
        motion_start = time_to_ns(r.header.stamp)
        if self.in_process and motion_start > 0 and self.gate is None:
            self.gate = PlanGate(r.rollout_id, motion_start)
        return GoalResponse.ACCEPT

    def _close_gate(self, gate: PlanGate | None) -> None:
        """Let the loop past ``gate`` (planned, refused or given up); no-op for None."""
        if gate is not None:
            gate.planned.set()
            if self.gate is gate:
                self.gate = None

    def _own_gate(self, r) -> PlanGate | None:
        """The gate of rollout ``r``, if it holds one."""
        gate = self.gate
        mine = gate is not None and gate.rollout_id == r.rollout_id and gate.start_ns == time_to_ns(r.header.stamp)
        return gate if mine else None

    def _execute(self, goal_handle) -> ExecuteRollout.Result:
        gate = self._own_gate(goal_handle.request.rollout)
        try:
            return self._execute_rollout(goal_handle, gate)
        finally:
            self._close_gate(gate)

    def _execute_rollout(self, goal_handle, gate: PlanGate | None) -> ExecuteRollout.Result:
        """:meth:`_execute`, ``gate`` (this goal's, or None) closed once the rollout is planned and started."""
        r = goal_handle.request.rollout
        result = ExecuteRollout.Result()
        result.result.rollout_id, result.result.arm, result.result.dt = r.rollout_id, self.arm, r.dt
        result.result.start_time = r.start_time
        if not self.slot.holds(goal_handle):
            busy = "another rollout is being planned or executed"
            return _abort(goal_handle, result, busy, RolloutResult.FAILURE_BUSY, self.get_logger())
        if not 2 <= len(r.positions) <= self.p["max_points"]:
            what = f"a rollout needs 2 to {self.p['max_points']} points, got {len(r.positions)}"
            return _abort(goal_handle, result, what, RolloutResult.FAILURE_PATH, self.get_logger())
        if not self.wait_fresh_state(gate):
            what = (
                f"no /joint_states for {self.p['state_timeout']} s" if self.state else "no /joint_states received yet"
            )
            return _abort(goal_handle, result, what, RolloutResult.FAILURE_TRANSIENT, self.get_logger())
        try:
            self._begin(r)
        except StartTooSoon as exc:
            return _abort(goal_handle, result, str(exc), RolloutResult.FAILURE_START_TOO_SOON, self.get_logger())
        except ValueError as exc:  # the path itself (IK, limits, workspace) or a malformed rollout
            return _abort(goal_handle, result, str(exc), RolloutResult.FAILURE_PATH, self.get_logger())
        self._close_gate(gate)
        stopped = self._track(goal_handle, result)
        with self.lock:
            failure = self.executor_core.failure
            outcome = None if failure or stopped is not None else self.executor_core.outcome()
        if outcome is None and r.release_at_end:  # ended early: open now (this drops the pending open and close)
            self.pub_gripper.publish(gripper_command(self.arm, True, Time()))
        if stopped is not None:
            return stopped
        if outcome is None:  # the arm was moved away (simulator reset) during the rollout
            return _abort(goal_handle, result, failure, RolloutResult.FAILURE_TRANSIENT, self.get_logger())
        _pack_outcome(result.result, outcome)
        goal_handle.succeed()
        self.get_logger().info(
            f"rollout {r.rollout_id!r} done: RMS tracking error {outcome.rms_error * 1e3:.2f} mm (max "
            f"{outcome.max_error * 1e3:.2f} mm)"
        )
        return result

    def wait_fresh_state(self, gate: PlanGate | None = None) -> bool:
        """Wait (up to ``state_timeout``) for a joint state at most 0.2 s old: after a simulator or robot-driver
        restart the last one is stale (and from another clock) until the new publisher is discovered. A loop
        waiting at ``gate`` (this goal's) has a fresh state."""
        deadline = time.monotonic() + self.p["state_timeout"]
        while self.state is None or time.monotonic() - self.state_wall > 0.2:
            if gate is not None and gate.waiting and self.state is not None:
                return True
            self.state_arrived.clear()
            if not self.state_arrived.wait(max(deadline - time.monotonic(), 0.0)):
                return False
        return True

    def _begin(self, r) -> None:
        """Plan ``r`` from the hold point at ``r.header.stamp`` if still to come, else from now; start it.

        From the hold point the plan is the same whenever the goal arrived, and time is counted from that
        stamp on (:class:`MotionClock`), so that the motion is the same floats after any reset."""
        rotation = _rotation(r.orientation) if r.use_orientation else self.home_rotation
        motion_start = time_to_ns(r.header.stamp)
        with self.lock:
            hold = self.executor_core.hold_position
            from_hold = hold is not None and motion_start > self.state_ns
            if from_hold:
                self.executor_core.rebase(self.clock.move_origin(motion_start))
                self.state = (self.clock.seconds(self.state_ns), *self.state[1:])
            t_now, q_now, _ = self.state
            state_ns = self.state_ns
        if from_hold:
            t_now, q_now = 0.0, hold
        elif motion_start > 0:  # timed from a reset, but that instant has passed or the arm was not holding
            why = (
                f"arrived after its approach was to begin ({motion_start * 1e-9:.3f} s; the arm's state is of "
                f"{state_ns * 1e-9:.3f} s)"
                if hold is not None
                else "came while the arm was not holding still"
            )
            self.get_logger().warning(
                f"rollout {r.rollout_id!r} {why}: planned from the state now, so a run with this seed may not repeat "
                "step for step"
            )
        # Plan (IK of every point) outside the lock: the control loop keeps answering meanwhile.
        plan = self.executor_core.plan(
            points_to_array(r.positions), r.dt, self.clock.from_msg(r.start_time), t_now, q_now, rotation
        )
        with self.lock:
            self.finished.clear()
            self.executor_core.begin(plan)
            held = self.state[0] - t_now if from_hold else 0.0  # > 0: steps past the approach's start were held
        if held > 0.0:
            self.get_logger().warning(
                f"rollout {r.rollout_id!r} planned {held:.3f} s of sim time after its approach was to begin (the arm "
                "held meanwhile): a run with this seed may not repeat step for step"
            )
        if r.release_at_end:  # carried from the start to the last point: the sim applies both at those sim times
            self.pub_gripper.publish(gripper_command(self.arm, False, self.clock.to_msg(plan.sample_times[0])))
            self.pub_gripper.publish(gripper_command(self.arm, True, self.clock.to_msg(plan.sample_times[-1])))

    def _track(self, goal_handle, result: ExecuteRollout.Result) -> ExecuteRollout.Result | None:
        """Publish feedback until the rollout is over (None), or cancel or abort it (its result)."""
        feedback = ExecuteRollout.Feedback()
        period = 1.0 / max(self.p["feedback_rate"], 0.1)
        while not self.finished.wait(period):
            if goal_handle.is_cancel_requested or not self.running:
                with self.lock:
                    self.executor_core.cancel()
                goal_handle.canceled()
                result.result.message, result.result.failure = "canceled", RolloutResult.FAILURE_TRANSIENT
                return result
            if time.monotonic() - self.state_wall > self.p["state_timeout"]:
                with self.lock:
                    self.executor_core.cancel()
                what = f"no /joint_states for {self.p['state_timeout']} s: rollout aborted"
                return _abort(goal_handle, result, what, RolloutResult.FAILURE_TRANSIENT, self.get_logger())
            with self.lock:
                feedback.progress = self.executor_core.progress(self.state[0])
                feedback.tracking_error = self.executor_core.tracking_error()
            goal_handle.publish_feedback(feedback)
        return None

    def close(self) -> None:
        """Stop the control thread and the action servers."""
        super().close()
        self._server.destroy()
        self.trajectories.destroy()


def _abort(goal_handle, result: ExecuteRollout.Result, message: str, failure: int, logger) -> ExecuteRollout.Result:
    """Abort the goal with ``message`` and the ``RolloutResult.FAILURE_*`` kind ``failure``; log it."""
    result.result.success = False
    result.result.message = message
    result.result.failure = failure
    logger.warning(f"rollout {result.result.rollout_id!r}: {message}")
    goal_handle.abort()
    return result


def _rotation(q: Quaternion) -> np.ndarray:
    """The rotation matrix (3, 3) of a unit quaternion (ValueError otherwise)."""
    quat = np.array([q.x, q.y, q.z, q.w])
    if not (np.all(np.isfinite(quat)) and abs(np.linalg.norm(quat) - 1.0) < 1e-3):
        raise ValueError(f"orientation must be a unit quaternion, got {quat.tolist()}")
    return Rotation.from_quat(quat).as_matrix()


def _pack_outcome(res: RolloutResult, outcome: RolloutOutcome) -> None:
    """Fill a successful RolloutResult from the executor's outcome (paths (N, 3) [m], joints row-major (N x 7))."""
    res.success, res.message = True, "done"
    res.executed_positions = array_to_points(outcome.executed)
    res.rms_tracking_error, res.max_tracking_error = outcome.rms_error, outcome.max_error
    res.n_joints = 7
    res.joint_accelerations = outcome.joint_accelerations.reshape(-1).tolist()
    res.joint_positions = outcome.joint_positions.reshape(-1).tolist()
    res.header.stamp = res.start_time


def main(argv: list[str] | None = None) -> int:
    """Entry point (``ros2 run symlearn_ros arm_executor --ros-args -r __ns:=/left``)."""
    return run_node(ArmExecutor, "arm_executor", __doc__, PARAMS, argv)


if __name__ == "__main__":
    raise SystemExit(main())

"""learner: the ProMP / symmetry learner that drives the rollouts.

``~/start_learning`` (symlearn_msgs/StartLearning) validates the request,
gets the task's recorded demonstrations (``demo_source``: from the recorder
over ROS, see :mod:`~symlearn_ros.nodes.demo_source`, or from the data
folder; the run keeps a copy of them), fits the ProMPs, estimates or
selects the symmetry surface, builds the strategy (DL, SL or RSL) and starts
the run on its worker thread (one long-lived thread runs every run, see
:class:`~symlearn_ros.run_loop.RunWorker`); it answers at once with the run id. For every
rollout the worker resets the scene (towel), sends both arms' Cartesian
rollouts to ``/left/arm_executor`` and ``/right/arm_executor`` with one common
start time, asks ``/reward_evaluator/evaluate`` for the reward, and after each
update publishes ``~/progress`` (LearningProgress), checkpoints the run and
refreshes ``~/markers`` (mean trajectories and surface, for RViz). At the end
it writes ``report.md`` and plots in the run folder. ``~/stop`` stops the
current run after its current rollouts (resume it later with its run id);
``~/status`` reports any run's state. Killed and restarted, the learner
resumes a run from its last checkpoint (``resume_run_id``). With several robots (``robots``: their
namespaces) an update's rollouts run on whichever robot is free (:mod:`symlearn_ros.rollout_dispatch`), each
robot's names under its namespace, and the node's clock follows robot0's; ``reset_every_rollout`` resets the
sim before every rollout, so that a result does not depend on which robot ran the rollout. A robot that is
down (its ``/clock`` silent, or an executor's action server gone; looked at every second) takes no rollout,
the rollout it was running goes to another robot, and the log says so; it takes rollouts again once it is
back. The only robot is waited for instead (the supervisor respawns its nodes).

The node is an adapter: the run's course is :mod:`symlearn_ros.run_loop`, a
rollout's course and its retry policy :mod:`symlearn_ros.rollout_orchestration`
(ROS-free), with the ROS calls of :mod:`symlearn_ros.nodes.rollout_backend`.
Rollouts are timed on the simulator's ``/clock``; the stamps of progress and
markers come from the node's clock, like every node's (sim time with
``use_sim_time``).
"""

from __future__ import annotations

import threading
from pathlib import Path

from rclpy.callback_groups import CallbackGroup, ReentrantCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from symlearn_msgs.msg import LearningProgress
from symlearn_msgs.srv import LearningStatus, StartLearning
from symlearn_ros.nodes.common import LATCHED_QOS, Param, declare_parameters, run_node
from symlearn_ros.nodes.demo_source import demo_source
from symlearn_ros.nodes.markers import path_markers, surface_markers
from symlearn_ros.nodes.rollout_backend import RosRolloutBackend
from symlearn_ros.nodes.rt_loop import ClockFollower
from symlearn_ros.reps import load_kernels
from symlearn_ros.robot.model import COMMAND_MARGIN, DualArmModel, find_robot_dir
from symlearn_ros.robot_names import robot_name
from symlearn_ros.rollout_dispatch import WATCH_PERIOD, RolloutDispatcher
from symlearn_ros.rollout_orchestration import DualArmRollouts, RolloutSettings
from symlearn_ros.run import (
    LearningRun,
    RunConfig,
    interrupted_runs,
    read_state,
    resume_run,
    start_run,
    surface_summary,
)
from symlearn_ros.run_loop import RunLoop, RunWorker
from symlearn_ros.sim_clock import SimClock
from symlearn_ros.storage import confined_path
from symlearn_ros.tasks import task_spec

PARAMS = [
    Param(
        "data_dir",
        "symlearn_data",
        "data directory: runs in <data_dir>/runs (each with a copy of its demos); demos in <data_dir>/demos with "
        "demo_source files",
    ),
    Param(
        "demo_source",
        "recorder",
        "where a new run's demonstrations come from: recorder (/demo_recorder/list and /demo_recorder/get, so the "
        "recorder may run on another host) or files (<data_dir>/demos, a folder shared with the recorder)",
        choices=("recorder", "files"),
    ),
    Param(
        "approach_time",
        2.0,
        "sim seconds between sending a rollout and its common start time (the arms approach its first point)",
        range=(0.1, 60.0),
    ),
    Param(
        "approach_time_after_reset",
        0.5,
        "approach time for tasks whose scene is reset before every rollout (the arms start where the demonstrations "
        "start, millimetres to centimetres from a rollout's start)",
        range=(0.1, 60.0),
    ),
    Param(
        "rollout_timeout",
        120.0,
        "wall seconds after which a rollout that has not finished counts as failed",
        range=(1.0, 86400.0),
    ),
    Param(
        "service_timeout",
        30.0,
        "wall seconds to wait for the reset and reward services, and for the recorder's (demo_source recorder)",
        range=(0.1, 3600.0),
    ),
    Param(
        "result_grace",
        5.0,
        "sim seconds after a rollout's last sample by which both arms' results must have arrived (a dead executor "
        "fails the rollout then, not after rollout_timeout)",
        range=(0.0, 600.0),
    ),
    Param(
        "retry_pause",
        2.0,
        "wall seconds to wait before proposing again an iteration none of whose rollouts could be scored",
        range=(0.0, 3600.0),
    ),
    Param("robot_dir", "", "folder with baxter_dual_arm.urdf/.yaml (its workspace box bounds the commanded positions)"),
    Param(
        "robots",
        [""],
        "namespaces of the robots the rollouts run on, each rollout on whichever is free (robot0: /robot0/clock, "
        "/robot0/sim_bridge/reset ...); [''] is the only robot's names (/clock, /sim_bridge/reset ...); symlearn up "
        "--robots N sets it",
    ),
    Param(
        "reset_every_rollout",
        False,
        "reset the sim before every rollout, also of a task without a scene (path tasks: arms at home), so that a "
        "rollout's result does not depend on the robot's previous rollout; symlearn up --robots N (N > 1) sets it",
    ),
    Param(
        "resume_interrupted",
        False,
        "at start, resume the interrupted run whose state changed last (a supervisor restarted the learner)",
    ),
]

STATE = {
    "running": LearningProgress.STATE_RUNNING,
    "completed": LearningProgress.STATE_COMPLETED,
    "stopped": LearningProgress.STATE_STOPPED,
    "failed": LearningProgress.STATE_FAILED,
}


class RobotLink:
    """One robot as the learner sees it: its clock, followed on its ``/clock``, and its rollouts.

    Parameters
    ----------
    node : rclpy.node.Node
        The learner node (its clients and the clock follower's hidden node).
    robot : str
        The robot's namespace ("": the only robot's names).
    settings : RolloutSettings
    stop : threading.Event
        The run's stop request.
    group : rclpy.callback_groups.CallbackGroup
        Callback group of the clients.
    hand_over : bool
        Other robots take this one's rollouts while it is down (``DualArmRollouts``' ``hand_over``).
    """

    def __init__(
        self,
        node: Node,
        robot: str,
        settings: RolloutSettings,
        stop: threading.Event,
        group: CallbackGroup,
        hand_over: bool = False,
    ) -> None:
        self.clock = SimClock()
        # Not on the executor: see ClockFollower.
        role = f"clock_{robot}" if robot else "clock"
        self.follower = ClockFollower(node, self.clock.tick, role, topic=robot_name(robot, "/clock"))
        backend = RosRolloutBackend(node, settings.service_timeout, group, robot)
        self.rollouts = DualArmRollouts(backend, self.clock, settings, stop, node.get_logger(), hand_over)


class Learner(Node):
    """Learner node (see module docstring): services, progress and markers around a :class:`RunLoop`."""

    def __init__(self) -> None:
        super().__init__("learner")
        self.p = declare_parameters(self, PARAMS)
        self.data_dir = Path(self.p["data_dir"])
        self.runs_dir = self.data_dir / "runs"
        self.runs_dir.mkdir(parents=True, exist_ok=True)
        group = ReentrantCallbackGroup()
        self.demos = demo_source(self.p["demo_source"], self, self.data_dir, self.p["service_timeout"], group)
        self.lock = threading.Lock()
        self.stop_requested = threading.Event()
        self.current: LearningRun | None = None
        self.last_progress: dict[str, LearningProgress] = {}
        self.pub_progress = self.create_publisher(LearningProgress, "~/progress", LATCHED_QOS)
        self.pub_markers = self.create_publisher(MarkerArray, "~/markers", LATCHED_QOS)
        settings = self._rollout_settings()
        several = len(self.p["robots"]) > 1
        self.robots = [
            RobotLink(self, robot, settings, self.stop_requested, group, several) for robot in self.p["robots"]
        ]
        self.dispatcher = RolloutDispatcher(
            [r.rollouts for r in self.robots], self.stop_requested, self.get_logger(), list(self.p["robots"])
        )
        if several:  # steady time: a robot's /clock may be the one that stopped
            self._watch_timer = self.create_timer(
                WATCH_PERIOD,
                self.dispatcher.watch,
                callback_group=group,
                clock=Clock(clock_type=ClockType.STEADY_TIME),
            )
        self.loop = RunLoop(
            self.dispatcher,
            self,
            self.demos,
            self.data_dir / "rollouts",
            self.p["retry_pause"],
            self.stop_requested,
            self.get_logger(),
            self.p["reset_every_rollout"],
        )
        self.worker = RunWorker(self.loop.run)
        self.create_service(StartLearning, "~/start_learning", self._on_start, callback_group=group)
        self.create_service(Trigger, "~/stop", self._on_stop, callback_group=group)
        self.create_service(LearningStatus, "~/status", self._on_status, callback_group=group)
        interrupted = sorted(
            interrupted_runs(self.runs_dir), key=lambda r: (self.runs_dir / r / "state.json").stat().st_mtime
        )
        resume = interrupted.pop() if interrupted and self.p["resume_interrupted"] else None
        for run_id in interrupted:
            self.get_logger().warning(
                f"run {run_id} was interrupted; resume it with StartLearning.resume_run_id = {run_id!r}"
            )
        if (
            resume is not None
        ):  # once the node spins, through the service's own path (steady time: /clock may be silent)
            self._resume_timer = self.create_timer(
                0.1, lambda: self._resume(resume), callback_group=group, clock=Clock(clock_type=ClockType.STEADY_TIME)
            )
        load_kernels()  # numba's import and cache read now, not inside the first run's first update
        self.get_logger().info(f"learner ready; runs go to {self.runs_dir}")

    def _resume(self, run_id: str) -> None:
        self._resume_timer.cancel()
        response = self._on_start(StartLearning.Request(resume_run_id=run_id), StartLearning.Response())
        if response.accepted:
            self.get_logger().info(f"resumed the interrupted run {run_id}")
        elif self.current is not None and self.current.run_id == run_id:
            self.get_logger().info(f"run {run_id} was resumed by a client's request first")
        else:
            self.get_logger().error(f"the interrupted run {run_id} could not be resumed: {response.message}")

    def _rollout_settings(self) -> RolloutSettings:
        workspace = DualArmModel(find_robot_dir(self.p["robot_dir"] or None)).workspace.shrunk(COMMAND_MARGIN)
        return RolloutSettings(
            approach_time=self.p["approach_time"],
            approach_time_after_reset=self.p["approach_time_after_reset"],
            rollout_timeout=self.p["rollout_timeout"],
            service_timeout=self.p["service_timeout"],
            result_grace=self.p["result_grace"],
            bounds=(workspace.lower, workspace.upper),
        )

    def destroy_node(self) -> None:
        """Stop following the robots' clocks, then destroy the node."""
        for robot in self.robots:
            robot.follower.close()
        super().destroy_node()

    # ------------------------------------------------------------ services
    def _on_start(self, request: StartLearning.Request, response: StartLearning.Response) -> StartLearning.Response:
        with self.lock:
            if self.worker.is_alive():
                response.accepted, response.message = (
                    False,
                    f"run {self.current.run_id if self.current else '?'} is still running; call ~/stop first",
                )
                return response
            try:
                run = self._open_run(request)
            except ValueError as exc:
                response.accepted, response.message = False, str(exc)
                self.get_logger().warning(f"start_learning refused: {exc}")
                return response
            except Exception as exc:
                response.accepted, response.message = False, f"start_learning failed: {type(exc).__name__}: {exc}"
                self.get_logger().error(response.message)
                return response
            self.current = run
            self.stop_requested.clear()
            self.worker.start(run)
        response.accepted, response.run_id = True, run.run_id
        response.message = _start_message(run)
        self.get_logger().info(f"run {run.run_id}: {response.message}")
        return response

    def _open_run(self, request: StartLearning.Request) -> LearningRun:
        if request.resume_run_id:
            return resume_run(self.runs_dir, request.resume_run_id)
        config = RunConfig(
            request.strategy,
            request.task,
            request.surface or "auto",
            int(request.n_updates),
            int(request.n_rollouts),
            int(request.n_reuse),
            float(request.epsilon),
            int(request.seed),
        ).validated()
        demos = self.demos.load_task(config.task, task_spec(config.task).n_steps)
        for problem in demos.problems:
            self.get_logger().warning(problem)
        return start_run(self.runs_dir, config, demos)

    def _on_stop(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if not self.worker.is_alive():
            response.success, response.message = False, "no run in progress"
            return response
        self.stop_requested.set()
        self.dispatcher.wake()  # a wait for a robot gives up now
        response.success = True
        response.message = f"stopping run {self.current.run_id} after its current rollout; resume it with its run id"
        return response

    def _on_status(self, request: LearningStatus.Request, response: LearningStatus.Response) -> LearningStatus.Response:
        run_id = request.run_id or (self.current.run_id if self.current else "")
        if not run_id:
            response.found, response.message = False, "no run yet"
            return response
        try:
            run_dir = confined_path(self.runs_dir, run_id)
        except ValueError as exc:
            response.found, response.message = False, str(exc)
            return response
        progress = self.last_progress.get(run_id)
        if progress is None and (run_dir / "state.json").is_file():
            try:
                progress = self._progress_msg(LearningRun.resume(run_dir))
            except ValueError as exc:
                response.found, response.message = False, str(exc)
                return response
        if progress is None:
            response.found, response.message = False, f"no run {run_id!r}"
            return response
        response.found, response.progress, response.run_dir = True, progress, str(run_dir.resolve())
        response.message = f"surface: {surface_summary(read_state(run_dir))}"
        return response

    # ----------------------------------------------------- progress, markers
    def _progress_msg(self, run: LearningRun, message: str = "") -> LearningProgress:
        msg = LearningProgress(
            run_id=run.run_id, strategy=run.config.strategy, task=run.config.task, surface=run.state["surface"]["kind"]
        )
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.state = STATE.get(run.state["status"], LearningProgress.STATE_RUNNING)
        msg.n_updates = run.config.n_updates
        msg.kl = msg.mean_reward = msg.ci95_low = msg.ci95_high = msg.mean_policy_reward = float("nan")
        history = run.history
        if history:
            h = history[-1]
            msg.update_index, msg.rewards = h.update_index, h.rewards
            msg.mean_reward, msg.ci95_low, msg.ci95_high, msg.kl = h.mean_reward, h.ci95_low, h.ci95_high, h.kl
        msg.message = message or run.state.get("message", "")
        return msg

    def progress(self, run: LearningRun, message: str = "") -> None:
        """Publish the run's progress on ``~/progress`` (RunObserver)."""
        msg = self._progress_msg(run, message)
        self.last_progress[run.run_id] = msg
        self.pub_progress.publish(msg)

    def policy_updated(self, run: LearningRun) -> None:
        """Publish the mean trajectories and surface on ``~/markers`` (RunObserver)."""
        left, right = run.strategy.mean_trajectories()
        stamp = self.get_clock().now().to_msg()
        markers = path_markers([("policy", left, right)], stamp, "policy_mean")
        surface = run.surface()
        if surface is not None:
            markers.markers += surface_markers(surface, stamp, center=0.5 * (left + right).mean(axis=0))
        self.pub_markers.publish(markers)


def _start_message(run: LearningRun) -> str:
    """What ``~/start_learning`` answers about an accepted run."""
    cfg = run.config
    message = (
        f"{cfg.strategy} on {cfg.task}: {cfg.n_updates} updates x {cfg.n_rollouts} rollouts, {run.state['n_params']} "
        "parameters, "
        f"surface {run.state['surface']['kind']}, resuming at iteration {run.next_index}"
    )
    skipped = run.state.get("demo_problems") or []
    if skipped and run.next_index == 0:
        message += f"; {len(run.state['demos'])} demos used, {len(skipped)} skipped: " + "; ".join(skipped)
    return message


def main(argv: list[str] | None = None) -> int:
    """Entry point (``ros2 run symlearn_ros learner``)."""
    return run_node(Learner, "learner", __doc__, PARAMS, argv)


if __name__ == "__main__":
    raise SystemExit(main())

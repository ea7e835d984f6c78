"""learner: the ProMP / symmetry learner that drives the rollouts.

``~/start_learning`` (symlearn_msgs/StartLearning) validates the request,
loads the task's recorded demonstrations, fits the ProMPs, estimates or
selects the symmetry surface, builds the strategy (DL, SL or RSL) and starts
the run in a worker thread; it answers at once with the run id. For every
rollout the worker resets the scene (towel), sends both arms' Cartesian
rollouts to ``/left/arm_executor`` and ``/right/arm_executor`` with one common
start time, asks ``/reward_evaluator/evaluate`` for the reward, and after each
update publishes ``~/progress`` (LearningProgress), checkpoints the run and
refreshes ``~/markers`` (mean trajectories and surface, for RViz). At the end
it writes ``report.md`` and plots in the run folder. ``~/stop`` stops the
current run after its current rollout (resume it later with its run id);
``~/status`` reports any run's state.

Rollout failure policy: a rollout whose execution or scoring fails (action
rejected or aborted; an executor whose result has not arrived
``result_grace`` sim seconds after the rollout's last sample, i.e. one that
died or hangs; a node not answering within ``rollout_timeout`` /
``service_timeout`` wall seconds) is tried once more, with a doubled approach
time if the approach was too fast, unless an executor refused its path for
good (unreachable, outside the workspace, above the joint limits: the same
path would be refused again). When one arm fails, the other arm's goal is
cancelled at once (it holds). If it fails for good or its retry fails too, its reward is NaN
and :class:`symlearn_ros.run.LearningRun` gives it the iteration's lowest
reward. No rollout is sent while ``/clock`` is silent (the sim or the robot
driver is down or restarting): the learner waits for it, up to
``rollout_timeout``. An iteration none of whose rollouts was scored is not counted: it is
proposed again (the same rollouts) after ``retry_pause`` seconds, so a run
waits for a restarted node instead of losing updates. Killed and restarted,
the learner resumes a run from its last checkpoint (``resume_run_id``); a run
killed after its last update gets its final rollout and report on resume.
"""

from __future__ import annotations

import shutil
import threading
import time
from pathlib import Path

import numpy as np
from geometry_msgs.msg import Quaternion
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.task import Future
from std_srvs.srv import Trigger
from symlearn_msgs.action import ExecuteRollout
from symlearn_msgs.msg import CartesianRollout, LearningProgress, RolloutResult
from symlearn_msgs.srv import EvaluateRollout, LearningStatus, ResetSim, StartLearning
from visualization_msgs.msg import MarkerArray

from symlearn_ros.demos import DemoStore
from symlearn_ros.nodes.action_client import ThreadSafeActionClient
from symlearn_ros.nodes.common import LATCHED_QOS, Param, array_to_points, declare_parameters, run_node, sec_to_time, wait_future
from symlearn_ros.nodes.markers import path_markers, surface_markers
from symlearn_ros.nodes.rt_loop import ClockFollower
from symlearn_ros.report import write_run_report
from symlearn_ros.robot.model import ARMS, DualArmModel, find_robot_dir
from symlearn_ros.run import LearningRun, RunConfig
from symlearn_ros.storage import confined_path, safe_name
from symlearn_ros.tasks import task_spec

PARAMS = [
    Param("data_dir", "symlearn_data", "data directory: demos in <data_dir>/demos, runs in <data_dir>/runs"),
    Param("approach_time", 2.0, "sim seconds between sending a rollout and its common start time (the arms approach its first point)"),
    Param("approach_time_after_reset", 0.5, "approach time for tasks whose scene is reset before every rollout (the arms start where the demonstrations start, millimetres to centimetres from a rollout's start)"),
    Param("rollout_timeout", 120.0, "wall seconds after which a rollout that has not finished counts as failed"),
    Param("service_timeout", 30.0, "wall seconds to wait for the reset and reward services"),
    Param("result_grace", 5.0, "sim seconds after a rollout's last sample by which both arms' results must have arrived (a dead executor fails the rollout then, not after rollout_timeout)"),
    Param("retry_pause", 2.0, "wall seconds to wait before proposing again an iteration none of whose rollouts could be scored"),
    Param("robot_dir", "", "folder with baxter_dual_arm.urdf/.yaml (its workspace box bounds the commanded positions)"),
]

STATE = {
    "running": LearningProgress.STATE_RUNNING,
    "completed": LearningProgress.STATE_COMPLETED,
    "stopped": LearningProgress.STATE_STOPPED,
    "failed": LearningProgress.STATE_FAILED,
}

#: Polling period [s, wall] of the waits for answers and for the sim clock (a shorter one only costs CPU the
#: lockstep simulation needs).
POLL = 0.01
#: Longest wait [s, wall] for the executors to acknowledge the cancellation of a failed rollout's goals.
CANCEL_SETTLE = 2.0


class RolloutFailed(RuntimeError):
    """A rollout could not be executed or scored.

    Parameters
    ----------
    message : str
        What went wrong.
    failure : int
        Its kind, a ``RolloutResult.FAILURE_*`` constant (default: transient, worth another try).
    """

    def __init__(self, message: str, failure: int = RolloutResult.FAILURE_TRANSIENT) -> None:
        super().__init__(message)
        self.failure = failure


class Learner(Node):
    """Learner node (see module docstring)."""

    def __init__(self) -> None:
        super().__init__("learner")
        self.p = declare_parameters(self, PARAMS)
        self.data_dir = Path(self.p["data_dir"])
        self.runs_dir = self.data_dir / "runs"
        self.runs_dir.mkdir(parents=True, exist_ok=True)
        self.demos = DemoStore(self.data_dir)
        workspace = DualArmModel(find_robot_dir(self.p["robot_dir"] or None)).workspace
        # Commanded positions are kept 1 mm inside the executors' workspace box.
        self.bounds = (np.asarray(workspace.lower) + 1e-3, np.asarray(workspace.upper) - 1e-3)
        self.group = ReentrantCallbackGroup()
        self.lock = threading.Lock()
        self.worker: threading.Thread | None = None
        self.stop_requested = threading.Event()
        self.current: LearningRun | None = None
        self.last_progress: dict[str, LearningProgress] = {}
        self.sim_time: float | None = None
        self.clock_wall = -float("inf")  # when the last /clock arrived (wall): is the robot running?
        self.clock = ClockFollower(self, self._on_clock)  # not on the executor: see ClockFollower
        self.pub_progress = self.create_publisher(LearningProgress, "~/progress", LATCHED_QOS)
        self.pub_markers = self.create_publisher(MarkerArray, "~/markers", LATCHED_QOS)
        self.executors = {arm: ThreadSafeActionClient(self, ExecuteRollout, f"/{arm}/arm_executor/execute_rollout", callback_group=self.group) for arm in ARMS}
        self.reset_client = self.create_client(ResetSim, "/sim_bridge/reset", callback_group=self.group)
        self.reward_client = self.create_client(EvaluateRollout, "/reward_evaluator/evaluate", callback_group=self.group)
        self.create_service(StartLearning, "~/start_learning", self._on_start, callback_group=self.group)
        self.create_service(Trigger, "~/stop", self._on_stop, callback_group=self.group)
        self.create_service(LearningStatus, "~/status", self._on_status, callback_group=self.group)
        interrupted = [p.name for p in self.runs_dir.iterdir() if (p / "state.json").is_file() and '"status": "running"' in (p / "state.json").read_text()]
        for run_id in interrupted:
            self.get_logger().warning(f"run {run_id} was interrupted; resume it with StartLearning.resume_run_id = {run_id!r}")
        self.get_logger().info(f"learner ready; runs go to {self.runs_dir}")

    def destroy_node(self) -> None:
        """Stop following /clock, then destroy the node."""
        self.clock.close()
        super().destroy_node()

    def _on_clock(self, sim_time: float) -> None:
        self.sim_time = sim_time
        self.clock_wall = time.monotonic()

    def _wait_for_robot(self) -> None:
        """Block while /clock is silent (the sim or robot driver is down or restarting), at most ``rollout_timeout``:
        a rollout sent then would only fail, and be lost for the update."""
        deadline = time.monotonic() + self.p["rollout_timeout"]
        while time.monotonic() - self.clock_wall > 1.0:
            if time.monotonic() > deadline or self.stop_requested.is_set():
                raise RolloutFailed("no /clock: is sim_bridge running?")
            time.sleep(0.05)

    # ------------------------------------------------------------ services
    def _on_start(self, request: StartLearning.Request, response: StartLearning.Response) -> StartLearning.Response:
        with self.lock:
            if self.worker is not None and self.worker.is_alive():
                response.accepted, response.message = False, f"run {self.current.run_id if self.current else '?'} is still running; call ~/stop first"
                return response
            try:
                run = self._open_run(request)
            except ValueError as exc:
                response.accepted, response.message = False, str(exc)
                self.get_logger().warning(f"start_learning refused: {exc}")
                return response
            except Exception as exc:  # noqa: BLE001 - whatever a request triggers, the node keeps serving
                response.accepted, response.message = False, f"start_learning failed: {type(exc).__name__}: {exc}"
                self.get_logger().error(response.message)
                return response
            self.current = run
            self.stop_requested.clear()
            self.worker = threading.Thread(target=self._work, args=(run,), name="learning", daemon=True)
            self.worker.start()
        cfg = run.config
        response.accepted, response.run_id = True, run.run_id
        response.message = (
            f"{cfg.strategy} on {cfg.task}: {cfg.n_updates} updates x {cfg.n_rollouts} rollouts, {run.state['n_params']} parameters, "
            f"surface {run.state['surface']['kind']}, resuming at iteration {run.next_index}"
        )
        skipped = run.state.get("demo_problems") or []
        if skipped and run.next_index == 0:
            response.message += f"; {len(run.state['demos'])} demos used, {len(skipped)} skipped: " + "; ".join(skipped)
        self.get_logger().info(f"run {run.run_id}: {response.message}")
        return response

    def _open_run(self, request: StartLearning.Request) -> LearningRun:
        if request.resume_run_id:
            run_dir = confined_path(self.runs_dir, request.resume_run_id)
            run = LearningRun.resume(run_dir)
            if run.finished and (run_dir / "report.md").is_file():
                raise ValueError(f"run {request.resume_run_id} is already complete")
            return run  # a finished run without its report (killed at the end) gets the final rollout and report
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
        run_id = safe_name(f"{config.task}-{config.strategy}-s{config.seed}-{time.strftime('%Y%m%d-%H%M%S')}", "run id")
        run_dir = confined_path(self.runs_dir, run_id)
        if run_dir.exists():
            raise ValueError(f"run {run_id} exists already; wait a second or resume it")
        for problem in demos.problems:
            self.get_logger().warning(problem)
        try:
            return LearningRun.create(run_dir, config, demos, run_id)
        except BaseException:
            shutil.rmtree(run_dir, ignore_errors=True)  # a refused request leaves no half-made run behind
            raise

    def _on_stop(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.worker is None or not self.worker.is_alive():
            response.success, response.message = False, "no run in progress"
            return response
        self.stop_requested.set()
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
        return response

    # -------------------------------------------------------------- worker
    def _progress_msg(self, run: LearningRun, message: str = "") -> LearningProgress:
        msg = LearningProgress(run_id=run.run_id, strategy=run.config.strategy, task=run.config.task, surface=run.state["surface"]["kind"])
        msg.header.stamp = sec_to_time(self.sim_time or 0.0)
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

    def _publish(self, run: LearningRun, message: str = "") -> None:
        msg = self._progress_msg(run, message)
        self.last_progress[run.run_id] = msg
        self.pub_progress.publish(msg)

    def _publish_markers(self, run: LearningRun) -> None:
        left, right = run.strategy.mean_trajectories()
        stamp = sec_to_time(self.sim_time or 0.0)
        markers = path_markers([("policy", left, right)], stamp, "policy_mean")
        surface = run.surface()
        if surface is not None:
            markers.markers += surface_markers(surface, stamp, center=0.5 * (left + right).mean(axis=0))
        self.pub_markers.publish(markers)

    def _work(self, run: LearningRun) -> None:
        log = self.get_logger()
        try:
            self._publish(run, "started")
            while not run.finished:
                if self.stop_requested.is_set():
                    run.set_status("stopped", f"stopped before iteration {run.next_index}")
                    self._publish(run)
                    log.info(f"run {run.run_id} stopped; resume with its run id")
                    return
                proposal = run.propose()
                rewards = np.full(proposal.left.shape[0], np.nan)
                for k in range(proposal.left.shape[0]):
                    if self.stop_requested.is_set():
                        break
                    rollout_id = f"{run.run_id}-i{run.next_index:04d}-r{k:03d}"
                    scored = self._rollout_with_retry(run, rollout_id, proposal.left[k], proposal.right[k])
                    rewards[k] = float("nan") if scored is None else scored.reward
                if self.stop_requested.is_set():
                    continue  # the iteration is dropped; the next propose() after resume repeats it exactly
                record = run.complete(proposal, rewards)
                if record is None:
                    log.error(f"run {run.run_id}: no rollout of iteration {run.next_index} could be scored; retrying the iteration")
                    self.stop_requested.wait(self.p["retry_pause"])  # e.g. the robot is down: do not spin
                    continue
                if not run.finished:  # the final iteration is published once the report exists
                    self._publish(run)
                self._publish_markers(run)
                log.info(
                    f"run {run.run_id} iteration {record.update_index}/{run.config.n_updates}: mean reward {record.mean_reward:.4g} "
                    f"(95% CI {record.ci95_low:.4g} .. {record.ci95_high:.4g}), {len(record.failed)} failed, KL {record.kl:.3g}"
                )
            self._evaluate_mean_policy(run)
            self._write_report(run)
            self._publish(run, f"report: {run.run_dir / 'report.md'}")
            log.info(f"run {run.run_id} complete; report in {run.run_dir / 'report.md'}")
        except Exception as exc:  # noqa: BLE001 - a failed run is reported, the node keeps serving
            log.error(f"run {run.run_id} failed: {type(exc).__name__}: {exc}")
            try:
                run.set_status("failed", f"{type(exc).__name__}: {exc}")
            finally:
                self._publish(run)

    def _evaluate_mean_policy(self, run: LearningRun) -> None:
        """Execute the final mean policy once (no exploration) and keep its score in the run state."""
        left, right = run.strategy.mean_trajectories()
        scored = self._rollout_with_retry(run, f"{run.run_id}-final-mean", left, right)
        if scored is None:
            run.record_final_mean({"success": False})
            return
        run.record_final_mean(
            {
                "success": True,
                "reward": scored.reward,
                "terms": dict(zip(scored.term_names, scored.term_values)),
                "metrics": dict(zip(scored.metric_names, scored.metric_values)),
            }
        )

    def _write_report(self, run: LearningRun) -> None:
        demos = self.demos.load_task(run.config.task, run.spec.n_steps)
        images = sorted((self.data_dir / "rollouts").glob(f"{run.run_id}-*_after.png")) if (self.data_dir / "rollouts").is_dir() else []
        extra = ""
        if images:
            extra = "## Towel after rollouts (first, one per iteration)\n\n" + "\n".join(
                f"![{p.stem}]({Path('../../rollouts') / p.name})" for p in images if p.stem.endswith("r000_after")
            )
        write_run_report(run, demos, extra)

    # ------------------------------------------------------------- rollout
    def _rollout_with_retry(self, run: LearningRun, rollout_id: str, left: np.ndarray, right: np.ndarray):
        """The RolloutReward of a rollout, trying twice; None if both attempts failed.

        The executor's ``RolloutResult.failure`` decides: a path refused for good (``FAILURE_PATH``) is
        not tried a second time, a start too soon is tried with twice the approach time, a busy
        executor is waited out first.
        """
        approach = self.p["approach_time_after_reset"] if run.spec.scene else self.p["approach_time"]
        for attempt in (1, 2):
            try:
                return self._rollout(run, rollout_id, left, right, approach)
            except RolloutFailed as exc:
                self.get_logger().warning(f"rollout {rollout_id} attempt {attempt} failed: {exc}")
                if exc.failure == RolloutResult.FAILURE_PATH:
                    return None
                if exc.failure == RolloutResult.FAILURE_START_TOO_SOON:
                    approach *= 2.0
                if exc.failure == RolloutResult.FAILURE_BUSY and attempt == 1:
                    # An executor still busy with an earlier rollout (one sent before this learner was
                    # restarted, or one whose result was lost): let it finish before trying again.
                    try:
                        self._wait_sim_time(run.spec.duration + approach + 1.0, self.p["rollout_timeout"])
                    except RolloutFailed:
                        pass
        return None

    def _wait_sim_time(self, seconds: float, timeout: float | None = None) -> None:
        """Block until the sim clock has advanced by ``seconds`` (at most ``timeout`` wall seconds, default ``service_timeout``)."""
        if self.sim_time is None:
            raise RolloutFailed("no /clock: is sim_bridge running?")
        timeout = self.p["service_timeout"] if timeout is None else timeout
        target = self.sim_time + seconds
        deadline = time.monotonic() + timeout
        while self.sim_time < target:
            if time.monotonic() > deadline:
                raise RolloutFailed(f"the sim clock did not advance by {seconds} s within {timeout} s")
            time.sleep(POLL)

    def _wait(self, future, timeout: float, what: str, sim_deadline: float | None = None):
        """:func:`wait_future` raising RolloutFailed; also once the sim clock passes ``sim_deadline`` [s] if given."""

        def past_due() -> str | None:
            if sim_deadline is not None and self.sim_time is not None and self.sim_time > sim_deadline:
                return f"no result {self.p['result_grace']:.1f} s (sim time) after the rollout's end"
            return None

        return wait_future(future, timeout, what, RolloutFailed, POLL, past_due)

    def _call(self, client, request, what: str):
        if not client.wait_for_service(timeout_sec=self.p["service_timeout"]):
            raise RolloutFailed(f"{what} is not available")
        return self._wait(client.call_async(request), self.p["service_timeout"], what)

    def _rollout(self, run: LearningRun, rollout_id: str, left: np.ndarray, right: np.ndarray, approach: float) -> float:
        spec = run.spec
        self._wait_for_robot()
        if spec.scene:
            reset = self._call(self.reset_client, ResetSim.Request(task=spec.name, seed=run.config.seed), "/sim_bridge/reset")
            if not reset.success:
                raise RolloutFailed(f"reset refused: {reset.message}")
            self._wait_sim_time(0.05)  # the executors see the reset pose (and re-latch their holds) before planning from it
        if self.sim_time is None:
            raise RolloutFailed("no /clock: is sim_bridge running?")
        dt, _ = run.rollout_times()
        start_sec = self.sim_time + approach
        start = sec_to_time(start_sec)
        goals = {}
        for arm, proposed in (("left", left), ("right", right)):
            # Exploration can push a sample out of the workspace (below the table top, say): the
            # arm is commanded the nearest point inside it, and the reward scores what it executed.
            path = np.clip(proposed, *self.bounds)
            q = run.orientation(arm)
            goal = ExecuteRollout.Goal()
            goal.rollout = CartesianRollout(
                rollout_id=rollout_id,
                arm=arm,
                start_time=start,
                dt=dt,
                positions=array_to_points(path),
                use_orientation=True,
                orientation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])),
                release_at_end=spec.release_at_end,
            )
            goal.rollout.header.frame_id = "base"
            client = self.executors[arm]
            if not client.wait_for_server(timeout_sec=self.p["service_timeout"]):
                raise RolloutFailed(f"/{arm}/arm_executor is not available")
            goals[arm] = client.send_goal_async(goal)
        try:
            handles = {arm: self._wait(f, self.p["service_timeout"], f"{arm} goal") for arm, f in goals.items()}
        except RolloutFailed:
            _cancel_accepted(goals.values())  # the arm whose executor did answer must not run on alone
            raise
        for arm, handle in handles.items():
            if not handle.accepted:
                _cancel_accepted(goals.values())
                raise RolloutFailed(f"{arm} executor rejected the rollout", RolloutResult.FAILURE_BUSY)
        # Results are due once the last sample has been tracked; an executor that died or hangs misses that
        # (the sim keeps running for the other arm). The wall time-out covers a sim that stopped too.
        due = start_sec + (len(left) - 1) * dt + self.p["result_grace"]
        futures = {arm: h.get_result_async() for arm, h in handles.items()}
        try:
            try:
                failure = self._wait(_first_failure_or_all(futures), self.p["rollout_timeout"], "execute", due)
            except RolloutFailed as exc:  # a time-out: name the arms whose results did not come
                late = " and ".join(arm for arm, f in futures.items() if not f.done())
                raise RolloutFailed(f"{late} {exc}" if late else str(exc)) from None
            if failure is not None:
                raise RolloutFailed(*failure)
        except RolloutFailed:
            # One arm refused or aborted (typically at planning, before the start time) or did not answer: the
            # other arm's goal is cancelled (it holds instead of executing its half alone), and the rollout only
            # ends once the executors have let go of it, so that the next goal is not refused as "busy".
            _cancel_accepted(goals.values())
            settle = time.monotonic() + min(self.p["service_timeout"], CANCEL_SETTLE)
            while not all(f.done() for f in futures.values()) and time.monotonic() < settle:
                time.sleep(POLL)
            raise
        results = {arm: f.result() for arm, f in futures.items()}
        request = EvaluateRollout.Request(task=spec.name, left=results["left"].result.result, right=results["right"].result.result)
        reward = self._call(self.reward_client, request, "/reward_evaluator/evaluate").reward
        if not reward.success:
            raise RolloutFailed(f"not scored: {reward.message}")
        return reward


def _first_failure_or_all(futures: dict) -> Future:
    """A future done when one arm's result is a failure (its result: the reason and its ``FAILURE_*`` kind)
    or when all are in (result None)."""
    combined = Future()
    lock = threading.Lock()

    def on_done(_future) -> None:
        with lock:
            if combined.done():
                return
            for arm, f in futures.items():
                if f.done() and f.exception() is not None:
                    combined.set_result((f"{arm} arm: {f.exception()}", RolloutResult.FAILURE_TRANSIENT))
                    return
                if f.done() and not f.result().result.result.success:
                    res = f.result().result.result
                    combined.set_result((f"{arm} arm: {res.message}", res.failure))
                    return
            if all(f.done() for f in futures.values()):
                combined.set_result(None)

    for f in futures.values():
        f.add_done_callback(on_done)
    return combined


def _cancel_accepted(goal_futures) -> None:
    """Cancel every goal of a failed rollout that an executor accepted (finished ones ignore it)."""
    for future in goal_futures:
        if future.done() and not future.cancelled() and future.exception() is None:
            handle = future.result()
            if handle is not None and handle.accepted:
                handle.cancel_goal_async()


def main(argv: list[str] | None = None) -> int:
    """Entry point (``ros2 run symlearn_ros learner``)."""
    return run_node(Learner, "learner", __doc__, PARAMS, argv)


if __name__ == "__main__":
    raise SystemExit(main())

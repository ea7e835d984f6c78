"""The rollout orchestration and the run loop without ROS: scripted executors and reward evaluator.

A :class:`FakeRobot` fills :class:`RolloutBackend`: every arm goal gets the
next outcome of a script (accepted and done, failed with a kind, rejected,
or hanging until cancelled), and the reward evaluator answers or times out.
A ticker thread runs the sim clock at ten times real time.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import threading
import time
from concurrent import futures

import numpy as np
import pytest
from reliability_helpers import write_teacher_demos

from symlearn_ros import run_loop
from symlearn_ros.demos import DemoStore
from symlearn_ros.rollout_dispatch import RolloutDispatcher
from symlearn_ros.rollout_orchestration import (
    ArmGoal,
    ArmResult,
    DualArmRollouts,
    Failure,
    GoalInFlight,
    RolloutFailed,
    RolloutRequest,
    RolloutSettings,
    Score,
)
from symlearn_ros.run import RunConfig, interrupted_runs, read_state, resume_run, start_run
from symlearn_ros.run_loop import RunLoop, RunWorker, release_freed_memory
from symlearn_ros.sim_clock import SimClock

#: Sim seconds per tick, and wall seconds between ticks.
TICK, TICK_WALL = 0.01, 0.001
#: An arm's scripted outcome: done, failed with a kind, rejected, hanging until cancelled, never answered.
OK, REJECT, HANG, SILENT = "ok", "reject", "hang", "silent"


def fail(kind: Failure, message: str = "refused") -> tuple[Failure, str]:
    return kind, message


class FakeRobot:
    """Scripted executors and reward evaluator (:class:`RolloutBackend`).

    Parameters
    ----------
    arms : list of dict
        Per attempt, each arm's outcome (default: OK once the script is used up).
    rewards : list
        Per evaluation, a reward, or an exception to raise (default: -1.0).
    ticking : bool
        Whether the sim clock runs (False: a sim that is down).
    start : float
        The sim time of the first tick [s] (:meth:`restart_clock` starts it again from 0).
    """

    def __init__(
        self,
        arms: list[dict[str, object]] | None = None,
        rewards: list[object] | None = None,
        ticking: bool = True,
        start: float = 0.0,
    ) -> None:
        self.clock = SimClock()
        self.arms = list(arms or [])
        self.rewards = list(rewards or [])
        self.goals: list[ArmGoal] = []
        self.sent_at: list[float] = []
        self.cancelled: list[tuple[int, str]] = []
        self.cancel_times: dict[tuple[int, str], float] = {}
        self.resets: list[tuple[str, int]] = []
        self.reset_times: list[float] = []
        self.evaluated = 0
        self._running = ticking
        self._t = start
        self.servers = True  # the executors' action servers are there
        self._ticker = threading.Thread(target=self._tick, daemon=True)
        self._ticker.start()

    def _tick(self) -> None:
        while self._running:
            self.clock.tick(self._t)
            self._t += TICK
            time.sleep(TICK_WALL)  # pacing: the sim runs at ten times real time

    def restart_clock(self) -> None:
        """The sim starts again: its clock goes on from 0."""
        self._t = 0.0

    def close(self) -> None:
        self._running = False
        self._ticker.join()

    @property
    def attempts(self) -> int:
        return len(self.goals) // 2

    def reset(self, task: str, seed: int) -> float:
        self.resets.append((task, seed))
        now = self.clock.now
        self.reset_times.append(now)
        return now

    def send_goal(self, goal: ArmGoal) -> GoalInFlight:
        attempt = len(self.goals) // 2
        self.goals.append(goal)
        self.sent_at.append(self.clock.now)
        outcome = self.arms[attempt][goal.arm] if attempt < len(self.arms) else OK
        accepted, result = futures.Future(), futures.Future()

        def cancel() -> None:
            self.cancelled.append((attempt, goal.arm))
            self.cancel_times[attempt, goal.arm] = self.clock.now
            if accepted.done() and accepted.result() and not result.done():
                result.set_result(ArmResult(False, "canceled", Failure.TRANSIENT))

        if outcome != SILENT:
            accepted.set_result(outcome != REJECT)
        if outcome == REJECT:
            result.set_result(ArmResult(False, "goal rejected", Failure.BUSY))
        elif outcome == OK:
            result.set_result(ArmResult(True, "done", Failure.NONE, data=goal))
        elif isinstance(outcome, tuple):
            result.set_result(ArmResult(False, outcome[1], outcome[0]))
        return GoalInFlight(accepted, result, cancel)

    def servers_ready(self) -> bool:
        return self.servers

    def evaluate(self, task: str, left: ArmResult, right: ArmResult) -> Score:
        assert left.data.arm == "left" and right.data.arm == "right" and left.data.rollout_id == right.data.rollout_id
        answer = self.rewards[self.evaluated] if self.evaluated < len(self.rewards) else -1.0
        self.evaluated += 1
        if isinstance(answer, Exception):
            raise answer
        return Score(float(answer), {"path": float(answer)}, {})


@pytest.fixture
def robot():
    made: list[FakeRobot] = []

    def make(*args, **kwargs) -> FakeRobot:
        made.append(FakeRobot(*args, **kwargs))
        return made[-1]

    yield make
    for r in made:
        r.close()


SETTINGS = RolloutSettings(
    approach_time=2.0,
    approach_time_after_reset=0.5,
    rollout_timeout=10.0,
    service_timeout=2.0,
    result_grace=1.0,
    cancel_settle=0.5,
)


def rollouts(
    robot: FakeRobot, settings: RolloutSettings = SETTINGS, stop: threading.Event | None = None
) -> DualArmRollouts:
    return DualArmRollouts(robot, robot.clock, settings, stop or threading.Event(), logging.getLogger("test_rollouts"))


def one_robot(scorer: DualArmRollouts, stop: threading.Event | None = None) -> RolloutDispatcher:
    """The rollouts of a run loop on the one robot ``scorer``."""
    return RolloutDispatcher([scorer], stop or threading.Event(), logging.getLogger("test_rollouts"))


def request(rollout_id: str = "r-i0000-r000", n: int = 11, reset_scene: bool = False) -> RolloutRequest:
    path = np.linspace([0.6, 0.2, 0.0], [0.7, 0.25, 0.1], n)
    quat = np.array([0.0, 1.0, 0.0, 0.0])
    return RolloutRequest(
        rollout_id, "path_plane", 3, path, path * [1, -1, 1], 0.01, {"left": quat, "right": quat}, reset_scene
    )


# ======================================================== one rollout, retries
def test_a_rollout_is_sent_to_both_arms_with_one_start_time_and_scored(robot, caplog):
    fake = robot(rewards=[-2.5])
    bounds = (np.array([0.0, -1.0, -0.5]), np.array([0.65, 1.0, 1.0]))
    settings = dataclasses.replace(SETTINGS, bounds=bounds)
    score = rollouts(fake, settings).score(request(reset_scene=True))
    assert score == Score(-2.5, {"path": -2.5}, {})
    left, right = fake.goals
    assert (left.arm, right.arm) == ("left", "right") and left.start_time == right.start_time
    # After a reset both times count from the reset's own sim time, not from when the goals were sent (the
    # clock has moved on by then): a run repeats step for step. The approach begins halfway to the start.
    (reset_time,) = fake.reset_times
    assert fake.sent_at[0] > reset_time
    assert left.start_time == right.start_time == reset_time + 0.5  # the approach time after a reset
    assert left.motion_start == right.motion_start == reset_time + 0.25
    assert fake.resets == [("path_plane", 3)] and fake.cancelled == []
    assert np.all(left.positions <= bounds[1]) and left.positions[-1, 0] == 0.65  # clipped into the workspace


def test_a_transient_failure_is_tried_once_more_and_the_other_arm_is_cancelled(robot, caplog):
    fake = robot([{"left": fail(Failure.TRANSIENT, "no /joint_states for 5.0 s: rollout aborted"), "right": HANG}])
    with caplog.at_level(logging.WARNING):
        score = rollouts(fake).score(request())
    assert score is not None and score.reward == -1.0
    assert fake.attempts == 2 and fake.evaluated == 1
    assert all(g.motion_start == 0.0 for g in fake.goals)  # no reset: each arm begins its approach on arrival
    # The right arm, still approaching its start, is cancelled at once (it holds instead of running its half alone).
    assert (0, "right") in fake.cancelled and fake.cancel_times[0, "right"] < fake.goals[1].start_time
    assert "rollout r-i0000-r000 attempt 1 failed: left arm: no /joint_states for 5.0 s: rollout aborted" in caplog.text


def test_two_transient_failures_leave_the_rollout_unscored(robot):
    fake = robot([{"left": OK, "right": fail(Failure.TRANSIENT)}] * 2)
    assert rollouts(fake).score(request()) is None
    assert fake.attempts == 2 and fake.evaluated == 0


def test_a_path_refused_for_good_is_not_tried_again_and_the_other_arm_is_cancelled(robot):
    fake = robot([{"left": HANG, "right": fail(Failure.PATH, "IK failed at trajectory point 12")}])
    assert rollouts(fake).score(request()) is None
    assert fake.attempts == 1 and fake.evaluated == 0
    assert (0, "left") in fake.cancelled and fake.cancel_times[0, "left"] < fake.goals[0].start_time


def test_an_executor_that_gives_no_result_is_timed_out_on_sim_time(robot, caplog):
    """A dead or hung executor: its result is missed ``result_grace`` sim seconds after the last sample."""
    fake = robot([{"left": HANG, "right": OK}])
    with caplog.at_level(logging.WARNING):
        score = rollouts(fake).score(request())
    assert score is not None and fake.attempts == 2
    assert "attempt 1 failed: left execute: no result 1.0 s (sim time) after the rollout's end" in caplog.text
    assert (0, "left") in fake.cancelled


def test_a_sim_that_starts_again_mid_rollout_fails_the_attempt_at_once_and_the_rollout_is_tried_again(robot, caplog):
    """A respawned simulator (a composed robot killed mid-rollout: its executors' goals are gone with it) starts its
    clock from 0; the results of the goals sent before are not waited for, on the new clock or the wall time-out."""
    fake = robot([{"left": HANG, "right": HANG}], start=50.0)

    def restart_once_both_goals_are_out() -> None:
        while len(fake.goals) < 2:
            time.sleep(0.001)
        fake.restart_clock()

    threading.Thread(target=restart_once_both_goals_are_out, daemon=True).start()
    with caplog.at_level(logging.WARNING):
        score = rollouts(fake).score(request())
    assert score is not None and fake.attempts == 2 and fake.evaluated == 1
    assert "attempt 1 failed: the sim restarted during the rollout (its clock went back)" in caplog.text
    assert {(0, "left"), (0, "right")} <= set(fake.cancelled)
    assert fake.sent_at[2] < fake.sent_at[0]  # the second try on the new clock


def test_the_sim_clock_counts_the_times_it_went_back_and_wakes_every_wait_then():
    clock = SimClock()
    woken = threading.Event()
    threading.Thread(target=lambda: clock.wait(lambda: clock.restarts > 0, 5.0, alarm=100.0) and woken.set()).start()
    for t in (1.0, 2.0, 2.0, 3.0):  # forward, or the same time again: no restart
        clock.tick(t)
    assert clock.restarts == 0 and not woken.wait(0.2)
    clock.tick(0.0)
    assert woken.wait(1.0) and clock.restarts == 1
    clock.tick(0.5)
    clock.tick(0.1)
    assert clock.restarts == 2


def test_a_goal_without_answer_is_timed_out_and_the_accepted_arm_cancelled(robot, caplog):
    fake = robot([{"left": HANG, "right": SILENT}])
    with caplog.at_level(logging.WARNING):
        assert rollouts(fake).score(request()) is not None
    assert "attempt 1 failed: right goal: no answer within 2 s" in caplog.text
    assert (0, "left") in fake.cancelled and fake.attempts == 2


def test_a_reward_service_timeout_executes_the_rollout_again(robot, caplog):
    fake = robot(rewards=[RolloutFailed("/reward_evaluator/evaluate: no answer within 30 s"), -4.0])
    with caplog.at_level(logging.WARNING):
        score = rollouts(fake).score(request())
    assert score is not None and score.reward == -4.0
    assert fake.attempts == 2 and fake.evaluated == 2
    assert "attempt 1 failed: /reward_evaluator/evaluate: no answer within 30 s" in caplog.text


def test_a_start_too_soon_is_tried_with_twice_the_approach_time(robot):
    fake = robot([{"left": fail(Failure.START_TOO_SOON, "approach too fast"), "right": OK}])
    assert rollouts(fake).score(request()) is not None
    approaches = [g.start_time - t for g, t in zip(fake.goals[::2], fake.sent_at[::2])]
    assert approaches == pytest.approx([2.0, 4.0], abs=0.05)


def test_a_busy_executor_is_waited_out_before_the_second_try(robot):
    fake = robot([{"left": OK, "right": REJECT}])
    assert rollouts(fake).score(request()) is not None
    waited = fake.sent_at[2] - fake.sent_at[0]  # sim seconds: the rollout's duration + approach + 1 s
    assert waited >= 0.1 + 2.0 + 1.0 and fake.attempts == 2 and (0, "left") in fake.cancelled


def test_no_rollout_is_sent_while_the_clock_is_silent_and_a_stop_ends_the_wait(robot):
    fake = robot(ticking=False)  # the sim is down
    stop = threading.Event()
    orchestration = rollouts(fake, dataclasses.replace(SETTINGS, rollout_timeout=60.0), stop)
    done = threading.Event()
    outcome = []
    threading.Thread(target=lambda: (outcome.append(orchestration.score(request())), done.set()), daemon=True).start()
    assert not done.wait(1.5)  # waiting for the robot
    stop.set()
    fake.clock.notify()
    assert done.wait(2.0) and outcome == [None] and fake.goals == []


@pytest.mark.parametrize(
    "message, kind, attempts",
    [
        (
            "right arm: reference acceleration of joint right_s1 reaches 11.464 rad/s^2 at t = 59.5 s, above its "
            "limit 4.000 rad/s^2",
            "PATH",
            1,
        ),
        ("left arm: IK failed at trajectory point 12: 3.1 mm from the target", "PATH", 1),
        ("left execute: no answer within 90 s", "TRANSIENT", 2),
        ("right execute: no result 2.0 s (sim time) after the rollout's end", "TRANSIENT", 2),
        (
            "right arm: approach to the first point is too fast for a start in 1.00 s: reference velocity above its "
            "limit",
            "START_TOO_SOON",
            2,
        ),
    ],
)
def test_a_path_refused_for_good_is_not_tried_again_but_a_lost_answer_is(robot, message, kind, attempts):
    """The retry policy, by the executor's RolloutResult.failure: a refusal of the path itself (limits,
    workspace, IK) would only repeat, so the rollout is failed at once; time-outs and a start too soon
    (tried again with twice the approach time) are retried."""
    orchestration = rollouts(robot())
    approaches = []

    def failing_attempt(_request, approach):
        approaches.append(approach)
        raise RolloutFailed(message, Failure[kind])

    orchestration.attempt = failing_attempt
    assert orchestration.score(request()) is None
    assert len(approaches) == attempts
    assert approaches == ([2.0, 4.0] if kind == "START_TOO_SOON" else [2.0] * attempts)


# ================================================================== run loop
class Observer:
    def __init__(self) -> None:
        self.messages: list[str] = []
        self.updates = 0

    def progress(self, run, message: str = "") -> None:
        self.messages.append(message or run.state["status"])

    def policy_updated(self, run) -> None:
        self.updates += 1


def test_a_run_records_failed_rollouts_with_the_lowest_reward_and_completes(robot, tmp_path):
    write_teacher_demos(tmp_path, "path_plane", 3)
    store = DemoStore(tmp_path)
    run = start_run(
        tmp_path / "runs", RunConfig("SL", "path_plane", "plane", 1, 3, 0, 0.0, 3), store.load_task("path_plane", 100)
    )
    # Iteration 0: rollout 1's path is refused for good; iteration 1 and the final mean policy are scored.
    fake = robot(
        [{"left": OK, "right": OK}, {"left": fail(Failure.PATH), "right": HANG}],
        rewards=[-1.0, -3.0, -2.0, -2.5, -1.5, -1.0],
    )
    filled = []
    update = run.strategy.update
    run.strategy.update = lambda proposal, rewards: (filled.append(np.array(rewards)), update(proposal, rewards))[1]
    observer = Observer()
    RunLoop(
        one_robot(rollouts(fake)),
        observer,
        store,
        tmp_path / "rollouts",
        0.0,
        threading.Event(),
        logging.getLogger("test_run"),
    ).run(run)
    state = read_state(run.run_dir)
    assert state["status"] == "completed" and (run.run_dir / "report.md").is_file()
    first = state["history"][0]
    assert first["failed"] == [1] and np.isnan(first["rewards"][1]) and first["rewards"][::2] == [-1.0, -3.0]
    np.testing.assert_array_equal(filled[0], [-1.0, -3.0, -3.0])  # the failed rollout: the iteration's lowest reward
    assert (
        state["history"][1]["failed"] == [] and state["final_mean"]["success"] and state["final_mean"]["reward"] == -1.0
    )
    assert observer.messages[0] == "started" and observer.messages[-1].startswith("report: ") and observer.updates == 2


def test_the_freed_memory_is_released_once_the_report_is_written(robot, tmp_path, monkeypatch):
    """After a run's report is written the learner collects its garbage cycles and trims the heap (the
    learner's resident memory grew at every report, docs/reliability.md)."""
    write_teacher_demos(tmp_path, "path_plane", 3)
    store = DemoStore(tmp_path)
    run = start_run(
        tmp_path / "runs", RunConfig("SL", "path_plane", "plane", 1, 3, 0, 0.0, 1), store.load_task("path_plane", 100)
    )
    reports = []
    monkeypatch.setattr(run_loop, "release_freed_memory", lambda: reports.append((run.run_dir / "report.md").is_file()))
    RunLoop(
        one_robot(rollouts(robot())),
        Observer(),
        store,
        tmp_path / "rollouts",
        0.0,
        threading.Event(),
        logging.getLogger("test"),
    ).run(run)
    assert reports == [True]


def test_releasing_freed_memory_returns_cleanly_with_and_without_glibc(monkeypatch):
    assert isinstance(release_freed_memory(), bool)
    trims = []
    monkeypatch.setattr(run_loop, "_MALLOC_TRIM", lambda pad: trims.append(pad) or 1)
    assert release_freed_memory() and trims == [0]
    monkeypatch.setattr(run_loop, "_MALLOC_TRIM", None)  # no glibc (musl, macOS, Windows)
    assert release_freed_memory() is False


def test_an_iteration_without_a_scored_rollout_is_proposed_again(robot, tmp_path):
    write_teacher_demos(tmp_path, "path_plane", 3)
    store = DemoStore(tmp_path)
    run = start_run(
        tmp_path / "runs", RunConfig("SL", "path_plane", "plane", 1, 2, 0, 0.0, 3), store.load_task("path_plane", 100)
    )
    refused = {"left": fail(Failure.PATH), "right": OK}
    fake = robot([refused, refused])
    stop = threading.Event()
    loop = RunLoop(
        one_robot(rollouts(fake), stop),
        Observer(),
        store,
        tmp_path / "rollouts",
        0.0,
        stop,
        logging.getLogger("test_run"),
    )
    loop._iteration(run)
    assert run.next_index == 0 and run.history == []
    loop._iteration(run)  # the same rollouts again, scored this time
    assert run.next_index == 1 and run.history[0].failed == []
    np.testing.assert_array_equal(fake.goals[0].positions, fake.goals[4].positions)


def test_a_stop_request_ends_the_run_and_it_resumes_where_it_stopped(robot, tmp_path):
    write_teacher_demos(tmp_path, "path_plane", 3)
    store = DemoStore(tmp_path)
    run = start_run(
        tmp_path / "runs", RunConfig("SL", "path_plane", "plane", 1, 2, 0, 0.0, 3), store.load_task("path_plane", 100)
    )
    stop = threading.Event()
    stop.set()
    RunLoop(
        one_robot(rollouts(robot()), stop), Observer(), store, tmp_path / "rollouts", 0.0, stop, logging.getLogger("t")
    ).run(run)
    assert read_state(run.run_dir)["status"] == "stopped"
    assert resume_run(tmp_path / "runs", run.run_id).next_index == 0


# ========================================================== run folders
def test_interrupted_runs_are_found_by_their_parsed_state(tmp_path):
    write_teacher_demos(tmp_path, "path_plane", 3)
    demos = DemoStore(tmp_path).load_task("path_plane", 100)
    runs = tmp_path / "runs"
    running = start_run(runs, RunConfig("SL", "path_plane", "plane", 1, 2, 0, 0.0, 1), demos)
    stopped = start_run(runs, RunConfig("SL", "path_plane", "plane", 1, 2, 0, 0.0, 2), demos)
    stopped.set_status("stopped")
    (runs / "corrupt").mkdir()
    (runs / "corrupt" / "state.json").write_text('{"status": "running"')
    (runs / "not-a-run").mkdir()  # holds the text a search for '"status": "running"' finds, but is no run
    (runs / "not-a-run" / "state.json").write_text(json.dumps({"status": "running"}))
    assert interrupted_runs(runs) == [running.run_id]


def test_the_sim_clock_wakes_a_wait_at_its_alarm_and_on_notify():
    clock = SimClock()
    woken = threading.Event()
    threading.Thread(
        target=lambda: clock.wait(lambda: (clock.now or 0.0) >= 1.0, 5.0, alarm=1.0) and woken.set(), daemon=True
    ).start()
    clock.tick(0.5)
    assert not woken.wait(0.2)
    clock.tick(1.0)
    assert woken.wait(1.0)
    flag = threading.Event()
    notified = threading.Event()
    threading.Thread(target=lambda: clock.wait(flag.is_set, 5.0) and notified.set(), daemon=True).start()
    flag.set()
    assert not notified.wait(0.2)  # nothing told the clock
    clock.notify()
    assert notified.wait(1.0) and clock.silent_for() < 5.0


def test_run_worker_runs_every_run_on_its_one_thread():
    """Runs started one after another all run on the worker's one thread (a new thread per run made the
    learner's resident memory grow, docs/reliability.md); ``is_alive`` holds while a run is in progress."""
    threads = []

    def target(finish: threading.Event) -> None:
        threads.append(threading.current_thread())
        finish.wait(30.0)

    worker = RunWorker(target)
    for _ in range(3):
        assert not worker.is_alive()
        finish = threading.Event()
        worker.start(finish)
        assert worker.is_alive()
        finish.set()
        assert worker.join(30.0)
    assert not worker.is_alive()
    assert threads == [worker.thread] * 3
    assert worker.thread.is_alive() and worker.thread.daemon

"""One bimanual rollout on the robot, ROS-free: reset, goals, results, reward, and the retry policy.

:class:`DualArmRollouts` executes and scores a rollout through a
:class:`RolloutBackend` (the learner node fills it with ROS calls, tests with
fakes): it waits while the robot's clock is silent (a rollout sent then would
only fail), resets the scene if the task has one (or the arms if asked), sends both arms' goals with
one common start time, waits for both results and has them scored. After a
reset both times are counted from the reset's own sim time (the approach
begins halfway to the start), never from when the learner read the clock,
so that a run repeats step for step (docs/design.md section 6). When one
arm fails (refused, aborted, or no result ``result_grace`` sim seconds after
the last sample, i.e. an executor that died or hangs; or a sim that started
again, whose clock went back), the other arm's goal is
cancelled at once so that it holds instead of executing its half alone. The :class:`Failure` kind decides about a second
attempt: a path refused for good is not tried again (it would be refused
again), a start too soon is tried with twice the approach time, a busy
executor is waited out first, anything else (a time-out, a lost joint state,
a reward service that does not answer) is tried once more. A rollout that
still fails has no score; the run gives it the iteration's lowest reward.

With other robots to take its rollouts (``hand_over``), a robot that is down (:meth:`DualArmRollouts.is_up`:
its clock silent for :data:`DOWN_AFTER` wall seconds, or an executor's action server gone) is not waited
for: a rollout it cannot run, or that fails while it is down, raises :class:`RobotDown` instead of being
tried again on it, and :mod:`symlearn_ros.rollout_dispatch` hands it to another robot.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from concurrent import futures
from dataclasses import dataclass
from enum import IntEnum
from typing import Any, Protocol

import numpy as np

from symlearn_ros.sim_clock import SimClock

#: Why a rollout cannot start while the robot's clock is silent.
NO_CLOCK = "no /clock: is sim_bridge running?"
#: Wall seconds without a tick of its clock after which a robot counts as down (a reset or a loaded machine
#: pauses the lockstep clock for well under this, the idle pace ticks it; under the executors' state_timeout, 5 s).
DOWN_AFTER = 3.0
#: Why a rollout is handed over.
DOWN = "the robot is down"


class Failure(IntEnum):
    """Kinds of rollout failure (the values of ``symlearn_msgs/RolloutResult.FAILURE_*``)."""

    NONE = 0
    PATH = 1
    START_TOO_SOON = 2
    BUSY = 3
    TRANSIENT = 4


class RolloutFailed(RuntimeError):
    """A rollout could not be executed or scored.

    Parameters
    ----------
    message : str
        What went wrong.
    failure : Failure
        Its kind (default: transient, worth another try).
    """

    def __init__(self, message: str, failure: Failure = Failure.TRANSIENT) -> None:
        super().__init__(message)
        self.failure = failure


class RobotDown(RolloutFailed):
    """The robot is down (:meth:`DualArmRollouts.is_up`): the rollout did not fail on its own account, and
    another robot may run it."""


class Log(Protocol):
    """Where the orchestration reports (an rclpy logger or a ``logging.Logger``)."""

    def info(self, message: str) -> Any: ...

    def warning(self, message: str) -> Any: ...

    def error(self, message: str) -> Any: ...


@dataclass(frozen=True)
class RolloutRequest:
    """One bimanual rollout to execute and score.

    Attributes
    ----------
    rollout_id : str
    task : str
        Task name, as the scene reset and the reward know it.
    seed : int
        Seed of the scene reset.
    left, right : numpy.ndarray, shape (N, 3)
        End-effector positions [m], one every ``dt`` from the common start time.
    dt : float
        Sample period [s].
    orientation : dict of str to numpy.ndarray, shape (4,)
        Gripper orientation (x, y, z, w) each arm holds.
    reset_scene : bool
        Reset the scene (the towel) before the rollout.
    release_at_end : bool
        Open the grippers after the last point.
    reset_arms : bool
        Reset the sim (the arms to the task's start) before the rollout even without a scene, so that it
        does not start where the robot's previous rollout ended (with the ordinary approach time).
    """

    rollout_id: str
    task: str
    seed: int
    left: np.ndarray
    right: np.ndarray
    dt: float
    orientation: dict[str, np.ndarray]
    reset_scene: bool = False
    release_at_end: bool = False
    reset_arms: bool = False

    @property
    def duration(self) -> float:
        """Time from the first to the last sample [s]."""
        return (len(self.left) - 1) * self.dt


@dataclass(frozen=True)
class ArmGoal:
    """One arm's part of a rollout, as its executor gets it (positions [m] (N, 3), times [s], quaternion (4,)).

    ``motion_start`` is when the approach to the first point begins (sim time; 0: when the goal arrives).
    """

    rollout_id: str
    arm: str
    start_time: float
    dt: float
    positions: np.ndarray
    orientation: np.ndarray
    release_at_end: bool
    motion_start: float = 0.0


@dataclass(frozen=True)
class ArmResult:
    """What one arm's executor reported; ``data`` is the result as the backend received it (for scoring)."""

    success: bool
    message: str
    failure: Failure
    data: Any = None


@dataclass(frozen=True)
class Score:
    """The reward of a rollout, its named terms (which sum to it) and other measurements."""

    reward: float
    terms: dict[str, float]
    metrics: dict[str, float]


@dataclass(frozen=True)
class GoalInFlight:
    """One arm's goal on its way.

    Attributes
    ----------
    accepted : concurrent.futures.Future of bool
        The executor's answer to the goal.
    result : concurrent.futures.Future of ArmResult
        Completed when the goal has ended (a rejected goal ends at once, as a ``BUSY`` failure).
    cancel : callable
        Asks the executor to drop the goal (now, or as soon as it is accepted).
    """

    accepted: futures.Future
    result: futures.Future
    cancel: Callable[[], None]


class RolloutBackend(Protocol):
    """The robot's side of a rollout; every method raises :class:`RolloutFailed` when it cannot answer."""

    def reset(self, task: str, seed: int) -> float:
        """Put the scene in the task's initial state; return the sim time [s] of its first state."""

    def send_goal(self, goal: ArmGoal) -> GoalInFlight:
        """Send one arm's goal to its executor."""

    def evaluate(self, task: str, left: ArmResult, right: ArmResult) -> Score:
        """Score an executed rollout from both arms' results."""

    def servers_ready(self) -> bool:
        """Whether both executors' action servers are there (discovered, not gone)."""


@dataclass(frozen=True)
class RolloutSettings:
    """Timing of a rollout: approach times [s, sim], time-outs [s, wall], the grace for results [s, sim].

    ``bounds`` is the workspace box (lower (3,), upper (3,)) [m] the commanded positions are clipped into
    (exploration can push a sample below the table top, say; the reward scores what was executed).
    """

    approach_time: float = 2.0
    approach_time_after_reset: float = 0.5
    rollout_timeout: float = 120.0
    service_timeout: float = 30.0
    result_grace: float = 5.0
    cancel_settle: float = 2.0
    bounds: tuple[np.ndarray, np.ndarray] | None = None


class DualArmRollouts:
    """Executes and scores bimanual rollouts (see module docstring).

    Parameters
    ----------
    backend : RolloutBackend
    clock : SimClock
        The robot's clock, fed by the caller.
    settings : RolloutSettings
    stop : threading.Event
        Set when the run is to stop: a wait for a silent clock gives up (notify ``clock`` after setting it).
    log : Log
    hand_over : bool
        Other robots can take this one's rollouts: while it is down, raise :class:`RobotDown` rather than
        wait for it (notify ``clock`` when :meth:`is_up` changes: a dead sim does not tick).
    """

    def __init__(
        self,
        backend: RolloutBackend,
        clock: SimClock,
        settings: RolloutSettings,
        stop: threading.Event,
        log: Log,
        hand_over: bool = False,
    ) -> None:
        self.backend = backend
        self.clock = clock
        self.settings = settings
        self.stop = stop
        self.log = log
        self.hand_over = hand_over

    def is_up(self) -> bool:
        """Whether the robot is up: its clock ticked in the last :data:`DOWN_AFTER` wall seconds and both
        executors' action servers are there."""
        return self.clock.silent_for() <= DOWN_AFTER and self.backend.servers_ready()

    def wake(self) -> None:
        """Have the waits on the robot check again (its :meth:`is_up` or the stop request changed)."""
        self.clock.notify()

    def _gone(self) -> bool:
        """Whether the rollout is to be handed over: the robot is down and another one can take it."""
        return self.hand_over and not self.is_up()

    def score(self, request: RolloutRequest) -> Score | None:
        """The score of a rollout, trying twice by the failure kinds; None if it could not be scored.

        Raises
        ------
        RobotDown
            With ``hand_over``, when the rollout could not run or failed because the robot is down.
        """
        approach = self.settings.approach_time_after_reset if request.reset_scene else self.settings.approach_time
        for attempt in (1, 2):
            try:
                return self.attempt(request, approach)
            except RolloutFailed as exc:
                if isinstance(exc, RobotDown):
                    raise
                if self._gone():
                    raise RobotDown(f"{DOWN}: {exc}") from exc
                self.log.warning(f"rollout {request.rollout_id} attempt {attempt} failed: {exc}")
                if exc.failure == Failure.PATH:
                    return None
                if exc.failure == Failure.START_TOO_SOON:
                    approach *= 2.0
                if exc.failure == Failure.BUSY and attempt == 1:
                    # An executor still busy with an earlier rollout (one sent before this learner was
                    # restarted, or one whose result was lost): let it finish before trying again.
                    try:
                        self._wait_sim_time(request.duration + approach + 1.0, self.settings.rollout_timeout)
                    except RolloutFailed:
                        pass
        return None

    def attempt(self, request: RolloutRequest, approach: float) -> Score:
        """Execute and score a rollout once, starting ``approach`` sim seconds from now.

        Raises
        ------
        RolloutFailed
            With the kind of the first failure; the goals sent are cancelled first.
        """
        self._wait_for_robot()
        restarts = self.clock.restarts
        motion_start = 0.0  # without a reset: the approach begins when the goal arrives
        if request.reset_scene or request.reset_arms:
            reset_time = self.backend.reset(request.task, request.seed)
            self._wait_sim_time(0.05, self.settings.service_timeout)  # the executors see the reset pose first
            motion_start, start = reset_time + 0.5 * approach, reset_time + approach
        else:
            now = self.clock.now
            if now is None:
                raise RolloutFailed(NO_CLOCK)
            start = now + approach
        goals: dict[str, GoalInFlight] = {}
        try:
            for arm, path in (("left", request.left), ("right", request.right)):
                goals[arm] = self.backend.send_goal(self._goal(request, arm, path, start, motion_start))
            self._wait_accepted(goals)
            results = self._wait_results(goals, start + request.duration + self.settings.result_grace, restarts)
        except RolloutFailed:
            self._cancel(goals)
            raise
        return self.backend.evaluate(request.task, results["left"], results["right"])

    def _goal(self, request: RolloutRequest, arm: str, path: np.ndarray, start: float, motion_start: float) -> ArmGoal:
        bounds = self.settings.bounds
        positions = np.clip(path, *bounds) if bounds is not None else np.asarray(path, dtype=float)
        return ArmGoal(
            request.rollout_id,
            arm,
            start,
            request.dt,
            positions,
            np.asarray(request.orientation[arm]),
            request.release_at_end,
            motion_start,
        )

    def _wait_for_robot(self) -> None:
        """Block while the clock is silent (the sim or robot driver is down or restarting), at most
        ``rollout_timeout``: a rollout sent then would only fail, and be lost for the update."""

        def fresh() -> bool:
            return self.clock.silent_for() <= 1.0

        timeout = self.settings.rollout_timeout
        self.clock.wait(lambda: fresh() or self.stop.is_set() or self._gone(), timeout, alarm=-math.inf)
        if self._gone():
            raise RobotDown(DOWN)
        if not fresh():
            raise RolloutFailed(NO_CLOCK)

    def _wait_sim_time(self, seconds: float, timeout: float) -> None:
        """Block until the sim clock has advanced by ``seconds``, at most ``timeout`` wall seconds."""
        now = self.clock.now
        if now is None:
            raise RolloutFailed(NO_CLOCK)
        target = now + seconds
        advanced = self.clock.wait(lambda: self.clock.now >= target or self._gone(), timeout, alarm=target)
        if self._gone():
            raise RobotDown(DOWN)
        if not advanced:
            raise RolloutFailed(f"the sim clock did not advance by {seconds} s within {timeout} s")

    def _wait_accepted(self, goals: dict[str, GoalInFlight]) -> None:
        timeout = self.settings.service_timeout
        futures.wait([g.accepted for g in goals.values()], timeout)
        answers = {arm: _outcome(g.accepted, f"{arm} goal", timeout) for arm, g in goals.items()}
        for arm, accepted in answers.items():
            if not accepted:
                raise RolloutFailed(f"{arm} executor rejected the rollout", Failure.BUSY)

    def _wait_results(self, goals: dict[str, GoalInFlight], due: float, restarts: int) -> dict[str, ArmResult]:
        """Both results, or the first failure; results are due by sim time ``due`` [s] (the wall
        time-out covers a sim that stopped too); ``restarts``: the clock's :attr:`~SimClock.restarts` when the
        attempt began (a sim that started again since fails the attempt at once)."""
        results = {arm: g.result for arm, g in goals.items()}
        for f in results.values():
            f.add_done_callback(lambda _f: self.clock.notify())

        def restarted() -> bool:  # the sim started again: the executors will not finish the goals on its new clock
            return self.clock.restarts != restarts

        def past_due() -> bool:
            now = self.clock.now
            return now is not None and now > due

        def all_in() -> bool:
            return all(f.done() for f in results.values())

        timeout = self.settings.rollout_timeout
        self.clock.wait(
            lambda: _first_failure(results) is not None or all_in() or past_due() or self._gone() or restarted(),
            timeout,
            alarm=due,
        )
        failure = _first_failure(results)
        if failure is not None:
            raise failure
        if not all_in() and self._gone():
            raise RobotDown("the robot went down during the rollout")
        if not all_in() and restarted():
            raise RolloutFailed("the sim restarted during the rollout (its clock went back)")
        if not all_in():
            reason = (
                f"no result {self.settings.result_grace:.1f} s (sim time) after the rollout's end"
                if past_due()
                else f"no answer within {timeout:.0f} s"
            )
            late = " and ".join(arm for arm, f in results.items() if not f.done())
            raise RolloutFailed(f"{late} execute: {reason}")
        return {arm: f.result() for arm, f in results.items()}

    def _cancel(self, goals: dict[str, GoalInFlight]) -> None:
        """Cancel a failed rollout's goals and wait (briefly) until the executors have let go of them,
        so that the next goal is not refused as busy."""
        for goal in goals.values():
            goal.cancel()
        futures.wait(
            [g.result for g in goals.values()], min(self.settings.service_timeout, self.settings.cancel_settle)
        )


def _outcome(future: futures.Future, what: str, timeout: float) -> Any:
    """The result of a done future, or RolloutFailed naming ``what`` (no answer, or its exception)."""
    if not future.done():
        raise RolloutFailed(f"{what}: no answer within {timeout:.0f} s")
    if future.exception() is not None:
        raise RolloutFailed(f"{what}: {future.exception()}")
    return future.result()


def _first_failure(results: dict[str, futures.Future]) -> RolloutFailed | None:
    """The failure of the first arm (in order) whose result is in and failed, None if there is none yet."""
    for arm, f in results.items():
        if not f.done():
            continue
        if f.exception() is not None:
            return RolloutFailed(f"{arm} arm: {f.exception()}")
        if not f.result().success:
            return RolloutFailed(f"{arm} arm: {f.result().message}", f.result().failure)
    return None

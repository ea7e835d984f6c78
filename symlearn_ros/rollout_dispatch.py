"""The rollouts of one update on several robots, ROS-free: each goes to whichever robot is free.

:class:`RolloutDispatcher` holds one scorer per robot (a
:class:`~symlearn_ros.rollout_orchestration.DualArmRollouts` with that robot's backend and clock). For an
update's rollouts, each robot takes the next rollout not yet taken as soon as it is done with its last;
each score lands at its rollout's index, whichever robot ran it. A rollout that fails is tried again on
the robot that took it, by the failure kinds of ``DualArmRollouts.score``, and then has no score (None),
as with one robot. Only robots that are up take rollouts: :meth:`RolloutDispatcher.watch`, called every
:data:`WATCH_PERIOD` by the owner, follows each robot's ``is_up`` (its clock ticks, its executors' action
servers are there) and logs when one goes down or comes back. A rollout that a robot could not run because
it is down (:class:`~symlearn_ros.rollout_orchestration.RobotDown`, from scorers made with ``hand_over``)
goes back to the pending ones, for the next robot that is up; while every robot is down they wait for one
to come back. On a stop request no robot takes another rollout; those already running end first.
With one robot the rollouts run one after another in the caller's thread, as before there were several,
and a robot that is down is waited for by its scorer (its nodes are respawned).
That a result does not depend on which robot ran it is the rollouts' part: each starts from a reset
(``RolloutRequest.reset_scene`` or ``reset_arms``) and is timed from the reset's own sim time, so a rollout
handed over from a robot that went down gives the result it would have given there.
"""

from __future__ import annotations

import collections
import queue
import threading
from collections.abc import Callable, Sequence
from concurrent import futures
from typing import Protocol

from symlearn_ros.rollout_orchestration import Log, RobotDown, RolloutRequest, Score

#: Wall seconds between two looks at whether each robot is up (:meth:`RolloutDispatcher.watch`).
WATCH_PERIOD = 1.0


class Scorer(Protocol):
    """One robot's rollouts (:class:`~symlearn_ros.rollout_orchestration.DualArmRollouts`)."""

    def score(self, request: RolloutRequest) -> Score | None:
        """The rollout's score, None if it could not be scored; raises RobotDown if the robot is down."""

    def is_up(self) -> bool:
        """Whether the robot can run rollouts now."""

    def wake(self) -> None:
        """Have the scorer's waits check again whether the robot is up and whether the run is to stop."""


class RolloutDispatcher:
    """Scores rollouts on whichever robot is free and up (see module docstring).

    Parameters
    ----------
    robots : sequence of Scorer
        One per robot; at least one.
    stop : threading.Event
        Set when the run is to stop: no robot takes another rollout (call :meth:`wake` after setting it).
    log : Log
    names : sequence of str, optional
        The robots' names for the log (default: ``robot0``, ``robot1``, ...).
    """

    def __init__(
        self, robots: Sequence[Scorer], stop: threading.Event, log: Log, names: Sequence[str] | None = None
    ) -> None:
        if not robots:
            raise ValueError("a dispatcher needs at least one robot")
        self.robots = list(robots)
        self.names = list(names or [f"robot{k}" for k in range(len(self.robots))])
        self.stop = stop
        self.log = log
        self._changed = threading.Condition()  # a robot's state, the pending rollouts or the stop request
        self._up: list[bool | None] = [None] * len(self.robots)  # None: not looked at yet (taken as up)
        # Long-lived threads, one per robot (a thread per update would fragment the heap, see RunWorker).
        self._threads = [_Worker(f"rollouts-{name}") for name in self.names] if len(self.robots) > 1 else []

    def score_all(self, requests: Sequence[RolloutRequest]) -> list[Score | None]:
        """Each request's score (None: not scored, or not started because of a stop request), in order.

        Raises
        ------
        Exception
            Whatever a scorer raised (a bug: ``score`` reports a failed rollout as None); the other robots
            end their current rollout first.
        """
        scores: list[Score | None] = [None] * len(requests)
        if not self._threads:
            for k, request in enumerate(requests):
                if self.stop.is_set():
                    break
                scores[k] = self.robots[0].score(request)
            return scores
        work = _Work(len(requests))
        running = [
            worker.submit(lambda r=r: self._serve(r, requests, work, scores)) for r, worker in enumerate(self._threads)
        ]
        futures.wait(running)
        for done in running:
            done.result()
        return scores

    def score(self, request: RolloutRequest) -> Score | None:
        """One rollout's score on the first free robot (None: not scored)."""
        return self.score_all([request])[0]

    def watch(self) -> None:
        """Look at whether each robot is up; log and wake the waits where that changed."""
        for robot, scorer in enumerate(self.robots):
            up = scorer.is_up()
            if up != self._up[robot]:
                self._set_up(robot, up, self._up[robot])

    def wake(self) -> None:
        """Have every wait check again (after the stop request was set)."""
        with self._changed:
            self._changed.notify_all()
        for scorer in self.robots:
            scorer.wake()

    def _set_up(self, robot: int, up: bool, before: bool | None) -> None:
        """Record that ``robot`` is up or down (``before``: what it was, None if not known), log the change, and
        wake the waits."""
        name = self.names[robot]
        if up and before is False:
            self.log.info(f"{name} is up: it takes rollouts")
        elif not up:  # at start (not up yet) for information; later a warning
            why = "(its clock is silent or an executor's action server is gone): its rollouts go to the other robots"
            # One call site per severity: an rclpy logger raises if a call site's severity changes.
            if before is None:
                self.log.info(f"{name} is not up yet {why}")
            else:
                self.log.warning(f"{name} is down {why}")
        with self._changed:
            self._up[robot] = up
            self._changed.notify_all()
        self.robots[robot].wake()

    def _take(self, robot: int, work: _Work) -> int | None:
        """The index of the next rollout for ``robot``, once it is up; None when there is none left for it."""
        with self._changed:
            self._changed.wait_for(
                lambda: (
                    self.stop.is_set()
                    or work.abort
                    or work.finished()
                    or (bool(work.pending) and self._up[robot] is not False)
                )
            )
            if self.stop.is_set() or work.abort or not work.pending:
                return None
            work.running += 1
            return work.pending.popleft()

    def _serve(self, robot: int, requests: Sequence[RolloutRequest], work: _Work, scores: list[Score | None]) -> None:
        """Robot ``robot`` scores pending rollouts until none is left, the run is to stop or a robot raised."""
        while (k := self._take(robot, work)) is not None:
            self.log.info(f"rollout {requests[k].rollout_id} on {self.names[robot]}")
            handed_over = False
            try:
                scores[k] = self.robots[robot].score(requests[k])
            except RobotDown as exc:
                handed_over = True
                self.log.warning(f"rollout {requests[k].rollout_id} handed over: {self.names[robot]} is down ({exc})")
            except BaseException:
                with self._changed:
                    work.abort = True
                raise
            finally:
                with self._changed:
                    work.running -= 1
                    if handed_over:
                        work.pending.appendleft(k)
                    self._changed.notify_all()
            if handed_over and self._up[robot] is not False:  # not yet seen down by watch(); it took a rollout: up
                self._set_up(robot, False, True)

    def close(self) -> None:
        """End the robots' threads (after their current rollouts)."""
        for worker in self._threads:
            worker.close()


class _Work:
    """The rollouts of one :meth:`RolloutDispatcher.score_all` (guarded by the dispatcher's condition)."""

    def __init__(self, count: int) -> None:
        self.pending: collections.deque[int] = collections.deque(range(count))
        self.running = 0
        self.abort = False  # a robot raised: the others take no further rollout either

    def finished(self) -> bool:
        """No rollout is left to take, nor running (a running one may come back, handed over)."""
        return not self.pending and self.running == 0


class _Worker:
    """A daemon thread that runs the callables handed to it one after another (a process that ends does not
    wait for a rollout in progress: its node is gone)."""

    def __init__(self, name: str) -> None:
        self._jobs: queue.SimpleQueue[tuple[Callable[[], object], futures.Future] | None] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(self, job: Callable[[], object]) -> futures.Future:
        """Run ``job`` after the jobs before it; its future has its result or exception."""
        done: futures.Future = futures.Future()
        self._jobs.put((job, done))
        return done

    def close(self) -> None:
        """End the thread after the jobs handed to it so far."""
        self._jobs.put(None)
        self._thread.join()

    def _run(self) -> None:
        while (item := self._jobs.get()) is not None:
            job, done = item
            try:
                done.set_result(job())
            except BaseException as exc:
                done.set_exception(exc)

"""The rollouts of one update on several robots, ROS-free: each goes to whichever robot is free.

:class:`RolloutDispatcher` holds one scorer per robot (a
:class:`~symlearn_ros.rollout_orchestration.DualArmRollouts` with that robot's backend and clock). For an
update's rollouts, each robot takes the next rollout not yet taken as soon as it is done with its last;
each score lands at its rollout's index, whichever robot ran it. A rollout that fails is tried again on
the robot that took it, by the failure kinds of ``DualArmRollouts.score``, and then has no score (None),
as with one robot. On a stop request no robot takes another rollout; those already running end first.
With one robot the rollouts run one after another in the caller's thread, as before there were several.
That a result does not depend on which robot ran it is the rollouts' part: each starts from a reset
(``RolloutRequest.reset_scene`` or ``reset_arms``) and is timed from the reset's own sim time.
"""

from __future__ import annotations

import functools
import queue
import threading
from collections.abc import Callable, Sequence
from concurrent import futures
from typing import Protocol

from symlearn_ros.rollout_orchestration import Log, RolloutRequest, Score


class Scorer(Protocol):
    """One robot's rollouts (:class:`~symlearn_ros.rollout_orchestration.DualArmRollouts`)."""

    def score(self, request: RolloutRequest) -> Score | None:
        """The rollout's score, None if it could not be scored."""


class RolloutDispatcher:
    """Scores rollouts on whichever robot is free (see module docstring).

    Parameters
    ----------
    robots : sequence of Scorer
        One per robot; at least one.
    stop : threading.Event
        Set when the run is to stop: no robot takes another rollout.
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
        pending: queue.SimpleQueue[int] = queue.SimpleQueue()
        for k in range(len(requests)):
            pending.put(k)
        abort = threading.Event()  # a robot raised: the others take no further rollout either
        if not self._threads:
            self._serve(0, requests, pending, scores, abort)
            return scores
        running = [
            worker.submit(functools.partial(self._serve, r, requests, pending, scores, abort))
            for r, worker in enumerate(self._threads)
        ]
        futures.wait(running)
        for done in running:
            done.result()
        return scores

    def score(self, request: RolloutRequest) -> Score | None:
        """One rollout's score on the first free robot (None: not scored)."""
        return self.score_all([request])[0]

    def _serve(
        self,
        robot: int,
        requests: Sequence[RolloutRequest],
        pending: queue.SimpleQueue[int],
        scores: list[Score | None],
        abort: threading.Event,
    ) -> None:
        """Robot ``robot`` scores pending rollouts until none is left, the run is to stop or a robot raised."""
        while not self.stop.is_set() and not abort.is_set():
            try:
                k = pending.get_nowait()
            except queue.Empty:
                return
            if self._threads:
                self.log.info(f"rollout {requests[k].rollout_id} on {self.names[robot]}")
            try:
                scores[k] = self.robots[robot].score(requests[k])
            except BaseException:
                abort.set()
                raise

    def close(self) -> None:
        """End the robots' threads (after their current rollouts)."""
        for worker in self._threads:
            worker.close()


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

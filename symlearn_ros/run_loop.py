"""A learning run driven to its end on the robot, ROS-free: the learner node's worker.

:class:`RunLoop` takes a :class:`~symlearn_ros.run.LearningRun` from its next
iteration on. Every iteration's rollouts are executed and scored on whichever
robot is free (:class:`~symlearn_ros.rollout_dispatch.RolloutDispatcher`), each
reward at its rollout's index; one that could
not be scored gets reward NaN, which the run replaces by the iteration's
lowest. An iteration none of whose rollouts was scored is not counted: it is
proposed again (the same rollouts) after ``retry_pause`` seconds, so a run
waits for a restarted node instead of losing updates. At the end the final
mean policy is executed once and the report written. A stop request ends the
run after its current rollout; that iteration is proposed again on resume.
:class:`RunWorker` runs the learner's runs one after another on one thread;
after each report :func:`release_freed_memory` gives the heap back to the OS.
"""

from __future__ import annotations

import ctypes
import gc
import queue
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Protocol

import numpy as np

from symlearn_ros.demos import DemoSource, load_demo_copies
from symlearn_ros.report import write_run_report
from symlearn_ros.rollout_dispatch import RolloutDispatcher
from symlearn_ros.rollout_orchestration import Log, RolloutRequest
from symlearn_ros.run import LearningRun


def _glibc_malloc_trim() -> Callable[[int], int] | None:
    """glibc's ``malloc_trim``, or None where the C library has none (musl, macOS, Windows)."""
    try:
        trim = ctypes.CDLL(None).malloc_trim
    except (OSError, TypeError, AttributeError):  # TypeError: Windows has no CDLL(None)
        return None
    trim.argtypes, trim.restype = [ctypes.c_size_t], ctypes.c_int
    return trim


_MALLOC_TRIM = _glibc_malloc_trim()


def release_freed_memory() -> bool:
    """Free the garbage cycles a run report leaves and return the heap's free memory to the OS.

    A report's figures leave reference cycles that only a full collection frees, and glibc keeps what is
    freed in its arenas for later allocations; ``malloc_trim(0)`` gives their free pages back. Without both,
    the learner's resident memory grew at the end of every run (docs/reliability.md, "Soak benchmark").
    Without glibc only the collection is done.

    Returns
    -------
    bool
        Whether ``malloc_trim`` returned memory to the OS (False without glibc).
    """
    gc.collect()
    return _MALLOC_TRIM is not None and bool(_MALLOC_TRIM(0))


class RunObserver(Protocol):
    """What the caller shows of a run (the learner node publishes it)."""

    def progress(self, run: LearningRun, message: str = "") -> None:
        """The run's state changed (started, an iteration done, stopped, failed, complete)."""

    def policy_updated(self, run: LearningRun) -> None:
        """An iteration was completed: the mean policy (and surface) changed."""


def rollout_request(
    run: LearningRun, rollout_id: str, left: np.ndarray, right: np.ndarray, reset_arms: bool = False
) -> RolloutRequest:
    """The request for one of a run's rollouts: end-effector paths (N, 3) [m] of both arms; ``reset_arms``:
    reset the sim first even if the task has no scene (:class:`RolloutRequest`)."""
    dt, _ = run.rollout_times()
    spec = run.spec
    orientation = {arm: run.orientation(arm) for arm in ("left", "right")}
    return RolloutRequest(
        rollout_id,
        spec.name,
        run.config.seed,
        left,
        right,
        dt,
        orientation,
        bool(spec.scene),
        spec.release_at_end,
        reset_arms,
    )


class RunLoop:
    """Drives learning runs to their end (see module docstring).

    Parameters
    ----------
    rollouts : RolloutDispatcher
        The robots the rollouts run on.
    observer : RunObserver
    demos : DemoSource
        The demonstrations, for the report's trajectory plot of a run that kept no copy of its own.
    images : Path
        Folder of the reward evaluator's rollout images (for the report).
    retry_pause : float
        Wall seconds before an iteration none of whose rollouts was scored is proposed again.
    stop : threading.Event
        Set to stop the run after its current rollout.
    log : Log
    reset_arms : bool
        Reset the sim before every rollout, also of a task without a scene (:func:`rollout_request`).
    """

    def __init__(
        self,
        rollouts: RolloutDispatcher,
        observer: RunObserver,
        demos: DemoSource,
        images: Path,
        retry_pause: float,
        stop: threading.Event,
        log: Log,
        reset_arms: bool = False,
    ) -> None:
        self.rollouts = rollouts
        self.reset_arms = reset_arms
        self.observer = observer
        self.demos = demos
        self.images = Path(images)
        self.retry_pause = retry_pause
        self.stop = stop
        self.log = log

    def run(self, run: LearningRun) -> None:
        """Run ``run`` to its end, or until stopped; a failure is recorded in the run, never raised."""
        try:
            self.observer.progress(run, "started")
            while not run.finished:
                if self.stop.is_set():
                    run.set_status("stopped", f"stopped before iteration {run.next_index}")
                    self.observer.progress(run)
                    self.log.info(f"run {run.run_id} stopped; resume with its run id")
                    return
                self._iteration(run)
            self._score_mean_policy(run)
            self._write_report(run)
            release_freed_memory()
            self.observer.progress(run, f"report: {run.run_dir / 'report.md'}")
            self.log.info(f"run {run.run_id} complete; report in {run.run_dir / 'report.md'}")
        except Exception as exc:
            self.log.error(f"run {run.run_id} failed: {type(exc).__name__}: {exc}")
            try:
                run.set_status("failed", f"{type(exc).__name__}: {exc}")
            finally:
                self.observer.progress(run)

    def _iteration(self, run: LearningRun) -> None:
        """Execute, score and complete one iteration; on a stop request it is dropped (a resume repeats it)."""
        proposal = run.propose()
        requests = [
            rollout_request(
                run,
                f"{run.run_id}-i{run.next_index:04d}-r{k:03d}",
                proposal.left[k],
                proposal.right[k],
                self.reset_arms,
            )
            for k in range(proposal.left.shape[0])
        ]
        scores = self.rollouts.score_all(requests)
        rewards = np.array([np.nan if scored is None else scored.reward for scored in scores])
        if self.stop.is_set():
            return
        record = run.complete(proposal, rewards)
        if record is None:
            self.log.error(
                f"run {run.run_id}: no rollout of iteration {run.next_index} could be scored; retrying the iteration"
            )
            self.stop.wait(self.retry_pause)  # e.g. the robot is down: do not spin
            return
        if not run.finished:  # the final iteration is published once the report exists
            self.observer.progress(run)
        self.observer.policy_updated(run)
        self.log.info(
            f"run {run.run_id} iteration {record.update_index}/{run.config.n_updates}: mean reward "
            f"{record.mean_reward:.4g} "
            f"(95% CI {record.ci95_low:.4g} .. {record.ci95_high:.4g}), {len(record.failed)} failed, KL {record.kl:.3g}"
        )

    def _score_mean_policy(self, run: LearningRun) -> None:
        """Execute the final mean policy once (no exploration) and keep its score in the run state."""
        left, right = run.strategy.mean_trajectories()
        scored = self.rollouts.score(rollout_request(run, f"{run.run_id}-final-mean", left, right, self.reset_arms))
        if scored is None:
            run.record_final_mean({"success": False})
            return
        run.record_final_mean(
            {"success": True, "reward": scored.reward, "terms": scored.terms, "metrics": scored.metrics}
        )

    def _write_report(self, run: LearningRun) -> None:
        copies = run.run_dir / "demos"  # a run made before runs kept their demos has none
        demos = (
            load_demo_copies(copies, run.config.task, run.state["demos"], run.spec.n_steps)
            if copies.is_dir()
            else self.demos.load_task(run.config.task, run.spec.n_steps)
        )
        images = sorted(self.images.glob(f"{run.run_id}-*_after.png")) if self.images.is_dir() else []
        extra = ""
        if images:
            extra = "## Towel after rollouts (first, one per iteration)\n\n" + "\n".join(
                f"![{p.stem}]({Path('../../rollouts') / p.name})" for p in images if p.stem.endswith("r000_after")
            )
        write_run_report(run, demos, extra)


class RunWorker:
    """Runs ``target(run)`` for one run at a time, every run on the same long-lived daemon thread.

    It has the ``is_alive`` and ``join`` of the thread per run that it replaces. A new thread per run made
    the learner's resident memory grow run after run: glibc's allocator keeps what each new thread's fits,
    plots and messages fragmented (docs/reliability.md, "Soak benchmark").

    Parameters
    ----------
    target : callable
        Drives one run to its end; it must not raise (``RunLoop.run`` records failures in the run).
    name : str
        The thread's name.
    """

    def __init__(self, target: Callable[[LearningRun], None], name: str = "learning") -> None:
        self._target = target
        self._runs: queue.SimpleQueue[LearningRun] = queue.SimpleQueue()
        self._idle = threading.Event()
        self._idle.set()
        self.thread = threading.Thread(target=self._serve, name=name, daemon=True)
        self.thread.start()

    def start(self, run: LearningRun) -> None:
        """Start ``run`` (the caller has made sure that no run is in progress)."""
        self._idle.clear()
        self._runs.put(run)

    def is_alive(self) -> bool:
        """Whether a run is in progress."""
        return not self._idle.is_set()

    def join(self, timeout: float | None = None) -> bool:
        """Wait until no run is in progress, at most ``timeout`` seconds; return whether none is."""
        return self._idle.wait(timeout)

    def _serve(self) -> None:
        while True:
            run = self._runs.get()
            try:
                self._target(run)
            finally:
                self._idle.set()

"""The robot's clock as a learner sees it: the latest sim time, and waits on it.

A node feeds :meth:`SimClock.tick` with every time it receives (``/clock``);
the rollout orchestration waits on it for the sim to advance, for the robot
to come back, or for futures to complete before a sim-time deadline. A wait
is woken by the ticks it asks for and by :meth:`SimClock.notify`, never by
polling.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable


class SimClock:
    """The latest sim time [s] and the wall time at which it arrived; thread-safe."""

    def __init__(self) -> None:
        self._changed = threading.Condition()
        self._now: float | None = None
        self._last_tick = -math.inf
        self._alarms: list[float] = []  # per waiter: the sim time from which on ticks wake it
        self._restarts = 0

    def tick(self, sim_time: float) -> None:
        """Record a sim time [s] received now; wake the waiters whose alarm it reaches (every waiter if the clock
        went back: :attr:`restarts`)."""
        with self._changed:
            went_back = self._now is not None and sim_time < self._now
            self._now, self._last_tick = sim_time, time.monotonic()
            if went_back:
                self._restarts += 1
                self._changed.notify_all()
            elif self._alarms and sim_time >= min(self._alarms):
                self._changed.notify_all()

    @property
    def now(self) -> float | None:
        """The latest sim time [s], None before the first tick."""
        return self._now

    @property
    def restarts(self) -> int:
        """How often the clock went back: a robot's clock only goes forward (a reset keeps counting), so each is a
        simulator (or robot driver) that started again, and the goals it had are gone."""
        return self._restarts

    def silent_for(self) -> float:
        """Wall seconds since the last tick (inf before the first)."""
        return time.monotonic() - self._last_tick

    def notify(self) -> None:
        """Wake every waiter to check its condition again (something other than the clock changed)."""
        with self._changed:
            self._changed.notify_all()

    def wait(self, condition: Callable[[], bool], timeout: float, alarm: float = math.inf) -> bool:
        """Block until ``condition()`` holds, at most ``timeout`` wall seconds.

        Parameters
        ----------
        condition : callable
            Checked at once, on every :meth:`notify` and on every tick at or after ``alarm``.
        timeout : float
            Longest wait [s, wall time].
        alarm : float
            Sim time [s] from which on ticks wake the wait (``-inf``: every tick; ``inf``: none).

        Returns
        -------
        bool
            Whether ``condition()`` holds on return.
        """
        with self._changed:
            self._alarms.append(alarm)
            try:
                return bool(self._changed.wait_for(condition, max(timeout, 0.0)))
            finally:
                self._alarms.remove(alarm)

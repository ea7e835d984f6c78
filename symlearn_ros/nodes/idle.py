"""Idle pacing of the lockstep simulation: a session with nothing to do costs a few % of a core, not 1.5 cores.

In lockstep the simulation races sim time: it integrates as soon as both arms answered a state, and the
bridge and both executors then use about 1.5 cores for as long as a session runs, doing nothing. When
nothing happens (no arm goal, demonstration, reset or gripper command), :class:`IdlePacer` makes the loop
wait after each step so that it runs at most ``idle_rate`` control steps per wall second; the executors
follow, answering each state as ever. The world is not frozen: every wait in the system is on sim time,
the learner and the executors take a silent clock or a missing fresh ``/joint_states`` for a dead
simulator, and each effort command is tagged with the stamp of the state it answers, so the loop keeps
stepping, publishing and waiting for the answers, only slower. Physics is the same steps at any pace.

What counts as activity, the reset rule and the defaults: :class:`IdlePacer` and the bridge's
parameters ``idle_rate`` and ``idle_after``. Realtime mode is not paced (it paces itself to real time).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from action_msgs.msg import GoalStatus, GoalStatusArray
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import qos_profile_action_status_default
from rclpy.subscription import Subscription

from symlearn_ros.robot.model import ARMS

#: Longest wall time [s] a reset keeps the simulation at full speed while no arm goal follows it.
RESET_HOLD = 30.0
#: Sim seconds after a reset that the lockstep runs at real time (at most) until both arms have a goal: a rollout
#: is timed from the reset in sim time (the learner's approach begins 0.25 s after it), but its goals travel in
#: wall time; at full speed (5x real time, composed) they had a fifth of that to arrive before they were late.
RESET_REAL_TIME = 1.0
#: Wall seconds between two looks for arm action servers gone with a goal active (:func:`watch_arm_goals`).
GONE_CHECK = 2.0
#: Goal states in which a goal counts as active (action_msgs/GoalStatus).
ACTIVE_STATES = frozenset({GoalStatus.STATUS_ACCEPTED, GoalStatus.STATUS_EXECUTING, GoalStatus.STATUS_CANCELING})


#: The arms' actions whose goals keep the simulation at full speed: ``reason -> (arm, action name)``. Relative: in
#: the bridge's namespace, its own robot's (``/left/...`` for the only robot, ``/robot1/left/...`` for robot1,
#: where robot1's executors serve them: their namespace, and :mod:`symlearn_ros.robot_names`' remapping).
ARM_GOALS = {
    reason: (arm, name)
    for arm in ARMS
    for reason, name in (
        (f"{arm} rollout", f"{arm}/arm_executor/execute_rollout"),
        (f"{arm} joint trajectory", f"{arm}_arm_controller/follow_joint_trajectory"),
    )
}
#: :data:`ARM_GOALS` as ``(reason, action name)`` pairs.
ARM_ACTIONS = [(reason, name) for reason, (_, name) in ARM_GOALS.items()]


def any_goal_active(msg: GoalStatusArray) -> bool:
    """Whether an action server's status list (``<action>/_action/status``) has a goal accepted, executing or
    being canceled."""
    return any(s.status in ACTIVE_STATES for s in msg.status_list)


class IdlePacer:
    """Whether the lockstep loop runs at full speed or paced, and the pacing wait itself.

    Active (full speed) while any source of activity is on (:meth:`set_active`: an arm's action goal, a
    demonstration), after a momentary one (:meth:`touch`: a gripper command, a world change) and until
    ``after`` seconds of wall time and of sim time both passed since the last of these ended: the sim time
    covers what follows a rollout on sim time (the reward evaluator's scoring frame, 1 s after its end by
    default) on a loaded machine, where 2 s of wall time can be less than a second of sim time. After a
    reset (:meth:`reset`) it also stays active until an arm goal started (the goal then keeps it active,
    and ``after`` follows its end: the orchestration times a rollout from the reset's stamp, and though the
    pace changes no physics, the world keeps one pace from the reset to the goal), or ``reset_hold`` wall
    seconds passed (a reset by hand that no goal follows). Until both arms have a goal, and for at most the
    first :data:`RESET_REAL_TIME` sim seconds after the reset, the loop runs at real time, so that the goals of
    a bimanual rollout timed from the reset arrive before its start: the first arm's goal does not race the
    sim past the second's. Once the last arm goal ended, it runs at real time too, until idle or the next
    activity: the reward evaluator scores the first frame ``settle_time`` (1 s) of sim time after a rollout's end,
    and the learner asks for it in wall time, once both results came; at full speed (5x real time composed) the
    sim ran past the evaluator's frame window (4 s of sim time) before it asked, or its camera came faster than
    the evaluator took the images, and another frame was scored (2 of 146 rollouts of a composed main job).
    Idle, :meth:`pace` waits until ``1 / rate`` wall seconds after its previous return, on an event that any
    activity sets: the loop wakes at once. Each switch is logged. Thread-safe: the signals come from the
    node's executor, :meth:`pace` from the loop.

    Parameters
    ----------
    rate : float
        Largest number of control steps per wall second while idle.
    after : float
        Seconds (wall and sim, both) after the last activity before the pace drops.
    reset_hold : float
        Longest wall time [s] a reset keeps full speed while no arm goal follows it.
    log : callable
        Takes each switch's log line.
    clock : callable
        Wall time [s] (monotonic; injected by the tests).
    """

    def __init__(
        self,
        rate: float,
        after: float,
        reset_hold: float,
        log: Callable[[str], None],
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.rate, self.after, self.reset_hold, self._log, self._clock = rate, after, reset_hold, log, clock
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._sources: dict[str, bool] = {}  # reason -> on
        self._last = clock()  # when the last activity ended (start-up counts as one)
        self._sim = 0.0  # the latest sim time [s] (from pace)
        self._last_sim = 0.0  # the sim time when the last activity ended
        self._reset_at: float | None = None  # a reset still waiting for an arm goal
        self._goal_arms: set[str] | None = None  # arms with a goal since a reset still paced at real time
        self._after_goal = False  # the last arm goal ended, and nothing since: at real time
        self._rt_origin: tuple[float, float] | None = None  # (wall, sim) [s] of a real-time stretch's first step
        self._tick = self._last  # when the previous pause ended
        self._touched = "start-up"  # the last momentary activity
        self.idle = False
        self.switches = 0  # to idle and back, so far

    def set_active(self, reason: str, on: bool) -> None:
        """Turn the activity ``reason`` on or off. An arm goal (a reason of :data:`ARM_GOALS`) turned on ends a
        reset's hold, and goals of both arms end its real-time stretch; the end of the last arm goal starts one."""
        arm_goal = ARM_GOALS[reason][0] if reason in ARM_GOALS else None
        with self._lock:
            ended = self._sources.get(reason, False) and not on
            if ended:
                self._last, self._last_sim = self._clock(), self._sim
            self._sources[reason] = on
            if on:
                self._after_goal = False
            elif ended and arm_goal is not None:
                if not any(self._sources.get(r, False) for r in ARM_GOALS):  # a reset's wait is over too
                    self._after_goal, self._rt_origin, self._goal_arms = True, None, None
            if on and arm_goal is not None:
                self._reset_at = None
                if self._goal_arms is not None:
                    self._goal_arms.add(arm_goal)
                    if self._goal_arms >= set(ARMS):
                        self._goal_arms = None
        if on:
            self._wake.set()

    def is_active(self, reason: str) -> bool:
        """Whether the activity ``reason`` is on."""
        with self._lock:
            return self._sources.get(reason, False)

    def touch(self, reason: str) -> None:
        """A momentary activity (a gripper command, a world change): full speed for ``after`` from now."""
        with self._lock:
            self._last, self._last_sim, self._touched = self._clock(), self._sim, reason
        self._wake.set()

    def reset(self) -> None:
        """A reset: active until an arm goal started, at most ``reset_hold`` from now (at real time until both arms
        have a goal, for at most its first :data:`RESET_REAL_TIME` s of sim time, then full speed)."""
        with self._lock:
            self._reset_at, self._rt_origin, self._goal_arms, self._after_goal = self._clock(), None, set(), False
        self.touch("reset")

    def _why_active(self, now: float) -> str | None:
        """The reason for full speed at ``now``, None if idle (under the lock)."""
        on = [reason for reason, active in self._sources.items() if active]
        if on:
            return ", ".join(sorted(on))
        if self._reset_at is not None:
            if now - self._reset_at < self.reset_hold:
                return (
                    f"reset, until an arm goal; at real time until both arms have one, for at most "
                    f"{RESET_REAL_TIME:g} s of sim time"
                )
            self._reset_at = None
        if now - self._last < self.after or self._sim - self._last_sim < self.after:
            return self._touched
        return None

    def check(self, sim_time: float) -> bool:
        """Whether the loop is idle now, at sim time ``sim_time`` [s]; logs a switch."""
        now = self._clock()
        with self._lock:
            self._sim = sim_time
            why = self._why_active(now)
            quiet = now - self._last
        if why is None and not self.idle:
            self.idle, self._tick = True, now
            with self._lock:
                self._after_goal = False
            self._wake.clear()
            self.switches += 1
            self._log(
                f"idle: pacing the lockstep at {self.rate:g} steps/s "
                f"(no goal, demonstration or reset for {quiet:.1f} s)"
            )
        elif why is not None and self.idle:
            self.idle = False
            self.switches += 1
            self._log(f"active: full speed ({why})")
        return self.idle

    def pace(self, sim_time: float) -> None:
        """After publishing the state of ``sim_time`` [s]: if idle, wait until ``1 / rate`` after the previous
        pause ended; after a reset, until both arms have a goal and for at most :data:`RESET_REAL_TIME` s of sim
        time, and after the last arm goal's end, until real time caught up with ``sim_time`` (activity wakes
        either)."""
        if not self.check(sim_time):
            self._real_time(sim_time)
            return
        delay = self._tick + 1.0 / self.rate - self._clock()
        if delay > 0.0 and self._wake.wait(delay):
            self._wake.clear()
            self.check(sim_time)
        self._tick = self._clock()

    def _real_time(self, sim_time: float) -> None:
        """In a real-time stretch (after a reset, until both arms have a goal, for its first :data:`RESET_REAL_TIME`
        s of sim time; after the last arm goal's end, until idle or the next activity): wait until as much wall time
        as sim time passed since its first paced step."""
        with self._lock:
            resetting = self._goal_arms is not None
            if not (resetting or self._after_goal):
                return
            if self._rt_origin is None:
                self._rt_origin = (self._clock(), sim_time)
            wall0, sim0 = self._rt_origin
        if resetting and sim_time - sim0 > RESET_REAL_TIME:
            return
        delay = wall0 + (sim_time - sim0) - self._clock()
        if delay > 0.0 and self._wake.wait(delay):
            self._wake.clear()


def watch_arm_goals(node: Node, pacer: IdlePacer, **kwargs: Any) -> list[Subscription]:
    """Subscribe ``node`` to the status topics of :data:`ARM_ACTIONS` (QoS as rclpy's action servers publish
    them: reliable, transient local, keep last 1), each turning its reason on while a goal is active;
    ``kwargs`` go to ``create_subscription`` (a callback group). An executor that died with a goal active
    sends no status again: every :data:`GONE_CHECK` wall seconds a reason whose server is gone turns off.
    Returns the subscriptions."""
    subs = [
        node.create_subscription(
            GoalStatusArray,
            f"{name}/_action/status",
            lambda msg, r=reason: pacer.set_active(r, any_goal_active(msg)),
            qos_profile_action_status_default,
            **kwargs,
        )
        for reason, name in ARM_ACTIONS
    ]

    def forget_gone() -> None:
        for (reason, _), sub in zip(ARM_ACTIONS, subs):
            if pacer.is_active(reason) and node.count_publishers(sub.topic_name) == 0:
                pacer.set_active(reason, False)

    node.create_timer(GONE_CHECK, forget_gone, clock=Clock(clock_type=ClockType.STEADY_TIME), **kwargs)
    return subs

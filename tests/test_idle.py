"""Idle pacing (issue 12): with nothing to do the lockstep slows down, and wakes at once when something comes.

The pacer's state machine runs on an injected clock, without ROS; over real DDS the simulator and both
executors then show the switch, a bounded sim time while idle (an upper bound: load can only lower it), the
return to full speed for a goal, and full speed from a reset until an arm goal.
"""

from __future__ import annotations

import threading
import time

import pytest
from action_msgs.msg import GoalStatus, GoalStatusArray
from nodesys import node_system
from reliability_helpers import wait_for

from symlearn_ros.nodes.idle import RESET_REAL_TIME, IdlePacer, any_goal_active


class FakeClock:
    """Wall time that moves only when told."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def pacer():
    clock, lines = FakeClock(), []
    p = IdlePacer(20.0, 2.0, 30.0, lines.append, clock)
    p.clock, p.lines = clock, lines
    return p


def test_idle_only_after_idle_after_seconds_without_activity(pacer):
    assert not pacer.check(pacer.clock.now)
    pacer.clock.now += 1.9
    assert not pacer.check(pacer.clock.now)
    pacer.clock.now += 0.2
    assert pacer.check(pacer.clock.now)
    assert pacer.lines == ["idle: pacing the lockstep at 20 steps/s (no goal, demonstration or reset for 2.1 s)"]


def test_an_active_source_keeps_full_speed_until_idle_after_past_its_end(pacer):
    pacer.clock.now += 5.0
    assert pacer.check(pacer.clock.now)
    pacer.set_active("left rollout", True)
    assert not pacer.check(pacer.clock.now) and pacer.is_active("left rollout")
    assert pacer.lines[-1] == "active: full speed (left rollout)"
    pacer.clock.now += 60.0  # a long goal: active all along
    assert not pacer.check(pacer.clock.now)
    pacer.set_active("left rollout", False)
    pacer.clock.now += 1.9
    assert not pacer.check(pacer.clock.now)
    pacer.clock.now += 0.2
    assert pacer.check(pacer.clock.now)
    assert pacer.switches == 3


def test_idle_after_counts_in_sim_time_too(pacer):
    """On a loaded machine the sim can lag: the scoring frame a second of sim time after a rollout comes first."""
    pacer.clock.now += 5.0
    assert pacer.check(pacer.clock.now)
    pacer.set_active("left rollout", True)
    pacer.set_active("left rollout", False)
    sim_end = pacer.clock.now
    pacer.clock.now += 10.0  # 10 s of wall time ...
    assert not pacer.check(sim_end + 1.9)  # ... but 1.9 s of sim time
    assert pacer.check(sim_end + 2.1)


def test_a_momentary_activity_gives_idle_after_seconds_and_names_itself(pacer):
    pacer.clock.now += 5.0
    assert pacer.check(pacer.clock.now)
    pacer.touch("gripper command")
    assert not pacer.check(pacer.clock.now)
    assert pacer.lines[-1] == "active: full speed (gripper command)"
    pacer.clock.now += 2.1
    assert pacer.check(pacer.clock.now)


def test_a_reset_keeps_full_speed_until_an_arm_goal_started_and_ended(pacer):
    pacer.reset()
    pacer.clock.now += 20.0
    assert not pacer.check(pacer.clock.now)  # far past idle_after: the reset waits for its goal
    pacer.set_active("demonstration", True)
    pacer.set_active("demonstration", False)  # not an arm goal: the reset still holds
    pacer.clock.now += 5.0
    assert not pacer.check(pacer.clock.now)
    pacer.set_active("right joint trajectory", True)
    pacer.clock.now += 5.0
    assert not pacer.check(pacer.clock.now)
    pacer.set_active("right joint trajectory", False)
    pacer.clock.now += 2.1
    assert pacer.check(pacer.clock.now)
    assert pacer.switches == 1


def test_a_reset_no_goal_follows_holds_full_speed_only_until_the_fallback(pacer):
    pacer.reset()
    pacer.clock.now += 29.9
    assert not pacer.check(pacer.clock.now)
    pacer.clock.now += 0.2
    assert pacer.check(pacer.clock.now)
    pacer.clock.now += 100.0
    assert pacer.check(pacer.clock.now)  # the reset's hold is over for good


def test_pace_waits_one_period_when_idle_and_not_at_all_when_active():
    pacer = IdlePacer(10.0, 0.0, 30.0, lambda _line: None)
    time.sleep(0.01)
    t0 = time.monotonic()
    pacer.pace(0.0)
    pacer.pace(0.0)
    assert time.monotonic() - t0 >= 0.19  # two periods of 0.1 s (a lower bound: load only adds)
    pacer.set_active("left rollout", True)
    for _ in range(100):
        pacer.pace(0.0)
    assert not pacer.idle


class RecordedWake(threading.Event):
    """The pacer's wake-up event, recording each wait's timeout [s] (and not waiting)."""

    def __init__(self) -> None:
        super().__init__()
        self.waits: list[float] = []

    def wait(self, timeout: float | None = None) -> bool:
        self.waits.append(timeout)
        return self.is_set()


def test_after_a_reset_the_lockstep_runs_at_real_time_until_both_arms_have_a_goal_for_at_most_its_first_second():
    """A rollout is timed from the reset in sim time, its goals come in wall time: until both arms have one, the
    pacer holds the sim to real time (a lower bound on the wall time only: load adds to it), for at most
    RESET_REAL_TIME s of sim time; the first arm's goal does not end it, the second's does."""
    pacer = IdlePacer(10.0, 2.0, 30.0, lambda _line: None)
    pacer.reset()
    t0 = time.monotonic()
    for k in range(101):  # 0.2 s of sim time at 500 Hz
        pacer.pace(5.0 + 0.002 * k)
    assert time.monotonic() - t0 >= 0.19 and not pacer.idle

    pacer.reset()
    pacer._wake = wake = RecordedWake()
    pacer.pace(9.0)  # the reset's first paced step: the origin
    pacer.pace(9.5)
    assert len(wake.waits) == 1 and 0.0 < wake.waits[0] <= 0.5
    pacer.pace(9.0 + RESET_REAL_TIME + 0.002)  # past the reset's first second of sim time: no wait
    assert len(wake.waits) == 1
    pacer.reset()
    pacer.pace(20.0)
    pacer.set_active("left rollout", True)  # one arm's goal: still at real time
    pacer.set_active("left joint trajectory", True)
    pacer.pace(20.5)
    assert len(wake.waits) == 2 and 0.0 < wake.waits[1] <= 0.5
    pacer.set_active("right rollout", True)  # both arms' goals: full speed from here on
    pacer.pace(20.7)
    assert len(wake.waits) == 2 and not pacer.idle


def test_after_the_last_arm_goal_ends_the_lockstep_runs_at_real_time_until_idle_or_the_next_goal():
    """The scoring frame comes settle_time of sim time after a rollout's end, the learner asks for it in wall time:
    from the end of the last arm goal on, the pacer holds the sim to real time (not while another goal still runs),
    until it is idle or a goal starts."""
    clock = FakeClock()
    pacer = IdlePacer(10.0, 2.0, 30.0, lambda _line: None, clock)
    pacer._wake = wake = RecordedWake()
    pacer.set_active("left rollout", True)
    pacer.set_active("right rollout", True)
    pacer.pace(5.0)
    pacer.set_active("left rollout", False)  # the right arm's goal still runs: full speed
    pacer.pace(5.5)
    assert wake.waits == []
    pacer.set_active("right rollout", False)  # the last one ended
    pacer.pace(6.0)  # the stretch's origin
    pacer.pace(6.5)
    assert len(wake.waits) == 1 and wake.waits[0] == pytest.approx(0.5)
    clock.now += 0.5
    pacer.pace(6.7)
    assert len(wake.waits) == 2 and wake.waits[1] == pytest.approx(0.2)
    pacer.set_active("left rollout", True)  # the next goal: full speed
    pacer.pace(7.5)
    assert len(wake.waits) == 2
    pacer.set_active("left rollout", False)
    pacer.pace(8.0)
    clock.now += 2.1
    pacer.pace(10.2)  # idle: the idle pace, the stretch over
    assert pacer.idle and wake.waits[-1] == pytest.approx(0.1)
    pacer.touch("gripper command")
    pacer.pace(10.3)
    assert not pacer.idle and len(wake.waits) == 3

    pacer.reset()  # one arm's goal after a reset: its end ends the reset's stretch and starts its own, uncapped
    pacer.set_active("right joint trajectory", True)
    pacer.set_active("right joint trajectory", False)
    pacer.pace(20.0)
    pacer.pace(20.0 + RESET_REAL_TIME + 0.5)
    assert len(wake.waits) == 4 and wake.waits[3] == pytest.approx(RESET_REAL_TIME + 0.5)


def test_activity_wakes_a_pause_in_progress():
    clock = FakeClock()
    pacer = IdlePacer(0.01, 0.5, 30.0, lambda _line: None, clock)  # idle, a pause of 100 s unless woken
    clock.now += 1.0
    threading.Timer(0.2, pacer.touch, args=("world change",)).start()
    t0 = time.monotonic()
    pacer.pace(10.0)
    assert time.monotonic() - t0 < 50.0 and not pacer.idle


def test_a_status_list_counts_accepted_executing_and_canceling_goals_as_active():
    def status_list(*states: int) -> GoalStatusArray:
        return GoalStatusArray(status_list=[GoalStatus(status=s) for s in states])

    assert not any_goal_active(status_list())
    assert not any_goal_active(status_list(GoalStatus.STATUS_SUCCEEDED, GoalStatus.STATUS_ABORTED))
    for state in (GoalStatus.STATUS_ACCEPTED, GoalStatus.STATUS_EXECUTING, GoalStatus.STATUS_CANCELING):
        assert any_goal_active(status_list(GoalStatus.STATUS_SUCCEEDED, state))


# ------------------------------------------------------------------ over real DDS
LABELS = ["sim_bridge", "left_arm_executor", "right_arm_executor"]
IDLE_RATE, IDLE_AFTER, CONTROL_DT = 20.0, 0.5, 0.002
PARAMS = {"sim_bridge": {"idle_rate": IDLE_RATE, "idle_after": IDLE_AFTER, "command_timeout": 3.0}}
JOINTS = ("s0", "s1", "e0", "e1", "w0", "w1", "w2")


def _log(system) -> str:
    return open(system.nodes["sim_bridge"].log_path, errors="replace").read()


def _send_trajectory(client, arm: str, seconds: int) -> tuple[int, object]:
    """Move ``arm``'s elbow by 0.1 rad in ``seconds`` (FollowJointTrajectory); the goal's status and result."""
    from control_msgs.action import FollowJointTrajectory
    from control_msgs.msg import JointTolerance
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectoryPoint

    states: list[JointState] = []
    sub = client.subscribe(JointState, "/joint_states", states.append)
    wait_for(lambda: states, 60, "a joint state")
    client.node.destroy_subscription(sub)
    current = dict(zip(states[0].name, states[0].position))
    names = [f"{arm}_{j}" for j in JOINTS]
    goal = FollowJointTrajectory.Goal()
    goal.trajectory.joint_names = names
    positions = [current[n] + (0.1 if n.endswith("_e1") else 0.0) for n in names]
    point = JointTrajectoryPoint(positions=positions, velocities=[0.0] * len(names))
    point.time_from_start.sec = seconds
    goal.trajectory.points = [point]
    goal.goal_tolerance = [JointTolerance(name=n, position=0.01) for n in names]
    return client.send_goal(FollowJointTrajectory, f"/{arm}_arm_controller/follow_joint_trajectory", goal, 120.0)


@pytest.mark.timeout(400)
def test_idle_the_sim_time_is_bounded_a_goal_wakes_it_and_a_reset_holds_full_speed_until_a_goal(tmp_path):
    from control_msgs.action import FollowJointTrajectory

    from symlearn_msgs.srv import ResetSim

    with node_system(tmp_path, LABELS, PARAMS, wait_services=("/sim_bridge/reset",)) as (system, client):
        for arm in ("left", "right"):
            wait_for(lambda a=arm: client.node.count_publishers(f"/{a}_effort_controller/commands"), 60, arm)
        wait_for(lambda: "idle: pacing the lockstep at 20 steps/s" in _log(system), 120, "the idle switch")
        t0, w0 = client.sim_time(), time.monotonic()
        time.sleep(5.0)
        t1, w1 = client.sim_time(), time.monotonic()
        bound = IDLE_RATE * CONTROL_DT * ((w1 - w0) + 1.0) + 0.01  # + one second's worth, + /clock's 5 steps
        assert t1 - t0 <= bound, (t1 - t0, bound)
        assert "active: full speed" not in _log(system)

        status, result = _send_trajectory(client, "left", 1)
        assert status == GoalStatus.STATUS_SUCCEEDED, result.error_string
        assert result.error_code == FollowJointTrajectory.Result.SUCCESSFUL, result.error_string
        log = _log(system)
        assert "active: full speed (left joint trajectory)" in log, log[-3000:]
        wait_for(lambda: _log(system).count("idle: pacing") == 2, 120, "idle again after the goal")

        reset = client.call(ResetSim, "/sim_bridge/reset", ResetSim.Request(), 60)
        assert reset.success, reset.message
        wait_for(
            lambda: "active: full speed (reset, until an arm goal;" in _log(system), 60, "the reset to wake the sim"
        )
        t0 = client.sim_time()
        wait_for(lambda: client.sim_time() > t0 + 3.0, 120, "3 s of sim time after the reset")
        assert _log(system).count("idle: pacing") == 2  # 3 s of sim time >> idle_after: held for a goal
        status, result = _send_trajectory(client, "right", 1)
        assert status == GoalStatus.STATUS_SUCCEEDED, result.error_string
        wait_for(lambda: _log(system).count("idle: pacing") == 3, 120, "idle after the goal that followed the reset")
        assert system.dead() == []


@pytest.mark.timeout(400)
def test_an_executor_that_dies_with_a_goal_active_does_not_keep_the_sim_at_full_speed(tmp_path):
    with node_system(tmp_path, LABELS, PARAMS, wait_services=("/sim_bridge/reset",)) as (system, client):
        for arm in ("left", "right"):
            wait_for(lambda a=arm: client.node.count_publishers(f"/{a}_effort_controller/commands"), 60, arm)
        wait_for(lambda: "idle: pacing" in _log(system), 120, "the idle switch")

        def send() -> None:
            try:
                _send_trajectory(client, "left", 60)
            except Exception:  # its executor is killed: the goal never ends
                pass

        threading.Thread(target=send, daemon=True).start()
        wait_for(lambda: "active: full speed (left joint trajectory)" in _log(system), 120, "the goal to wake the sim")
        system.kill("left_arm_executor")
        wait_for(lambda: _log(system).count("idle: pacing") == 2, 120, "idle again without the dead executor's goal")

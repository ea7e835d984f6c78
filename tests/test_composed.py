"""Composed mode (``symlearn up --composed``): each robot's sim bridge and arm executors as nodes of one process.

1. ROS-free: the launcher runs one composed process per robot in place of its three node processes, under one
   process label; its nodes keep their names, namespaces, parameters and remapping rules; a selection by a
   member's name selects it; the process's command line gives the robot, never a ``__ns`` remapping.
2. Over DDS: a short learning run with the composed robot gives the rewards of separate processes, float for
   float, with one robot and with two; outside subscribers get the joint states and the effort commands.
3. Over DDS: ``symlearn up --composed`` restarts the composed process after a SIGKILL mid-rollout, and the
   learning run completes.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from nodesys import node_system
from reliability_helpers import READY, wait_for
from std_msgs.msg import Float64MultiArray
from test_robots import _learn, assert_same_rewards, late_rollouts
from test_supervision import kill_mid_rollout, learning_system

from symlearn_ros.launcher import (
    COMPOSED_LABEL,
    COMPOSED_NODES,
    NodeSystem,
    node_specs,
    select_nodes,
    session_params,
)
from symlearn_ros.nodes.composed_robot import member_namespaces
from symlearn_ros.robot_names import remap_rules

#: The ready line of each process of ``symlearn up --composed``: the sim bridge is the composed process's last node.
COMPOSED_READY = {
    COMPOSED_LABEL: READY["sim_bridge"],
    **{label: line for label, line in READY.items() if label not in COMPOSED_NODES},
}


# ================================================== 1. the launcher, no ROS
def test_one_robots_control_loop_is_one_process_whose_nodes_keep_their_names(tmp_path):
    system = NodeSystem(None, tmp_path, {"*": {"data_dir": "d"}, "sim_bridge": {"seed": 4}}, composed=True)
    separate = [spec.label for spec in node_specs(1)]
    assert list(system.nodes) == [COMPOSED_LABEL] + [label for label in separate if label not in COMPOSED_NODES]
    (composed,) = [spec for spec in system.specs if spec.label == COMPOSED_LABEL]
    assert [m.fqn for m in composed.members] == ["/sim_bridge", "/left/arm_executor", "/right/arm_executor"]
    command = system.nodes[COMPOSED_LABEL].command
    assert command[1:3] == ["-m", "symlearn_ros.nodes.composed_robot"] and "__ns:=" not in " ".join(command)
    params = session_params(system.specs, system.params)
    assert params["/sim_bridge"]["ros__parameters"] == {"data_dir": "d", "seed": 4}
    assert params["/left/arm_executor"]["ros__parameters"] == {"data_dir": "d"}
    assert [s.label for s in select_nodes(system.specs, ["left_arm_executor"])] == [COMPOSED_LABEL]
    assert COMPOSED_LABEL not in [s.label for s in select_nodes(system.specs, ["shared"])]
    assert member_namespaces("") == ["", "left", "right"]


def test_each_of_two_robots_has_a_composed_process_with_its_namespace_and_remapping(tmp_path):
    system = NodeSystem(None, tmp_path, robots=2, composed=True)
    for robot in ("robot0", "robot1"):
        label = f"{robot}_{COMPOSED_LABEL}"
        command = system.nodes[label].command
        assert command[3:6] == ["--robot", robot, "--ros-args"], command
        assert all(f"-r {rule}" in " ".join(command) for rule in remap_rules(robot))
        (spec,) = [s for s in system.specs if s.label == label]
        assert [m.fqn for m in spec.members] == [f"/{robot}/sim_bridge", f"/{robot}/left/arm_executor"] + [
            f"/{robot}/right/arm_executor"
        ]
        assert member_namespaces(robot) == [robot, f"{robot}/left", f"{robot}/right"]
    assert not any(s.kind in COMPOSED_NODES for s in system.specs)
    assert [s.label for s in select_nodes(system.specs, ["robot1"])][0] == f"robot1_{COMPOSED_LABEL}"


# ================================================== 2. the same rewards over DDS
@pytest.mark.timeout(1200)
def test_the_composed_robot_gives_the_rewards_of_separate_processes_float_for_float(tmp_path):
    separate, separate_mean, separate_logs, _, _ = _learn(tmp_path / "separate", 1)
    composed, composed_mean, logs, _, dead = _learn(tmp_path / "composed", 1, composed=True)
    two, two_mean, two_logs, unshared, two_dead = _learn(tmp_path / "two", 2, composed=True)
    assert dead == two_dead == [] and np.all(np.isfinite(np.array(separate)))
    assert_same_rewards(composed, separate, composed_mean, separate_mean, late_rollouts(logs, separate_logs))
    assert_same_rewards(two, separate, two_mean, separate_mean, late_rollouts(two_logs, separate_logs))
    log = (logs / f"{COMPOSED_LABEL}.log").read_text()
    assert "simulating both arms" in log and "left arm executor ready" in log and "holding the last one" not in log
    assert unshared == [], f"robot-side topics outside the robots' namespaces: {unshared}"
    for robot in ("robot0", "robot1"):  # each composed robot ran rollouts
        assert "rollout" in (two_logs / f"{robot}_{COMPOSED_LABEL}.log").read_text(), robot


# ================================================== 3. supervision of the composed process
@pytest.fixture
def composed_up(tmp_path):
    with learning_system(tmp_path, "--composed", ready=COMPOSED_READY) as session:
        yield session


@pytest.mark.timeout(900)
def test_a_learning_run_completes_when_the_composed_robot_is_killed_mid_rollout(composed_up, tmp_path):
    from sensor_msgs.msg import JointState

    up, client = composed_up
    assert "composed (sim bridge and arm executors in one process per robot)" in up.output()
    seen: dict[str, int] = {"joint_states": 0, "effort": 0}
    client.subscribe(JointState, "/joint_states", lambda _m: seen.update(joint_states=seen["joint_states"] + 1))
    client.subscribe(
        Float64MultiArray, "/left_effort_controller/commands", lambda _m: seen.update(effort=seen["effort"] + 1)
    )

    def published() -> None:
        wait_for(lambda: seen["joint_states"] > 0 and seen["effort"] > 0, 60, "joint states and effort commands")

    run_id, pid = kill_mid_rollout(up, client, 21, tmp_path / "learn.out", COMPOSED_LABEL, published)
    state = json.loads((up.data / "runs" / run_id / "state.json").read_text())
    assert state["status"] == "completed" and [h["update_index"] for h in state["history"]] == [0, 1]
    assert f"{COMPOSED_LABEL} exited (killed by SIGKILL); restarting it" in up.output()
    wait_for(lambda: up.pids()[COMPOSED_LABEL] != pid, 30, "the new pid in the session file")
    assert Path(up.logs / f"{COMPOSED_LABEL}.log").read_text().count("simulating both arms") == 2


# ================================================== 4. the joint states outside subscribers get
def _stamps_while(client, action) -> list[float]:
    """The stamps [s, sim] of the /joint_states messages that arrive while ``action()`` runs."""
    from sensor_msgs.msg import JointState

    from symlearn_ros.nodes.common import CONTROL_QOS

    stamps: list[float] = []
    sub = client.subscribe(
        JointState,
        "/joint_states",
        lambda m: stamps.append(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec),
        CONTROL_QOS,
    )
    try:
        action()
    finally:
        client.node.destroy_subscription(sub)
    return stamps


def _spacings_in_steps(stamps: list[float], step: float = 1.0 / 500.0) -> set[int]:
    """The spacings of consecutive stamps, in control steps (each a whole number of them)."""
    steps = np.diff(stamps) / step
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
    return set(np.round(steps).astype(int).tolist())


@pytest.mark.timeout(300)
def test_outside_subscribers_get_the_joint_states_at_100_hz_and_every_step_of_a_demonstration(tmp_path):
    """In-process the executors take every state; /joint_states goes out at ``joint_state_rate`` (100 Hz: every
    5th step at 500 Hz), as ros2_control's joint_state_broadcaster does, and every step while a demonstration
    plays (the recorder's input)."""
    import time

    from symlearn_msgs.action import Demonstrate
    from symlearn_msgs.srv import ResetSim

    with node_system(tmp_path, [COMPOSED_LABEL], wait_services=("/sim_bridge/reset",), composed=True) as (
        system,
        client,
    ):
        request = ResetSim.Request(task="path_plane", seed=0, demo_index=0, demo_count=2)
        assert client.call(ResetSim, "/sim_bridge/reset", request).success
        before = _stamps_while(client, lambda: time.sleep(3.0))
        goal = Demonstrate.Goal(task="path_plane", seed=0, index=0, count=2)
        results = []
        during = _stamps_while(
            client, lambda: results.append(client.send_goal(Demonstrate, "/sim_bridge/demonstrate", goal, 120)[1])
        )
        log = (system.log_dir / f"{COMPOSED_LABEL}.log").read_text()
    spacings = _spacings_in_steps(before)  # a slow subscriber can miss some: multiples of 5 steps, 5 among them
    assert len(before) >= 3 and 5 in spacings and all(k % 5 == 0 for k in spacings), (spacings, before)
    assert results[0].success, results[0].message
    assert 1 in _spacings_in_steps(during), "no two joint states one control step apart in a demonstration"
    assert "/joint_states every 5 steps (in-process hand-off), every step in a demonstration" in log


@pytest.mark.timeout(300)
def test_a_goal_that_comes_after_the_instant_it_was_timed_from_is_logged_as_not_repeatable(tmp_path):
    """A goal timed from a reset (its approach to begin at a sim time) planned once that time has passed starts from
    the arm's state of the moment, not from its hold point: the executor says so (a run with this seed then need not
    repeat); one still to come is planned from the hold point without a word."""
    from symlearn_msgs.action import ExecuteRollout
    from symlearn_msgs.srv import ResetSim
    from symlearn_ros.nodes.rollout_backend import goal_message
    from symlearn_ros.rollout_orchestration import ArmGoal

    with node_system(tmp_path, [COMPOSED_LABEL], wait_services=("/sim_bridge/reset",), composed=True) as (
        system,
        client,
    ):
        reset = client.call(ResetSim, "/sim_bridge/reset", ResetSim.Request(task="path_plane"))
        assert reset.success
        t_reset = reset.stamp.sec + 1e-9 * reset.stamp.nanosec
        wait_for(lambda: client.sim_time() > t_reset + 0.5, 60, "half a sim second after the reset")
        points = np.array([[0.65, 0.25, 0.25], [0.66, 0.25, 0.25]])
        for rollout_id, motion_start in (("late-i0000-r000", t_reset + 0.2), ("on-time-i0000-r001", None)):
            start = client.sim_time() + 3.0
            goal = ArmGoal(rollout_id, "left", start, 0.1, points, np.array([0.0, 1.0, 0.0, 0.0]), False)
            goal = dataclasses.replace(goal, motion_start=motion_start or start - 1.0)
            client.send_goal(ExecuteRollout, "/left/arm_executor/execute_rollout", goal_message(goal), 120)
            done = client.sim_time()
            wait_for(lambda: client.sim_time() > done + 2.0, 60, "the arm to come to rest and hold")
        log = (system.log_dir / f"{COMPOSED_LABEL}.log").read_text()
    assert late_rollouts(system.log_dir) == {"i0000-r000"}, log
    assert "rollout 'late-i0000-r000' arrived after its approach was to begin" in log


@pytest.mark.timeout(300)
def test_the_composed_lockstep_waits_at_a_goals_motion_start_until_the_goal_is_planned(tmp_path):
    """In-process the sim bridge's loop holds at the first state past a rollout goal's motion start until that goal
    is planned (:class:`~symlearn_ros.nodes.arm_executor.PlanGate`). The goal is sent while the lockstep is idle
    (10 steps/s: its start 0.3 s of sim time ahead is 15 s of wall time away), so it is accepted before its start;
    its arrival turns the lockstep to full speed, which reaches the start within tens of ms, long before the IK of
    its 1000 points is done (0.2-0.6 s of wall time). Planned from the hold point all the same: no warning."""
    from symlearn_msgs.action import ExecuteRollout
    from symlearn_msgs.srv import ResetSim
    from symlearn_ros.nodes.rollout_backend import goal_message
    from symlearn_ros.rollout_orchestration import ArmGoal

    def send(goal: ArmGoal):
        message = goal_message(goal)
        return client.send_goal(ExecuteRollout, "/left/arm_executor/execute_rollout", message, 120)[1].result

    orientation = np.array([0.0, 1.0, 0.0, 0.0])
    with node_system(tmp_path, [COMPOSED_LABEL], wait_services=("/sim_bridge/reset",), composed=True) as (
        system,
        client,
    ):
        log_path = system.log_dir / f"{COMPOSED_LABEL}.log"
        assert client.call(ResetSim, "/sim_bridge/reset", ResetSim.Request(task="path_plane")).success
        points = np.array([[0.65, 0.25, 0.25], [0.66, 0.25, 0.25]])
        warm_up = send(ArmGoal("warm-up", "left", client.sim_time() + 3.0, 0.1, points, orientation, False))
        assert warm_up.success, warm_up.message
        idle_lines = log_path.read_text().count("idle: pacing the lockstep")
        wait_for(lambda: log_path.read_text().count("idle: pacing the lockstep") > idle_lines, 60, "an idle lockstep")
        now = client.sim_time()
        points = np.linspace([0.66, 0.25, 0.25], [0.65, 0.25, 0.25], 1000)
        goal = ArmGoal("gated-i0000-r000", "left", now + 2.0, 0.001, points, orientation, False)
        result = send(dataclasses.replace(goal, motion_start=now + 0.3))
        log = log_path.read_text()
    assert result.success, (result.message, log)
    assert late_rollouts(system.log_dir) == set(), log

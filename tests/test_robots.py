"""Several robot instances for one learner.

1. ROS-free: the dispatcher spreads an update's rollouts over the robots (each score at its rollout's index,
   a failing robot's rollout retried on it and then recorded failed, a stop request stops all); the
   launcher's nodes for two robots (namespaces, remapping, parameters) and for one (today's commands).
2. Over DDS: a short learning run on two robots gives the rewards of the same run on one, float for float,
   and both robots ran rollouts; no robot-side topic of two robots is left un-namespaced.
3. ``symlearn up --robots 2`` starts every node and stops them all.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import re
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
import yaml
from nodesys import SymlearnUp, node_running, node_system
from reliability_helpers import READY, wait_for, write_teacher_demos
from test_rollout_orchestration import SETTINGS, FakeRobot, fail, request, rollouts

from symlearn_ros.launcher import NODES, ROBOT_NODES, NodeSystem, node_specs, params_file, session_params
from symlearn_ros.robot_names import (
    ARMS,
    ROBOT_ACTIONS,
    ROBOT_TOPICS,
    remap_rules,
    robot_name,
    robot_namespaces,
    robot_side_names,
)
from symlearn_ros.rollout_dispatch import RolloutDispatcher
from symlearn_ros.rollout_orchestration import Failure, RolloutRequest, Score
from symlearn_ros.ros_domain import pick_domain_id

LOG = logging.getLogger("test_robots")


# ================================================== 1. dispatcher, no ROS
class Scorer:
    """One robot that scores a rollout ``-index`` (its id's number); ``gate`` is waited on before each."""

    def __init__(self, gate: threading.Barrier | None = None, result=None) -> None:
        self.gate, self.result, self.ran = gate, result, []

    def score(self, req: RolloutRequest) -> Score | None:
        self.ran.append(req.rollout_id)
        if self.gate is not None:
            self.gate.wait(timeout=60)  # both robots are in a rollout at once (the guard only ends a deadlock)
        if self.result is not None:
            return self.result(req)
        return Score(-float(req.rollout_id.rsplit("r", 1)[1]), {}, {})


def requests(n: int) -> list[RolloutRequest]:
    return [request(f"run-i0000-r{k:03d}") for k in range(n)]


def test_an_updates_rollouts_run_on_both_robots_at_once_each_score_at_its_index():
    gate = threading.Barrier(2)
    robots = [Scorer(gate), Scorer(gate)]
    dispatcher = RolloutDispatcher(robots, threading.Event(), LOG)
    try:
        scores = dispatcher.score_all(requests(6))
    finally:
        dispatcher.close()
    assert [s.reward for s in scores] == [0.0, -1.0, -2.0, -3.0, -4.0, -5.0]
    assert len(robots[0].ran) == len(robots[1].ran) == 3  # the barrier: each took one while the other ran one
    assert sorted(robots[0].ran + robots[1].ran) == [r.rollout_id for r in requests(6)]


def test_the_robots_threads_are_long_lived_daemons():
    """One thread per robot for every update (a thread per update fragments the heap), daemons (a learner that
    ends does not wait for a rollout in progress)."""
    seen = []
    gate = threading.Barrier(2)
    robots = [Scorer(gate, lambda req: seen.append(threading.current_thread()) or Score(0.0, {}, {})) for _ in "ab"]
    dispatcher = RolloutDispatcher(robots, threading.Event(), LOG)
    try:
        for _ in range(3):
            dispatcher.score_all(requests(2))
    finally:
        dispatcher.close()
    assert len(seen) == 6 and len(set(seen)) == 2 and all(t.daemon for t in seen)


def test_one_robot_scores_in_the_callers_thread_in_order():
    thread = []
    robot = Scorer(result=lambda req: thread.append(threading.current_thread()) or Score(1.0, {}, {}))
    scores = RolloutDispatcher([robot], threading.Event(), LOG).score_all(requests(3))
    assert [s.reward for s in scores] == [1.0] * 3 and thread == [threading.current_thread()] * 3
    assert robot.ran == [r.rollout_id for r in requests(3)]


def test_a_failing_robots_rollout_is_tried_again_on_it_and_then_recorded_failed():
    """Robot 1 fails its first rollout twice (transient): tried twice there, then None at its index."""
    fakes = [FakeRobot(), FakeRobot(arms=[{"left": fail(Failure.TRANSIENT), "right": "ok"}] * 2)]
    gate = threading.Barrier(2)

    class Gated:  # both robots take their first rollout before either goes on
        def __init__(self, inner) -> None:
            self.inner, self.first = inner, True

        def score(self, req):
            if self.first:
                self.first = False
                gate.wait(timeout=60)
            return self.inner.score(req)

    dispatcher = RolloutDispatcher([Gated(rollouts(f)) for f in fakes], threading.Event(), LOG)
    try:
        scores = dispatcher.score_all(requests(4))
    finally:
        dispatcher.close()
        for f in fakes:
            f.close()
    failed_id = fakes[1].goals[0].rollout_id
    assert [g.rollout_id for g in fakes[1].goals[:4]] == [failed_id] * 4  # 2 attempts x 2 arms on robot 1
    k = int(failed_id.rsplit("r", 1)[1])
    assert scores[k] is None and all(s is not None for i, s in enumerate(scores) if i != k)
    assert fakes[0].evaluated + fakes[1].evaluated == 3


def test_a_stop_request_stops_every_robot_after_its_current_rollout():
    stop = threading.Event()
    gate = threading.Barrier(2)

    def stop_then_score(req):
        stop.set()
        return Score(0.0, {}, {})

    robots = [Scorer(gate, stop_then_score), Scorer(gate, stop_then_score)]
    dispatcher = RolloutDispatcher(robots, stop, LOG)
    try:
        scores = dispatcher.score_all(requests(6))
    finally:
        dispatcher.close()
    assert len(robots[0].ran) == len(robots[1].ran) == 1
    assert sum(s is not None for s in scores) == 2 and scores[2:] == [None] * 4


def test_a_scorer_that_raises_raises_from_the_dispatcher():
    def boom(_req):
        raise KeyError("bug")

    dispatcher = RolloutDispatcher([Scorer(result=boom), Scorer(result=boom)], threading.Event(), LOG)
    try:
        with pytest.raises(KeyError):
            dispatcher.score_all(requests(4))
    finally:
        dispatcher.close()


def test_the_rollouts_of_a_run_loop_reset_the_arms_when_asked():
    fake = FakeRobot()
    try:
        assert rollouts(fake, SETTINGS).score(request()) is not None and fake.resets == []
        reset_arms = dataclasses.replace(request(), reset_arms=True)
        assert rollouts(fake, SETTINGS).score(reset_arms) is not None and fake.resets == [("path_plane", 3)]
        goal = fake.goals[-1]  # timed from the reset, with the ordinary approach time
        assert goal.start_time == pytest.approx(fake.reset_times[-1] + SETTINGS.approach_time)
    finally:
        fake.close()


# ================================================== 1. launcher, no ROS
def test_one_robot_is_todays_node_system_exactly(tmp_path):
    assert node_specs(1) == NODES and robot_namespaces(1) == [""] and remap_rules("") == []
    system = NodeSystem(None, tmp_path, {"*": {"data_dir": "d"}})
    files = ["--params-file", str(params_file()), "--params-file", str(tmp_path / "params.yaml")]
    expected = {
        spec.label: [sys.executable, "-m", spec.module, "--ros-args"]
        + (["-r", f"__ns:=/{spec.namespace}"] if spec.namespace else [])
        + files
        for spec in NODES
    }
    assert {label: node.command for label, node in system.nodes.items()} == expected
    assert "learner" not in system.params and robot_name("", "/clock") == "/clock"


def test_two_robots_have_their_nodes_under_their_namespaces_with_remapped_names(tmp_path):
    from symlearn_ros.robot import model

    assert ARMS == model.ARMS
    system = NodeSystem(None, tmp_path, {"*": {"data_dir": "d"}, "sim_bridge": {"seed": 4}}, robots=2)
    per_robot = ["sim_bridge", "robot_state_publisher", "left_arm_executor", "right_arm_executor", "reward_evaluator"]
    assert list(system.nodes) == [f"robot{k}_{label}" for k in (0, 1) for label in per_robot] + [
        "demo_recorder",
        "learner",
    ]
    fqns = {spec.label: spec.fqn for spec in system.specs}
    assert fqns["robot1_sim_bridge"] == "/robot1/sim_bridge" and fqns["robot1_left_arm_executor"] == (
        "/robot1/left/arm_executor"
    )
    assert fqns["learner"] == "/learner" and fqns["demo_recorder"] == "/demo_recorder"
    command = system.nodes["robot1_right_arm_executor"].command
    rules = [command[i + 1] for i, arg in enumerate(command) if arg == "-r"]
    assert rules[0] == "__ns:=/robot1/right" and set(rules[1:]) == {f"{n}:=/robot1{n}" for n in robot_side_names()}
    assert {"/joint_states:=/robot1/joint_states", "/clock:=/robot1/clock", "/tf:=/robot1/tf"} <= set(rules)
    fjt = "/left_arm_controller/follow_joint_trajectory/_action/send_goal"
    assert f"{fjt}:=/robot1{fjt}" in rules and set(ROBOT_TOPICS) < set(robot_side_names())
    for shared in ("demo_recorder", "learner"):  # robot0's names, no namespace
        command = system.nodes[shared].command
        assert "/joint_states:=/robot0/joint_states" in command and not any("__ns" in a for a in command)
    assert system.params["learner"] == {"robots": ["robot0", "robot1"], "reset_every_rollout": True}
    params = session_params(system.specs, system.params, yaml.safe_load(params_file().read_text()))
    left = params["/robot1/left/arm_executor"]["ros__parameters"]
    assert left["arm"] == "left" and left["data_dir"] == "d" and "ik_tolerance" in left
    assert (
        params["/robot0/sim_bridge"]["ros__parameters"]["seed"]
        == params["/robot1/sim_bridge"]["ros__parameters"]["seed"]
        == 4
    )
    assert params["/learner"]["ros__parameters"]["robots"] == ["robot0", "robot1"]
    assert [s.label for s in NodeSystem(None, tmp_path, robots=2, labels=["sim_bridge"]).specs] == [
        "robot0_sim_bridge",
        "robot1_sim_bridge",
    ]


def test_each_bridge_watches_its_own_robots_arm_actions():
    """The bridge's idle pacing watches relative names: in /robot1 they are robot1's executors' actions (their
    namespace's ``~/execute_rollout``, the remapped FollowJointTrajectory)."""
    from symlearn_ros.nodes.idle import ARM_ACTIONS

    served = {f"/robot1/{arm}/arm_executor/execute_rollout" for arm in ARMS}
    served |= {robot_name("robot1", action) for action in ROBOT_ACTIONS}
    assert {f"/robot1/{name}" for _, name in ARM_ACTIONS} == served
    assert {f"/{name}" for _, name in ARM_ACTIONS} == {f"/{arm}/arm_executor/execute_rollout" for arm in ARMS} | set(
        ROBOT_ACTIONS
    )


def test_up_and_main_take_a_number_of_robots_of_at_least_one(capsys):
    from symlearn_ros.cli import build_parser

    parser = build_parser()
    assert parser.parse_args(["up"]).robots == 1 and parser.parse_args(["up", "--robots", "2"]).robots == 2
    assert parser.parse_args(["main", "--quick", "--robots", "3"]).robots == 3
    with pytest.raises(SystemExit):
        parser.parse_args(["up", "--robots", "0"])
    assert "at least 1 robot" in capsys.readouterr().err


# ================================================== 2. over DDS
#: Topics of two robots that are no robot's (the shared nodes', ROS's own).
SHARED_TOPIC = re.compile(r"^/(learner|demo_recorder|rosout|parameter_events)(/|$)")


def _learn(
    tmp_path: Path, robots: int, composed: bool = False
) -> tuple[list[list[float]], float | None, Path, list[str]]:
    """RSL on path_plane, 1 update x 2 rollouts, every rollout from a reset, on ``robots`` robots (``composed``:
    each robot's sim bridge and executors in one process): (rewards per iteration, final mean policy's reward,
    log folder, topics that no robot's namespace holds)."""
    from symlearn_msgs.msg import LearningProgress
    from symlearn_msgs.srv import LearningStatus, StartLearning
    from symlearn_ros.client import run_learning

    write_teacher_demos(tmp_path / "data", "path_plane", 4)
    robot = robot_namespaces(robots)[-1]
    services = ("/learner/start_learning", "/demo_recorder/list", robot_name(robot, "/reward_evaluator/evaluate"))
    params = {"learner": {"reset_every_rollout": True}}
    with node_system(tmp_path, params=params, wait_services=services, robots=robots, composed=composed) as (
        system,
        client,
    ):
        request = StartLearning.Request(
            strategy="RSL", task="path_plane", surface="plane", n_updates=1, n_rollouts=2, seed=5
        )
        final, response = run_learning(client, request, timeout=600, log=lambda _m: None, rollouts=False)
        assert final.state == LearningProgress.STATE_COMPLETED, final.message
        status = client.call(LearningStatus, "/learner/status", LearningStatus.Request(run_id=response.run_id))
        unshared = sorted(
            name
            for name, _types in client.node.get_topic_names_and_types()
            if not SHARED_TOPIC.match(name) and not any(name.startswith(f"/{r}/") for r in robot_namespaces(robots))
        )
        assert system.dead() == []
    state = json.loads((Path(status.run_dir) / "state.json").read_text())
    final_mean = state["final_mean"]
    return [h["rewards"] for h in state["history"]], final_mean.get("reward"), tmp_path / "logs", unshared


@pytest.mark.timeout(900)
def test_two_robots_give_the_rewards_of_one_float_for_float(tmp_path):
    two, two_mean, logs, unshared = _learn(tmp_path / "two", 2)
    one, one_mean, _, _ = _learn(tmp_path / "one", 1)
    assert np.all(np.isfinite(np.array(two)))
    assert two == one and two_mean == one_mean, (two, one, two_mean, one_mean)
    for robot in ("robot0", "robot1"):  # each robot's evaluator scored some of the rollouts
        assert "-i0000-r" in (logs / f"{robot}_reward_evaluator.log").read_text(), robot
    assert unshared == [], f"robot-side topics outside the robots' namespaces: {unshared}"


# ================================================== 3. symlearn up --robots 2
@pytest.mark.timeout(300)
def test_symlearn_up_with_two_robots_starts_and_stops_every_node(tmp_path):
    up = SymlearnUp(tmp_path, pick_domain_id(), "--robots", "2")
    try:
        expected = {f"robot{k}_{label}": line for k in (0, 1) for label, line in READY.items() if label in ROBOT_NODES}
        expected |= {label: line for label, line in READY.items() if label not in ROBOT_NODES}

        def ready() -> bool:
            assert up.process.poll() is None, up.output()
            logs = {label: tmp_path / "logs" / f"{label}.log" for label in expected}
            return set(up.pids()) == set(expected) and all(
                p.is_file() and expected[label] in p.read_text(errors="replace") for label, p in logs.items()
            )

        wait_for(ready, 240, "every node of two robots to be ready", 0.5)
        pids = up.pids()
        assert re.search(r"12 nodes up on ROS_DOMAIN_ID=\d+ \(localhost only\); 2 robots;", up.output()), up.output()
        assert json.loads((tmp_path / "data" / "session.json").read_text())["robots"] == ["robot0", "robot1"]
    finally:
        up.close()
    assert up.process.returncode == 0, up.output()
    assert [label for label, pid in pids.items() if node_running(pid)] == []

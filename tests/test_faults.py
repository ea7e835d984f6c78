"""Faults: node processes killed (by their own pid) or frozen mid-run; the run survives.

One node system for the module (all six nodes, short time-outs through their
parameters, teacher demonstrations written to the data directory):

1. both arm executors SIGKILLed while an arm moves: the sim bridge's watchdog
   brings the arms to rest where they are (gravity compensation + damping)
   instead of letting them fall or run on the last torque; restarted, the
   executors take over again;
2. the demo recorder SIGKILLed during a recording: the saved demonstrations
   stay intact and usable, the partial one is reported and never used, and
   the restarted recorder records under a new name;
3. one learning run through three faults: the left executor SIGKILLed
   mid-rollout (restarted at once), the reward evaluator frozen (SIGSTOP)
   while scoring, and the learner itself SIGKILLed mid-iteration and restarted
   with the run id. The run completes with every update exactly once, the
   updates done before the kill unchanged, the checkpoints and report present;
4. without ROS: a learning run SIGKILLed at random moments (in a subprocess)
   and resumed each time ends bit-for-bit where an uninterrupted run ends, and
   every state and checkpoint file on disk is always complete (atomic writes).
"""

from __future__ import annotations

import json
import os
import random
import re
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import Point
from nodesys import node_system
from reliability_helpers import ROS_NAMES, Feedback, node_gids, wait_discovered, wait_for, write_teacher_demos
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from sim_bridge.teacher import task_demos
from symlearn_msgs.action import ExecuteRollout
from symlearn_msgs.srv import ListDemos, StartLearning
from symlearn_ros.demos import DemoStore
from symlearn_ros.nodes.common import CONTROL_QOS, sec_to_time
from symlearn_ros.promp import ProMP
from symlearn_ros.robot.model import DualArmModel
from symlearn_ros.ros_client import RosError

pytestmark = pytest.mark.timeout(400)

ROOT = Path(__file__).resolve().parents[1]
MODEL = DualArmModel()
#: Domain of the tests that run a Learner in this process without a robot: not the module's node system's
#: (whose /clock and executors it would otherwise find). 215..232 are valid Fast DDS ids the conftest leaves free.
ALONE_DOMAIN = 215 + os.getpid() % 17
SERVICES = ("/learner/start_learning", "/demo_recorder/start", "/sim_bridge/reset", "/reward_evaluator/evaluate")
PARAMS = {
    # Failure detection in seconds instead of minutes; a rollout takes ~8.5 s of sim time.
    "learner": {"rollout_timeout": 90.0, "service_timeout": 4.0, "result_grace": 2.0, "retry_pause": 1.0},
    "left_arm_executor": {"state_timeout": 2.0},
    "right_arm_executor": {"state_timeout": 2.0},
    "sim_bridge": {"command_timeout": 0.3, "watchdog_timeout": 0.1},
}


@pytest.fixture(scope="module")
def system(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("faults")
    write_teacher_demos(tmp / "data", "path_plane", 4)
    with node_system(tmp, params=PARAMS, wait_services=SERVICES) as (nodes, client):
        client.sim_time()
        try:
            yield nodes, client, tmp / "data"
        finally:
            for node in nodes.nodes.values():  # never leave a frozen process behind
                if node.alive():
                    os.kill(node.pid, signal.SIGCONT)


def _restart(nodes, label: str, ready_line: str, client=None, attempts: int = 2) -> None:
    """Start ``label`` again and wait until its log says it is ready and the client has discovered it.

    Seen once in a clean-clone CI run: a restarted executor logged "ready" but was never discovered (DDS), and
    the rest of the module could not reach it. A restart that is not discovered in time is done once more,
    as an operator would; a second failure fails the test.
    """
    for attempt in range(1, attempts + 1):
        before = nodes.log_tail(label, 100000).count(ready_line)
        old = node_gids(client, *ROS_NAMES[label]) if client is not None else set()
        nodes.restart(label)
        wait_for(lambda: nodes.log_tail(label, 100000).count(ready_line) > before, 90, f"{label} to come back")
        if client is None:
            return
        try:
            wait_discovered(client, *ROS_NAMES[label], old)
            return
        except AssertionError:
            if attempt == attempts:
                raise
            nodes.kill(label)


def _call(client, srv, name, request, attempts: int = 4):
    """A service call that survives the window in which a restarted server is not yet discovered."""
    for i in range(attempts):
        try:
            return client.call(srv, name, request, timeout=15)
        except RosError:
            if i == attempts - 1:
                raise


class Joints:
    def __init__(self, client) -> None:
        self.last: JointState | None = None
        self._client = client
        self._sub = client.subscribe(JointState, "/joint_states", self._on, CONTROL_QOS)

    def _on(self, msg) -> None:
        if len(msg.position) == 14:
            self.last = msg

    def state(self):
        wait_for(lambda: self.last is not None, 30, "/joint_states")
        return np.asarray(self.last.position), np.asarray(self.last.velocity), np.asarray(self.last.effort)

    def close(self):
        self._client.node.destroy_subscription(self._sub)


# ============================================================== 1. watchdog
def test_watchdog_brings_the_arms_to_rest_when_the_executors_die_mid_motion(system):
    nodes, client, data = system
    joints = Joints(client)
    try:
        left, _ = task_demos("path_plane", 4, np.random.default_rng(0))
        path = ProMP(10, 0.02).fit(left).mean_trajectory(60)
        goal = ExecuteRollout.Goal()
        goal.rollout.rollout_id, goal.rollout.arm, goal.rollout.dt = "watchdog", "left", 0.05
        goal.rollout.positions = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in path]
        # Discovered first, so that the start time leaves room for the goal only, however loaded the machine.
        client.wait_for_action_server(ExecuteRollout, "/left/arm_executor/execute_rollout", 60.0)
        goal.rollout.start_time = sec_to_time(client.sim_time() + 4.0)
        # Start the rollout (do not wait for it) and kill both executors while the left arm moves.
        outcome: list[object] = []
        threading.Thread(
            target=lambda: outcome.append(
                _outcome(client.send_goal, ExecuteRollout, "/left/arm_executor/execute_rollout", goal, 60.0)
            ),
            daemon=True,
        ).start()

        def moving() -> bool:
            assert not outcome, f"the rollout ended before the left arm moved: {outcome[0]}"
            return np.max(np.abs(joints.state()[1][:7])) > 0.05

        wait_for(moving, 60, "the left arm to move")
        q_kill, dq_kill, _ = joints.state()
        nodes.kill("left_arm_executor")
        nodes.kill("right_arm_executor")
        t_kill = client.sim_time()
        wait_for(lambda: client.sim_time() > t_kill + 2.0, 120, "2 s of sim time without executors")
        q, dq, effort = joints.state()
        # At rest, near where the motion was stopped: neither falling nor running on the last torque.
        assert np.max(np.abs(dq)) < 0.01, f"arms still moving: {np.round(dq, 3)}"
        assert np.max(np.abs(q - q_kill)) < 0.1, (
            f"arms moved {np.max(np.abs(q - q_kill)):.3f} rad after the executors died"
        )
        limits = np.concatenate([MODEL.config(a).effort_limit for a in ("left", "right")])
        assert np.all(np.abs(effort) <= limits + 1e-9)
        t1 = client.sim_time()
        wait_for(lambda: client.sim_time() > t1 + 1.0, 60, "1 s more")
        assert np.max(np.abs(joints.state()[0] - q)) < 0.005, "the held arms drift"
        assert "holding the last one" in nodes.log_tail("sim_bridge", 200)
    finally:
        joints.close()
        for label in ("left_arm_executor", "right_arm_executor"):
            if not nodes.nodes[label].alive():
                _restart(nodes, label, "arm executor ready", client)
    # Restarted, the executors control the arms again: a rollout executes.
    goal.rollout.rollout_id = "after_restart"
    goal.rollout.start_time = sec_to_time(client.sim_time() + 2.0)
    status, result = client.send_goal(ExecuteRollout, "/left/arm_executor/execute_rollout", goal, timeout=120)
    assert result.result.success and result.result.rms_tracking_error < 0.01, result.result.message


def _outcome(fn, *args) -> object:
    """``fn(*args)``'s result, or the RosError it raised (the killed executors end the goal with one)."""
    try:
        return fn(*args)
    except RosError as err:
        return err


# ============================================================== 2. recorder
def test_recorder_killed_mid_recording_keeps_the_saved_demos_and_reports_the_partial_one(system):
    nodes, client, data = system
    store = DemoStore(data)
    saved = {info.name: (store.root / info.name / "demo.npz").read_bytes() for info in store.list("path_plane")}
    assert len(saved) == 4
    client.set_parameters("/demo_recorder", {"task": "path_plane"})
    start = _call(client, Trigger, "/demo_recorder/start", Trigger.Request())
    assert start.success, start.message
    partial = start.message.split()[-1]
    wait_for(
        lambda: store.partial_dir(partial).is_dir() and any((store.partial_dir(partial) / "bag").glob("*.mcap")),
        30,
        "the recording to start",
    )
    time.sleep(1.0)
    nodes.kill("demo_recorder")  # SIGKILL: no chance to close the bag or to clean up
    _restart(nodes, "demo_recorder", "recording demonstrations into", client)
    listed = _call(client, ListDemos, "/demo_recorder/list", ListDemos.Request(task="path_plane"))
    rows = dict(zip(listed.names, listed.tasks))
    assert rows.pop(partial) == "(partial)"
    assert rows == {name: "path_plane" for name in saved}
    for name, blob in saved.items():
        assert (store.root / name / "demo.npz").read_bytes() == blob
    demos = store.load_task("path_plane", 100)
    assert demos.names == sorted(saved)
    assert any(repr(partial) in p and "did not finish" in p for p in demos.problems)
    assert "will not be used" in nodes.log_tail("demo_recorder", 50)
    # The restarted recorder records under a new name; the partial one is left for the user to inspect.
    client.set_parameters("/demo_recorder", {"task": "path_plane"})  # a restarted node starts from its defaults
    again = _call(client, Trigger, "/demo_recorder/start", Trigger.Request())
    assert again.success and again.message.split()[-1] not in (partial, *saved)
    stop = _call(client, Trigger, "/demo_recorder/stop", Trigger.Request())
    if stop.success:  # keep the demo set of the learning test as it was
        from symlearn_msgs.srv import DeleteDemo

        assert _call(
            client, DeleteDemo, "/demo_recorder/delete", DeleteDemo.Request(name=again.message.split()[-1])
        ).success
    assert store.partial_dir(partial).is_dir()


# ========================================================= 3. learning run
def _state(run_dir: Path) -> dict:
    try:
        return json.loads((run_dir / "state.json").read_text())
    except (OSError, ValueError):
        return {}


def test_learning_survives_a_dead_executor_a_frozen_evaluator_and_a_killed_learner(system):
    nodes, client, data = system
    feedback = Feedback(client)
    request = StartLearning.Request(
        strategy="SL", task="path_plane", surface="plane", n_updates=2, n_rollouts=2, seed=5
    )
    response = _call(client, StartLearning, "/learner/start_learning", request)
    assert response.accepted, response.message
    run_dir = data / "runs" / response.run_id
    if any(p.name.endswith(".partial") for p in (data / "demos").iterdir()):  # the partial demo of test 2 is named
        assert "1 skipped" in response.message and "did not finish" in response.message, response.message
    evaluator = nodes.nodes["reward_evaluator"]

    # Fault A (in iteration 0): the left executor dies in the middle of a rollout; it is restarted at once.
    feedback.wait_mid_rollout(set())
    nodes.kill("left_arm_executor")
    _restart(nodes, "left_arm_executor", "arm executor ready", client)

    # Fault B (in iteration 1): the reward evaluator stops answering while a rollout executes; it is
    # resumed only after the learner gave up on it, so the retry succeeds.
    wait_for(lambda: _state(run_dir).get("next_index", 0) >= 1, 240, "iteration 0 to complete")
    feedback.wait_mid_rollout(set(feedback.progress))
    os.kill(evaluator.pid, signal.SIGSTOP)
    try:
        # The learner gives up on it either way: no answer to its call, or (when the call comes after DDS
        # dropped the stopped process from the graph, a lease later: a loaded machine's slow rollout) no service.
        wait_for(
            lambda: re.search(
                r"reward_evaluator/evaluate(: no answer| is not available)", nodes.log_tail("learner", 400)
            ),
            120,
            "the learner to time the evaluator out",
        )
    finally:
        os.kill(evaluator.pid, signal.SIGCONT)

    # Fault C: the learner is killed during the last iteration, then restarted and resumed.
    wait_for(lambda: _state(run_dir).get("next_index", 0) >= 2, 240, "two completed iterations")
    feedback.wait_mid_rollout(set(feedback.progress))
    nodes.kill("learner")
    before = _state(run_dir)
    assert before["status"] == "running" and [h["update_index"] for h in before["history"]] == [0, 1]
    _restart(nodes, "learner", "learner ready", client)
    assert "was interrupted" in nodes.log_tail("learner", 20)
    resumed = _call(
        client, StartLearning, "/learner/start_learning", StartLearning.Request(resume_run_id=response.run_id)
    )
    assert resumed.accepted and resumed.run_id == response.run_id and "resuming at iteration 2" in resumed.message, (
        resumed.message
    )

    wait_for(
        lambda: _state(run_dir).get("status") == "completed" and (run_dir / "report.md").is_file(),
        240,
        "the run to complete",
    )
    after = _state(run_dir)
    # Every update exactly once; the ones completed before the kill are untouched.
    assert [h["update_index"] for h in after["history"]] == [0, 1, 2]
    assert after["history"][:2] == before["history"]
    assert after["next_index"] == 3 and after["final_mean"]["success"]
    checkpoints = sorted(p.name for p in (run_dir / "checkpoints").iterdir())
    assert checkpoints == ["final_0002.npz", "update_0000.npz", "update_0001.npz", "update_0002.npz"]
    for h in after["history"]:  # failed rollouts (if a retry failed too) are listed and NaN, the others scored
        rewards = np.array(h["rewards"], dtype=float)
        assert h["failed"] == np.flatnonzero(~np.isfinite(rewards)).tolist() and np.isfinite(rewards).sum() >= 1
    log = nodes.log_tail("learner", 100000).splitlines()
    # Fault A: the rollout was timed out on sim time, then retried (the restarted executor ran it) or,
    # if the retry came before the executor was back, marked failed; either way the iteration counted.
    a = [line for line in log if "attempt 1 failed: left execute: no result" in line]
    assert len(a) == 1 and "-i0000-" in a[0], a
    rollout_a = a[0].split("rollout ")[1].split()[0]
    k = int(rollout_a.rsplit("-r", 1)[1])
    retry_failed = any(f"{rollout_a} attempt 2 failed" in line for line in log)
    assert (k in after["history"][0]["failed"]) == retry_failed
    # Fault B: timed out, retried once the evaluator answered again, scored.
    b = [line for line in log if "attempt 1 failed: /reward_evaluator/evaluate: no answer" in line]
    assert len(b) == 1 and "-i0001-" in b[0], b
    assert after["history"][1]["failed"] == []
    assert nodes.dead() == []


# ============================================== 4. atomic writes, crash + resume
WORKER = textwrap.dedent(
    """
    import sys
    import numpy as np
    from pathlib import Path
    from symlearn_ros.demos import TaskDemos
    from symlearn_ros.run import LearningRun, RunConfig
    from sim_bridge.teacher import task_demos

    run_dir = Path(sys.argv[1])
    if not (run_dir / "state.json").exists():
        left, right = task_demos("path_plane", 4, np.random.default_rng(7))
        quat = np.tile([0.0, 1.0, 0.0, 0.0], (4, 1))
        demos = TaskDemos(left, right, ["a", "b", "c", "d"], [], quat, quat)
        LearningRun.create(run_dir, RunConfig("SL", "path_plane", "plane", 30, 4, 2, 0.0, 3), demos, "crash")
    run = LearningRun.resume(run_dir)
    print("resumed", run.next_index, flush=True)
    from symlearn_ros.learning import Strategy

    # The same in every process:
    target = Strategy.load(run_dir / "checkpoints" / "update_0000.npz").mean_params()[0] + 0.01
    while not run.finished:
        proposal = run.propose()
        rewards = -np.sum((proposal.params - target) ** 2, axis=1)
        if run.next_index % 4 == 1:
            rewards[1] = np.nan  # a failed rollout now and then
        run.complete(proposal, rewards)
        print("update", run.next_index, flush=True)
    print("done", flush=True)
    """
)


def _check_consistent(run_dir: Path) -> int:
    from symlearn_ros.learning import Strategy
    from symlearn_ros.run import LearningRun

    state = json.loads((run_dir / "state.json").read_text())  # always a complete file
    assert [h["update_index"] for h in state["history"]] == list(range(state["next_index"]))
    for path in (run_dir / "checkpoints").glob("*.npz"):
        Strategy.load(path)  # every checkpoint under its final name is complete
    LearningRun.resume(run_dir)
    return state["next_index"]


def test_a_run_killed_at_random_moments_resumes_without_losing_or_repeating_updates(tmp_path):
    env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    script = tmp_path / "worker.py"
    script.write_text(WORKER)
    reference = tmp_path / "reference"
    proc = subprocess.Popen(
        [sys.executable, str(script), str(reference)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout.readline().startswith("resumed")
    t0 = time.monotonic()
    assert proc.wait(timeout=300) == 0, proc.stderr.read()
    loop = time.monotonic() - t0  # the 30 updates' wall time [s]
    proc.stdout.close()
    proc.stderr.close()
    per_update = loop / 30  # kills land inside an update (mid-proposal, mid-checkpoint) on a fast or a slow machine
    crashed = tmp_path / "crashed"
    rng = random.Random(11)
    kills, progress = 0, []
    for _ in range(40):
        proc = subprocess.Popen(
            [sys.executable, str(script), str(crashed)],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        first = proc.stdout.readline()  # "resumed N": imports done, the loop starts
        assert first.startswith("resumed"), first + proc.stderr.read()
        remaining = 31 - int(first.split()[1])
        if remaining > 2:  # kill after a random number of completed updates, at a random moment of the next one
            for _ in range(rng.randint(0, min(6, remaining - 3))):
                assert proc.stdout.readline().startswith("update"), proc.stderr.read()
            time.sleep(rng.uniform(0.0, per_update))
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=120)
        kills += proc.returncode == -signal.SIGKILL and "done" not in proc.stdout.read()
        proc.stdout.close()
        proc.stderr.close()
        progress.append(_check_consistent(crashed))
        if progress[-1] > 30:
            break
    assert progress[-1] == 31 and kills >= 3, (kills, progress)
    ref, got = (json.loads((d / "state.json").read_text()) for d in (reference, crashed))
    assert got["status"] == "completed"
    assert got["history"] == ref["history"]  # same rewards, failures, KL: nothing lost, nothing repeated
    from symlearn_ros.learning import Strategy

    a, b = (Strategy.load(d / "checkpoints" / "final_0030.npz") for d in (reference, crashed))
    np.testing.assert_array_equal(a.mean_params(), b.mean_params())


WRITER = textwrap.dedent(
    """
    import hashlib, sys
    from symlearn_ros.storage import write_bytes_atomic
    i = 0
    print("go", flush=True)
    while True:
        body = bytes([i % 251]) * (200_000 + 997 * (i % 50))
        write_bytes_atomic(sys.argv[1], hashlib.sha256(body).hexdigest().encode() + body)
        i += 1
    """
)


def test_a_writer_killed_mid_write_never_leaves_a_half_written_file(tmp_path):
    import hashlib

    env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    script = tmp_path / "writer.py"
    script.write_text(WRITER)
    target = tmp_path / "report.md"
    rng = random.Random(5)
    for _ in range(8):
        proc = subprocess.Popen([sys.executable, str(script), str(target)], env=env, stdout=subprocess.PIPE)
        assert proc.stdout.readline().strip() == b"go"
        time.sleep(rng.uniform(0.05, 0.3))
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        proc.stdout.close()
        if not target.exists():
            continue  # killed before its first write finished: no file at all, which is fine
        blob = target.read_bytes()
        digest, body = blob[:64], blob[64:]
        assert hashlib.sha256(body).hexdigest().encode() == digest, "a half-written file under the final name"


def test_a_run_killed_after_its_last_update_gets_its_final_rollout_and_report_on_resume(tmp_path):
    """A SIGKILL between the last checkpoint and the report leaves a finished run without a report:
    resuming it by id evaluates the final policy and writes the report; a complete run is refused."""
    import rclpy

    from symlearn_ros.run import LearningRun, RunConfig

    data = tmp_path / "data"
    write_teacher_demos(data, "path_plane", 3)
    demos = DemoStore(data).load_task("path_plane", 100)
    run = LearningRun.create(data / "runs" / "r1", RunConfig("SL", "path_plane", "plane", 1, 2, 0, 0.0, 1), demos, "r1")
    while not run.finished:
        run.complete(run.propose(), [-1.0, -2.0])
    assert run.state["status"] == "completed" and not (run.run_dir / "report.md").exists()
    rclpy.init(
        args=[
            "resume_test",
            "--ros-args",
            "-p",
            f"data_dir:={data}",
            "-p",
            "retry_pause:=0.0",
            "-p",
            "rollout_timeout:=1.0",
        ],
        domain_id=ALONE_DOMAIN,
    )
    try:
        from symlearn_ros.nodes.learner import Learner

        learner = Learner()
        try:
            response = learner._on_start(StartLearning.Request(resume_run_id="r1"), StartLearning.Response())
            assert response.accepted, response.message
            learner.worker.join(timeout=60)
            assert not learner.worker.is_alive()
            state = json.loads((run.run_dir / "state.json").read_text())
            assert (run.run_dir / "report.md").is_file() and state["status"] == "completed"
            assert state["final_mean"] == {"success": False}  # no robot here: the final rollout failed, and says so
            assert [h["update_index"] for h in state["history"]] == [0, 1]
            again = learner._on_start(StartLearning.Request(resume_run_id="r1"), StartLearning.Response())
            assert not again.accepted and "already complete" in again.message
        finally:
            learner.destroy_node()
    finally:
        rclpy.shutdown()

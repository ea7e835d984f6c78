"""Supervision: ``symlearn up`` restarts nodes that die, a learning run goes on, no node outlives the launcher.

1. without ROS: the supervisor restarts a process that keeps exiting, with
   doubling delays, and gives up past the limit with the exit code and the
   last log lines; with respawn off the first exit stops the system; in
   between it sleeps until a process exits or a restart is due; a stop
   escalates from SIGINT to SIGTERM once the SIGINT timeout has passed;
2. without ROS: a process asks for the parent-death signal only when a
   launcher started it (a node started by hand is unaffected), and one whose
   launcher is already gone does not start, and a study's worker ends with
   the study; stale Fast DDS shared-memory
   files are removed, those a live process uses or that are new are kept;
3. ``symlearn up`` ended by SIGTERM, SIGHUP or SIGKILL leaves no node process
   10 s later;
4. over DDS, one ``symlearn up`` for three learning runs, each started with
   ``symlearn learn`` in a process of its own: an arm executor, the sim bridge
   or the learner is SIGKILLed (by its pid) in the middle of a rollout. The
   supervisor restarts it, and the run completes with no other command, every
   update exactly once; the interrupted rollout is retried or recorded as failed.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from nodesys import ROOT, SymlearnUp, node_running, node_system
from reliability_helpers import Feedback, wait_for, write_teacher_demos

from symlearn_ros.dds_shm import clean_stale_shm, stale_groups
from symlearn_ros.launcher import LAUNCHER_PID_ENV, NodeProcess, NodeSystem
from symlearn_ros.ros_domain import pick_domain_id
from symlearn_ros.supervisor import NO_RESPAWN, RespawnPolicy, Supervisor

pytestmark = pytest.mark.timeout(600)

ENV = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}


# ===================================================== 1. supervisor, no ROS
def _crashing_system(tmp_path: Path) -> NodeSystem:
    """A node system of one process that prints a line and exits with code 3."""
    system = NodeSystem(None, tmp_path, labels=["reward_evaluator"])
    system.nodes = {
        "crasher": NodeProcess(
            "crasher", [sys.executable, "-c", "print('about to fail'); raise SystemExit(3)"], tmp_path / "crasher.log"
        )
    }
    return system


def _run_until_given_up(supervisor: Supervisor, system: NodeSystem, limit: float = 60.0) -> str:
    deadline = time.monotonic() + limit
    while time.monotonic() < deadline:
        reason = supervisor.check()
        if reason:
            return reason
        time.sleep(0.01)
    raise AssertionError("the supervisor never gave up")


def test_a_node_that_keeps_exiting_is_restarted_with_back_off_then_given_up_on(tmp_path):
    system = _crashing_system(tmp_path)
    messages: list[str] = []
    restarted: list[str] = []
    policy = RespawnPolicy(max_restarts=3, window=60.0, first_delay=0.05, max_delay=0.15)
    supervisor = Supervisor(system, policy, messages.append, on_restart=restarted.append)
    system.start()
    reason = _run_until_given_up(supervisor, system)
    exits = [m for m in messages if "exited" in m]
    assert [m.split("restarting it in ")[1].split(" s ")[0] for m in exits] == [
        "0.05",
        "0.1",
        "0.15",
    ]  # doubling, capped
    assert all("exit code 3" in m and "about to fail" in m for m in exits)
    assert restarted == ["crasher"] * 3 and len(supervisor.restarts["crasher"]) == 3
    assert reason.startswith("crasher exited (exit code 3); restarted 3 times within 60 s already: stopping")
    assert "about to fail" in reason


def test_restarts_outside_the_window_do_not_count(tmp_path):
    system = _crashing_system(tmp_path)
    supervisor = Supervisor(system, RespawnPolicy(max_restarts=1, window=60.0, first_delay=0.0), lambda _m: None)
    system.start()
    system.nodes["crasher"].process.wait()
    assert supervisor.check(now=0.0) is None  # exit 1: restart at once
    assert supervisor.check(now=0.0) is None and system.nodes["crasher"].pid is not None
    system.nodes["crasher"].process.wait()
    assert supervisor.check(now=61.0) is None  # the first restart has left the window
    assert supervisor.check(now=61.0) is None
    system.nodes["crasher"].process.wait()
    assert "restarted 1 times within 60 s" in supervisor.check(now=62.0)


def test_without_respawn_the_first_exit_stops_the_system(tmp_path):
    system = _crashing_system(tmp_path)
    supervisor = Supervisor(system, NO_RESPAWN, lambda _m: None)
    system.start()
    system.nodes["crasher"].process.wait()
    reason = supervisor.check()
    assert reason.startswith("crasher exited (exit code 3); respawn is off: stopping") and "about to fail" in reason


def _one_process_system(tmp_path: Path, label: str, code: str) -> NodeSystem:
    """A node system of one process running ``code``."""
    system = NodeSystem(None, tmp_path, labels=["reward_evaluator"])
    system.nodes = {label: NodeProcess(label, [sys.executable, "-c", code], tmp_path / f"{label}.log")}
    return system


def test_the_supervisor_sleeps_until_a_node_exits_or_its_restart_is_due(tmp_path):
    system = _one_process_system(tmp_path, "sleeper", "import time; time.sleep(1.0); raise SystemExit(3)")
    messages: list[str] = []
    supervisor = Supervisor(system, RespawnPolicy(max_restarts=1, window=60.0, first_delay=0.5), messages.append)
    system.start()
    try:
        node = system.nodes["sleeper"]
        assert supervisor.check() is None and node.alive()
        started = time.monotonic()
        supervisor.wait()
        assert not node.alive() and node.process.returncode == 3  # woken by the exit, not before
        assert time.monotonic() - started < 10.0
        assert supervisor.check() is None and "restarting it in 0.5 s" in messages[-1]
        due = supervisor.pending["sleeper"]
        supervisor.wait()
        assert time.monotonic() >= due - 0.01  # woken when the restart is due
        assert supervisor.check() is None and "sleeper" not in supervisor.pending and node.alive()
        reason = supervisor.run()  # the restarted process exits again: one more than the policy allows
        assert reason.startswith("sleeper exited (exit code 3); restarted 1 times within 60 s already: stopping")
    finally:
        system.stop()


def test_the_supervisor_does_not_sleep_when_a_node_exited_since_its_last_look(tmp_path):
    system = _crashing_system(tmp_path)
    supervisor = Supervisor(system, RespawnPolicy(), lambda _m: None)
    system.start()
    system.nodes["crasher"].process.wait()
    waiter = threading.Thread(target=supervisor.wait, daemon=True)
    waiter.start()  # nothing pending and no running node to wait for: it would otherwise sleep for ever
    waiter.join(30.0)
    assert not waiter.is_alive(), "Supervisor.wait slept although a node had exited since its last look"
    system.stop()


def test_stop_escalates_to_sigterm_after_the_timeout_and_returns_once_the_node_exited(tmp_path):
    code = (
        "import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); print('ready', flush=True); time.sleep(60)"
    )
    system = _one_process_system(tmp_path, "stubborn", code)
    system.start()
    wait_for(lambda: "ready" in (tmp_path / "stubborn.log").read_text(), 30, "the process to ignore SIGINT")
    started = time.monotonic()
    codes = system.stop(timeout=1.0)
    elapsed = time.monotonic() - started
    assert codes == {"stubborn": -signal.SIGTERM}  # escalated: SIGINT was ignored, SIGTERM ended it
    assert elapsed >= 1.0, elapsed  # not before SIGINT's whole timeout (a guarantee of stop, not a speed figure)


# ================================================ 2. parent-death signal, no ROS
CHILD = """
import time
from symlearn_ros.nodes.common import die_with_launcher
die_with_launcher()
print("running", flush=True)
time.sleep(120)
"""
#: A stand-in launcher: starts CHILD (naming itself as its launcher or not), prints the child's pid, waits.
PARENT = """
import os, subprocess, sys, time
env = dict(os.environ)
if sys.argv[1] == "launcher":
    env[sys.argv[2]] = str(os.getpid())
child = subprocess.Popen([sys.executable, "-c", sys.argv[3]], env=env, stdout=subprocess.PIPE, text=True)
assert child.stdout.readline().strip() == "running"
print(child.pid, flush=True)
time.sleep(120)
"""


@pytest.mark.parametrize("started_by", ["launcher", "hand"])
def test_a_node_dies_with_its_launcher_but_one_started_by_hand_does_not(started_by):
    parent = subprocess.Popen(
        [sys.executable, "-c", PARENT, started_by, LAUNCHER_PID_ENV, CHILD], env=ENV, stdout=subprocess.PIPE, text=True
    )
    child = None
    try:
        child = int(parent.stdout.readline())
        parent.kill()
        parent.wait()
        if started_by == "launcher":
            wait_for(lambda: not _alive(child), 10, "the child to end with its launcher")
        else:
            time.sleep(1.0)
            assert _alive(child), "a process started by hand must not die with its parent"
    finally:
        parent.kill()
        parent.wait()
        if child is not None and Path(f"/proc/{child}").exists():
            os.kill(child, signal.SIGKILL)


STUDY = """
import os, sys, time
from symlearn_ros.experiments.study import job_pool
with job_pool(1) as pool:
    print(pool.submit(os.getpid).result(), flush=True)
    pool.submit(time.sleep, 120)
    time.sleep(120)
"""


def test_a_study_worker_busy_with_a_job_ends_when_the_study_is_killed():
    study = subprocess.Popen([sys.executable, "-c", STUDY], env=ENV, stdout=subprocess.PIPE, text=True)
    worker = None
    try:
        worker = int(study.stdout.readline())
        study.kill()
        study.wait()
        wait_for(lambda: not _alive(worker), 10, "the study's worker to end with the study")
    finally:
        study.kill()
        study.wait()
        if worker is not None and _alive(worker):
            os.kill(worker, signal.SIGKILL)


def _alive(pid: int) -> bool:
    """The process runs (exists and is not a zombie)."""
    stat = Path(f"/proc/{pid}/stat")
    try:
        return stat.read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_a_node_whose_launcher_is_already_gone_does_not_start():
    env = {**ENV, LAUNCHER_PID_ENV: "1"}  # not this process's parent
    proc = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0 and "running" not in proc.stdout and "launcher (pid 1) is gone" in proc.stderr


# ======================================== stale shared memory, no ROS
def test_only_fast_dds_files_that_no_live_process_uses_are_removed(tmp_path):
    def group(base: str, age: float, semaphore: bool = False) -> list[Path]:
        paths = [tmp_path / base, tmp_path / f"{base}_el"] + ([tmp_path / f"sem.{base}_mutex"] if semaphore else [])
        for path in paths:
            path.write_bytes(b"x")
            os.utime(path, (time.time() - age, time.time() - age))
        return paths

    dead_participant = group("fastrtps_0123456789abcdef", 60)
    dead_port = group("fastrtps_port7411", 60, semaphore=True)
    live = group("fastrtps_fedcba9876543210", 60)
    young = group("fastrtps_port7413", 1)
    other = tmp_path / "lttng-ust-wait-8"
    other.write_bytes(b"x")
    os.utime(other, (0, 0))
    with open(live[1], "rb"):  # its owner holds the lock file open
        assert sorted(stale_groups(tmp_path)) == ["fastrtps_0123456789abcdef", "fastrtps_port7411"]
        assert clean_stale_shm(tmp_path) == 5
    assert not any(p.exists() for p in dead_participant + dead_port)
    assert all(p.exists() for p in live + young + [other])


def test_a_node_hit_by_a_burst_of_sigterms_still_shuts_down(tmp_path):
    """A second SIGTERM in the first one's handler (a launcher's SIGTERM, then its death's) hung a node for
    good: the handler ran rclpy's shutdown inside itself and waited on the lock the first call held."""
    with node_system(tmp_path, ["reward_evaluator"]) as (system, _client):
        process = system.nodes["reward_evaluator"].process
        log = tmp_path / "logs" / "reward_evaluator.log"
        wait_for(lambda: "ready" in log.read_text(errors="replace"), 60, "the evaluator to start")
        for _ in range(100):
            process.send_signal(signal.SIGTERM)
            time.sleep(0.001)
        try:  # a hang detector: the node's own deadline (SHUTDOWN_GRACE) is 5 s
            process.wait(timeout=60)
        except subprocess.TimeoutExpired:
            pytest.fail(f"the node still runs 60 s after the SIGTERMs:\n{log.read_text(errors='replace')[-2000:]}")


# =============================================== 3. no orphans, over DDS
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGKILL], ids=lambda s: s.name)
def test_no_node_outlives_symlearn_up(tmp_path, sig):
    up = SymlearnUp(tmp_path, pick_domain_id())
    try:
        pids = up.wait_ready()
        up.process.send_signal(sig)
        time.sleep(10.0)
        left = {label: pid for label, pid in pids.items() if node_running(pid)}
        assert left == {}, f"still running 10 s after {sig.name} to symlearn up: {left}\n{up.output()}"
        up.process.wait(timeout=30)
        if sig != signal.SIGKILL:
            assert f"{sig.name}: stopping" in up.output() and up.process.returncode == 0, up.output()
    finally:
        up.close()


# ============================================ 4. learning through node deaths
@contextmanager
def learning_system(
    tmp: Path, *up_args: str, ready: dict[str, str] | None = None
) -> Iterator[tuple[SymlearnUp, object]]:
    """``symlearn up UP_ARGS`` on a free domain with path_plane demos, once ``ready`` (default: every node's ready
    line) and the learner are there: (the session, a RosClient on its domain)."""
    write_teacher_demos(tmp / "data", "path_plane", 4)
    domain = pick_domain_id()
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    up = SymlearnUp(tmp, domain, *up_args)
    try:
        up.wait_ready(lines=ready)
        from symlearn_ros.ros_client import RosClient

        with RosClient("supervision_test") as client:
            wait_for(
                lambda: "/learner/start_learning" in dict(client.node.get_service_names_and_types()), 60, "the learner"
            )
            yield up, client
    finally:
        up.close()


@pytest.fixture(scope="module")
def system(tmp_path_factory):
    with learning_system(tmp_path_factory.mktemp("supervised")) as session:
        yield session


def _learn(up: SymlearnUp, seed: int, log: Path) -> subprocess.Popen:
    """``symlearn learn`` (SL on path_plane, 1 update of 2 rollouts) in a process of its own, output to ``log``."""
    cmd = [
        sys.executable,
        "-m",
        "symlearn_ros.cli",
        "learn",
        "--strategy",
        "SL",
        "--task",
        "path_plane",
        "--surface",
        "plane",
        "--updates",
        "1",
        "--rollouts",
        "2",
        "--seed",
        str(seed),
        "--domain-id",
        str(up.domain),
        "--data-dir",
        str(up.data),
    ]
    with open(log, "w") as out:
        return subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env=ENV, cwd=ROOT)


def _run_id(learn: subprocess.Popen, log: Path) -> str:
    """The run id ``symlearn learn`` prints once the learner accepted the run."""

    def started() -> str | None:
        found = re.search(r"^run (\S+) started:", log.read_text(), re.MULTILINE)
        if found is None and learn.poll() is not None:
            raise AssertionError(f"symlearn learn exited ({learn.returncode}):\n{log.read_text()}")
        return found and found.group(1)

    return wait_for(started, 120, "the run to start")


def kill_mid_rollout(
    up: SymlearnUp, client, seed: int, log: Path, victim: str, before_kill: Callable[[], object] = lambda: None
) -> tuple[str, int]:
    """Start a ``symlearn learn`` run (:func:`_learn`), SIGKILL ``victim`` in the middle of a rollout (after
    ``before_kill()``), and check that the run completes with no other command: (run id, the victim's pid)."""
    feedback = Feedback(client)
    learn = _learn(up, seed, log)
    try:
        run_id = _run_id(learn, log)
        feedback.wait_mid_rollout(set())
        before_kill()
        pid = up.pids()[victim]
        os.kill(pid, signal.SIGKILL)
        learn.wait(timeout=480)
        out = log.read_text()
        assert learn.returncode == 0 and f"run {run_id} completed" in out, out + up.output()
    finally:
        if learn.poll() is None:
            learn.kill()
            learn.wait()
    return run_id, pid


@pytest.mark.parametrize("victim, seed", [("left_arm_executor", 11), ("sim_bridge", 12), ("learner", 13)])
def test_a_learning_run_completes_when_a_node_is_killed_mid_rollout(system, tmp_path, victim, seed):
    up, client = system
    log = tmp_path / "learn.out"
    run_id, pid = kill_mid_rollout(up, client, seed, log, victim)
    out = log.read_text()
    run_dir = up.data / "runs" / run_id
    state = json.loads((run_dir / "state.json").read_text())
    assert state["status"] == "completed" and [h["update_index"] for h in state["history"]] == [0, 1]
    assert (run_dir / "report.md").is_file()
    for h in state["history"]:
        rewards = np.array(h["rewards"], dtype=float)
        assert h["failed"] == np.flatnonzero(~np.isfinite(rewards)).tolist() and np.isfinite(rewards).sum() >= 1
    assert f"{victim} exited (killed by SIGKILL); restarting it" in up.output()
    wait_for(lambda: up.pids()[victim] != pid, 30, "the new pid in the session file")
    learner_log = up.log("learner")
    if victim == "learner":
        # The restarted learner resumes the run itself (symlearn up sets resume_interrupted), or the client asks it to
        # when it asks first; either way the run goes on.
        by_learner = f"resumed the interrupted run {run_id}" in learner_log
        assert by_learner or f"the learner was restarted; run {run_id} resumed" in out, out + learner_log[-3000:]
        assert (f"the learner was restarted and resumed run {run_id} on its own" in out) == by_learner
    else:
        # The rollout in progress failed on this attempt; it was retried (and scored) or recorded as failed.
        first = [line for line in learner_log.splitlines() if f"{run_id}-i0000-" in line and "attempt 1 failed" in line]
        assert first, learner_log[-3000:]
        rollout = first[0].split("rollout ")[1].split()[0]
        k = int(rollout.rsplit("-r", 1)[1])
        retry_failed = f"{rollout} attempt 2 failed" in learner_log
        assert (k in state["history"][0]["failed"]) == retry_failed

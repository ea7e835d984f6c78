"""Rediscovery benchmark: an arm executor SIGKILLed and restarted, over each DDS transport.

Run: ``PYTHONPATH=. .venv/bin/python benchmarks/bench_rediscovery.py [--cycles 200] [--transports shm udp]``

For each transport of :data:`symlearn_ros.launcher.TRANSPORTS` named (the
first is the baseline), in a process of its own (Fast DDS reads its profile
once per process), one after the other in the same run:

1. every node starts on a private domain, with a long-lived client;
2. the lockstep real-time factor is measured with the arms holding still,
   alone and in the towel scene (``bench_nodes.lockstep_speed``);
3. ``--cycles`` times, the left arm executor is SIGKILLed and restarted at
   once (as the supervisor of ``symlearn up`` does); by default in the middle
   of a rollout that the long-lived client sent it (as in the fault tests,
   where the restarted executor was twice not discovered in CI), a miss if
   the rollout does not start within 30 s. Once the new executor logs
   "ready", three things must happen within ``--timeout`` seconds, and each
   miss is counted:

   * a fresh client (a new DDS participant, as a ``symlearn`` command is)
     gets an answer from the new executor's ``get_parameters`` service;
   * the long-lived client (as the tests' and the learner's) gets one too,
     and sees the new incarnation in its ROS graph;
   * the long-lived client receives effort commands from the new executor,
     which sends them only when ``/joint_states`` reaches it: the lockstep
     control path works.

Prints per transport the RTFs, the misses, the median and worst time to the
fresh client's answer, and the ``fastrtps_*`` files left in ``/dev/shm``;
then each figure against the baseline.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

RESULT = "RESULT "
EXECUTOR = "left_arm_executor"
READY = "arm executor ready"


def answer_time(client, service: str, timeout: float) -> float | None:
    """Seconds until ``service`` (rcl_interfaces/GetParameters) answers ``client``, or None after ``timeout``.

    A request is sent again every second: one sent before the new server was matched is lost.
    """
    from rcl_interfaces.srv import GetParameters

    cli = client.node.create_client(GetParameters, service, callback_group=client.group)
    t0 = time.monotonic()
    try:
        while time.monotonic() - t0 < timeout:
            if not cli.service_is_ready():
                time.sleep(0.02)
                continue
            future = cli.call_async(GetParameters.Request(names=["arm"]))
            resend = min(t0 + timeout, time.monotonic() + 1.0)
            while not future.done() and time.monotonic() < resend:
                time.sleep(0.005)
            if future.done() and future.result() is not None:
                return time.monotonic() - t0
            cli.remove_pending_request(future)
        return None
    finally:
        client.node.destroy_client(cli)


class Rollouts:
    """Sends the left executor a short path rollout and follows its progress (action feedback)."""

    def __init__(self, client) -> None:
        import numpy as np

        from sim_bridge.teacher import task_demos
        from symlearn_msgs.action import ExecuteRollout
        from symlearn_ros.nodes.action_client import ThreadSafeActionClient
        from symlearn_ros.nodes.common import array_to_points
        from symlearn_ros.promp import ProMP

        left, _ = task_demos("path_plane", 4, np.random.default_rng(0))
        self.goal = ExecuteRollout.Goal()
        self.goal.rollout.rollout_id, self.goal.rollout.arm, self.goal.rollout.dt = "bench", "left", 0.05
        self.goal.rollout.positions = array_to_points(ProMP(10, 0.02).fit(left).mean_trajectory(60))
        self.client = client
        self.action = ThreadSafeActionClient(
            client.node, ExecuteRollout, "/left/arm_executor/execute_rollout", callback_group=client.group
        )
        self.progress = 0.0

    def _on_feedback(self, msg) -> None:
        self.progress = msg.feedback.progress

    def start_and_wait_mid_way(self, timeout: float = 30.0) -> bool:
        """Send the rollout (start 1 s of sim time from now); whether it got 20-80 % through within ``timeout``."""
        from symlearn_ros.nodes.common import sec_to_time

        t0 = time.monotonic()
        self.progress = 0.0
        self.goal.rollout.start_time = sec_to_time(self.client.sim_time() + 1.0)
        if not self.action.wait_for_server(timeout_sec=timeout):
            return False
        self.action.send_goal_async(self.goal, feedback_callback=self._on_feedback)
        while time.monotonic() - t0 < timeout:
            if 0.2 < self.progress < 0.8:
                return True
            time.sleep(0.01)
        return False


def threads_of(pid: int) -> list[str]:
    """``name: kernel wait channel`` of every thread of ``pid`` (where a stuck process waits)."""
    out = []
    for task in sorted(Path(f"/proc/{pid}/task").glob("*")):
        try:
            out.append(f"{(task / 'comm').read_text().strip()}: {(task / 'wchan').read_text().strip()}")
        except OSError:
            pass
    return out


def shm_files() -> int:
    """Number of Fast DDS shared-memory files in /dev/shm."""
    return sum(1 for name in os.listdir("/dev/shm") if "fastrtps_" in name)


def phase(args: argparse.Namespace) -> int:
    """One transport: RTF, then the kill-and-restart cycles; prints a RESULT line (JSON)."""
    from bench_nodes import lockstep_speed, reset_scene
    from reliability_helpers import ROS_NAMES, node_gids, wait_for
    from std_msgs.msg import Float64MultiArray

    from symlearn_ros.client import system_params
    from symlearn_ros.launcher import NodeSystem, use_ros_environment
    from symlearn_ros.nodes.common import CONTROL_SUB_QOS
    from symlearn_ros.ros_client import RosClient
    from symlearn_ros.ros_domain import pick_domain_id

    domain = pick_domain_id()
    use_ros_environment(domain, transport=args.phase)  # this process's clients use the transport too
    shm_before = shm_files()
    out: dict[str, object] = {
        "transport": args.phase,
        "cycles": 0,
        "no_ready": 0,
        "rollout_missed": 0,
        "fresh_missed": 0,
        "long_missed": 0,
        "graph_missed": 0,
        "commands_missed": 0,
        "fresh_times": [],
        "failures": [],
    }
    tmp = tempfile.mkdtemp(prefix=f"bench_rediscovery_{args.phase}_")
    system = NodeSystem(domain, Path(tmp) / "logs", system_params(Path(tmp) / "data"), transport=args.phase)
    system.start()
    try:
        with RosClient("bench_long") as client:
            wait_for(
                lambda: "/reward_evaluator/evaluate" in dict(client.node.get_service_names_and_types()),
                120,
                "the nodes",
            )
            print(f"[{args.phase}] nodes up on ROS_DOMAIN_ID={domain}", flush=True)
            rollouts = Rollouts(client)  # made early: a goal sent before its action client is matched is lost
            out["rtf_arms"] = lockstep_speed(system, client, f"{args.phase}, arms only", args.rtf_seconds)
            if args.towel_seconds > 0:
                reset_scene(client, "towel_fold")
                out["rtf_towel"] = lockstep_speed(system, client, f"{args.phase}, towel scene", args.towel_seconds)
                reset_scene(client, "")
            commands = [0]
            client.node.create_subscription(
                Float64MultiArray,
                "/left_effort_controller/commands",
                lambda _m: commands.__setitem__(0, commands[0] + 1),
                CONTROL_SUB_QOS,
                raw=True,
            )
            name, namespace = ROS_NAMES[EXECUTOR]
            service = f"{namespace}/{name}/get_parameters"
            for cycle in range(args.cycles):
                if args.kill_when == "mid-rollout" and not rollouts.start_and_wait_mid_way():
                    out["rollout_missed"] += 1
                    out["failures"].append({"cycle": cycle, "missed": ["rollout"]})
                    print(f"[{args.phase}] cycle {cycle}: the rollout did not start", flush=True)
                old = node_gids(client, name, namespace)
                ready = system.log_tail(EXECUTOR, 100000).count(READY)
                system.kill(EXECUTOR, signal.SIGKILL)
                system.restart(EXECUTOR)
                out["cycles"] = cycle + 1
                try:
                    wait_for(lambda: system.log_tail(EXECUTOR, 100000).count(READY) > ready, 60, "ready", 0.02)
                except AssertionError:
                    out["no_ready"] += 1
                    pid = system.nodes[EXECUTOR].pid
                    out["failures"].append(
                        {
                            "cycle": cycle,
                            "missed": ["ready"],
                            "threads": threads_of(pid),
                            "log": system.log_tail(EXECUTOR, 5),
                        }
                    )
                    print(
                        f"[{args.phase}] cycle {cycle}: no 'ready' within 60 s; "
                        f"threads of pid {pid}: {threads_of(pid)}",
                        flush=True,
                    )
                    continue
                sent = commands[0]
                with RosClient("bench_fresh") as fresh:
                    took = answer_time(fresh, service, args.timeout)
                missed = []
                if took is None:
                    missed.append("fresh")
                else:
                    out["fresh_times"].append(took)
                if answer_time(client, service, args.timeout) is None:
                    missed.append("long")
                try:
                    wait_for(lambda: node_gids(client, name, namespace) - old, args.timeout, "graph")
                except AssertionError:
                    missed.append("graph")
                try:
                    wait_for(lambda: commands[0] > sent, args.timeout, "commands")
                except AssertionError:
                    missed.append("commands")
                for what in missed:
                    out[f"{what}_missed"] += 1
                if missed:
                    pid = system.nodes[EXECUTOR].pid
                    out["failures"].append(
                        {
                            "cycle": cycle,
                            "missed": missed,
                            "threads": threads_of(pid),
                            "log": system.log_tail(EXECUTOR, 5),
                        }
                    )
                    print(
                        f"[{args.phase}] cycle {cycle}: missed {', '.join(missed)}; threads of pid {pid}: "
                        f"{threads_of(pid)}",
                        flush=True,
                    )
                if (cycle + 1) % 25 == 0:
                    print(f"[{args.phase}] {cycle + 1} cycles, {len(out['failures'])} with a miss", flush=True)
    finally:
        system.stop()
    out["shm_files_left"] = shm_files() - shm_before
    if out["failures"]:
        print(f"[{args.phase}] node logs kept in {tmp}", flush=True)
    else:
        shutil.rmtree(tmp, ignore_errors=True)
    print(RESULT + json.dumps(out), flush=True)
    return 0


def run_phase(transport: str, args: argparse.Namespace) -> dict:
    """Run one transport's phase in a child process; return its result."""
    cmd = [
        sys.executable,
        str(Path(__file__).resolve()),
        "--phase",
        transport,
        "--cycles",
        str(args.cycles),
        "--timeout",
        str(args.timeout),
        "--rtf-seconds",
        str(args.rtf_seconds),
        "--towel-seconds",
        str(args.towel_seconds),
        "--kill-when",
        args.kill_when,
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    result = None
    try:
        for line in proc.stdout:
            if line.startswith(RESULT):
                result = json.loads(line[len(RESULT) :])
            else:
                print(line, end="", flush=True)
        proc.wait()
    except BaseException:
        proc.send_signal(signal.SIGINT)  # the phase stops its nodes
        proc.wait(timeout=60)
        raise
    if result is None:
        raise RuntimeError(f"the {transport} phase ended with code {proc.returncode} and no result")
    return result


def _misses(result: dict) -> int:
    """Every missed sample or command of one phase's result."""
    keys = ("rollout_missed", "fresh_missed", "long_missed", "graph_missed", "commands_missed")
    return sum(result[k] for k in keys)


def report(results: list[dict]) -> None:
    """Print each transport's figures and their ratios to the first (the baseline)."""
    import numpy as np

    base = results[0]
    print(
        f"\n=== rediscovery: {base['cycles']} SIGKILL + restart cycles of the left arm executor per transport; "
        "misses within the time-out ==="
    )
    for r in results:
        times = np.array(r["fresh_times"]) if r["fresh_times"] else np.array([np.nan])
        rtf = f"lockstep RTF arms {r['rtf_arms']:.2f}" + (f", towel {r['rtf_towel']:.2f}" if "rtf_towel" in r else "")
        print(
            f"{r['transport']:4s}: {r['cycles']} cycles; not ready {r['no_ready']}; rollout not started "
            f"{r['rollout_missed']}; fresh client missed {r['fresh_missed']}, "
            f"long-lived client missed {r['long_missed']} (graph {r['graph_missed']}), no commands "
            f"{r['commands_missed']}; "
            f"fresh client answered after median {np.median(times):.2f} s (worst {np.max(times):.2f} s); {rtf}; "
            f"{r['shm_files_left']} new fastrtps_* files in /dev/shm"
        )
    for r in results[1:]:
        ratios = [f"RTF arms x{r['rtf_arms'] / base['rtf_arms']:.3f}"]
        if "rtf_towel" in r and "rtf_towel" in base:
            ratios.append(f"RTF towel x{r['rtf_towel'] / base['rtf_towel']:.3f}")
        ratios.append(f"misses {_misses(r)} vs {_misses(base)}")
        print(f"{r['transport']} against {base['transport']}: " + ", ".join(ratios))


def main(argv: list[str] | None = None) -> int:
    from symlearn_ros.launcher import TRANSPORTS, stop_on_signals

    stop_on_signals()  # SIGTERM / SIGHUP stop the phase and its nodes as Ctrl-C does
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cycles", type=int, default=200, help="kill-and-restart cycles per transport")
    parser.add_argument(
        "--transports", nargs="+", default=["shm", "udp"], choices=TRANSPORTS, help="the first is the baseline"
    )
    parser.add_argument(
        "--timeout",
        type=float,
        default=10.0,
        help="seconds after 'ready' within which the new executor must be reached",
    )
    parser.add_argument("--rtf-seconds", type=float, default=10.0, help="lockstep RTF measurement, arms only")
    parser.add_argument(
        "--towel-seconds", type=float, default=20.0, help="lockstep RTF measurement in the towel scene (0 skips it)"
    )
    parser.add_argument(
        "--kill-when",
        choices=["mid-rollout", "idle"],
        default="mid-rollout",
        help="kill the executor in the middle of a rollout, or holding still",
    )
    parser.add_argument("--phase", choices=TRANSPORTS, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.phase:
        return phase(args)
    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores", flush=True)
    results = [run_phase(t, args) for t in args.transports]
    report(results)
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

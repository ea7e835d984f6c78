"""Soak benchmark: the node system learning for 10+ minutes under random faults.

Run: ``PYTHONPATH=. .venv/bin/python benchmarks/bench_soak.py [--minutes 10] [--seed 1]``

Starts every node (private ROS_DOMAIN_ID, localhost discovery) and a
fault-injecting relay (``--relay``, this script in another role) through
which the learner's reward requests and the left executor's effort commands
are remapped, to be dropped or delayed; records teacher demonstrations;
learns run after run (SL and RSL on ``path_plane``) for ``--minutes``, the
way ``symlearn learn`` follows a run, while every ``--fault-every`` seconds
(randomly) it SIGKILLs a node or freezes the reward evaluator, leaving the
restarts to the supervisor of ``symlearn up``; and samples every node
process's resident memory every 10 s.

Exit code 0 when every run completed, no update was lost or repeated, and
every incarnation that lived past warm-up stayed within 10 % of its
post-warm-up RSS. What it does step by step, what it prints, and its
results: docs/reliability.md ("Soak benchmark").
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from reliability_helpers import rss_kib  # noqa: E402 - after the path set-up

RELAY_EVALUATE = "/soak/reward_evaluator/evaluate"
RELAY_LEFT_CMD = "/soak/left_effort_controller/commands"


# ======================================================================= relay
def run_relay(args: argparse.Namespace) -> int:
    """The fault-injecting relay (a separate process): evaluate replies and left effort commands."""
    import rclpy
    from rclpy.callback_groups import ReentrantCallbackGroup
    from rclpy.executors import MultiThreadedExecutor
    from rclpy.node import Node
    from std_msgs.msg import Float64MultiArray

    from symlearn_msgs.srv import EvaluateRollout
    from symlearn_ros.nodes.common import CONTROL_QOS, CONTROL_SUB_QOS
    from symlearn_ros.nodes.rt_loop import FastTake

    rclpy.init()
    rng = random.Random(args.seed + 7)
    lock = threading.Lock()
    counts = {
        "evaluate_forwarded": 0,
        "evaluate_dropped": 0,
        "evaluate_delayed": 0,
        "commands_forwarded": 0,
        "commands_dropped": 0,
    }
    node = Node("soak_relay")
    group = ReentrantCallbackGroup()
    upstream = node.create_client(EvaluateRollout, "/reward_evaluator/evaluate", callback_group=group)

    def on_evaluate(request, response):
        with lock:
            u = rng.random()
        if u < args.drop_reply:
            with lock:
                counts["evaluate_dropped"] += 1
            time.sleep(args.service_timeout + 1.0)  # the learner has given up by now: the reply is lost
            response.reward.success, response.reward.message, response.reward.reward = (
                False,
                "dropped by the soak relay",
                float("nan"),
            )
            return response
        if u < args.drop_reply + args.delay_reply:
            with lock:
                counts["evaluate_delayed"] += 1
            time.sleep(rng.uniform(0.2, 0.6 * args.service_timeout))
        future = upstream.call_async(request) if upstream.wait_for_service(timeout_sec=args.service_timeout) else None
        deadline = time.monotonic() + args.service_timeout
        while future is not None and not future.done() and time.monotonic() < deadline:
            time.sleep(0.005)
        if future is None or not future.done() or future.result() is None:
            response.reward.success, response.reward.message, response.reward.reward = (
                False,
                "relay: evaluator did not answer",
                float("nan"),
            )
            return response
        with lock:
            counts["evaluate_forwarded"] += 1
        return future.result()

    node.create_service(EvaluateRollout, RELAY_EVALUATE, on_evaluate, callback_group=group)
    # Control path: lean take/publish of raw bytes on a hidden node (see symlearn_ros.nodes.rt_loop).
    rt = Node("_soak_relay_rt", context=node.context)
    sub = rt.create_subscription(Float64MultiArray, RELAY_LEFT_CMD, lambda _m: None, CONTROL_SUB_QOS, raw=True)
    pub = rt.create_publisher(Float64MultiArray, "/left_effort_controller/commands", CONTROL_QOS)
    fast = FastTake(rt, [sub])
    running = [True]

    def relay_commands():
        drop_rng = random.Random(args.seed + 11)
        while running[0]:
            try:
                taken = fast.take(0.1)
            except Exception:
                return
            for _, raw in taken:
                if drop_rng.random() < args.drop_command:
                    counts["commands_dropped"] += 1
                    continue
                pub.publish(raw)
                counts["commands_forwarded"] += 1

    thread = threading.Thread(target=relay_commands, daemon=True)
    thread.start()
    executor = MultiThreadedExecutor(num_threads=6)
    executor.add_node(node)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    spinner = threading.Thread(target=lambda: _spin_quietly(executor), daemon=True)
    spinner.start()
    print("relay ready", flush=True)
    while not stop.wait(2.0):
        print("counts " + json.dumps(counts), flush=True)
    running[0] = False
    print("counts " + json.dumps(counts), flush=True)
    executor.shutdown(timeout_sec=1.0)
    rclpy.try_shutdown()
    return 0


def _spin_quietly(executor) -> None:
    try:
        executor.spin()
    except Exception:
        pass


# ======================================================================= soak
@dataclass
class Incarnation:
    """One process of one node: when it started and its RSS samples (elapsed s, KiB)."""

    label: str
    pid: int
    started: float
    samples: list[tuple[float, int]] = field(default_factory=list)
    ended: float | None = None


@dataclass
class Soak:
    args: argparse.Namespace
    system: object
    client: object
    data: Path
    supervisor: object
    t0: float = field(default_factory=time.monotonic)
    rng: random.Random = field(default_factory=random.Random)
    incarnations: list[Incarnation] = field(default_factory=list)
    faults: list[tuple[float, str, str]] = field(default_factory=list)
    thaw_at: float | None = None
    runs: list[str] = field(default_factory=list)
    current: str | None = None
    runner: threading.Thread | None = None
    last_progress: tuple[str, int, float] = ("", -1, 0.0)
    frozen: int | None = None

    def elapsed(self) -> float:
        return time.monotonic() - self.t0

    def log(self, text: str) -> None:
        print(f"[{self.elapsed():7.1f} s] {text}", flush=True)

    # ------------------------------------------------------------ memory
    def track(self) -> None:
        now = self.elapsed()
        alive = {(i.label, i.pid): i for i in self.incarnations if i.ended is None}
        for label, node in self.system.nodes.items():
            key = (label, node.pid)
            if node.alive() and key not in alive:
                inc = Incarnation(label, node.pid, now)
                self.incarnations.append(inc)
                alive[key] = inc
        for (label, pid), inc in alive.items():
            kib = rss_kib(pid)
            if kib and self.system.nodes[label].pid == pid and self.system.nodes[label].alive():
                inc.samples.append((now, kib))
            else:
                inc.ended = now

    # ------------------------------------------------------------ faults
    def thaw(self) -> None:
        if self.frozen is not None:
            os.kill(self.frozen, signal.SIGCONT)
            self.frozen = None
            self.thaw_at = None
            self.log("reward_evaluator thawed (SIGCONT)")

    def inject(self) -> None:
        """Freeze the evaluator for a few seconds, or SIGKILL a random node (the supervisor restarts it)."""
        a = self.args
        if self.rng.random() < a.freeze_share and self.frozen is None:
            pid = self.system.nodes["reward_evaluator"].pid
            os.kill(pid, signal.SIGSTOP)
            self.frozen = pid
            hold = self.rng.uniform(3.0, 9.0)
            self.thaw_at = self.elapsed() + hold
            self.faults.append((self.elapsed(), "freeze", "reward_evaluator"))
            self.log(f"FAULT reward_evaluator frozen (SIGSTOP pid {pid}) for {hold:.1f} s")
            return
        labels = [
            label for label in a.kill if self.system.nodes[label].alive() and label not in self.supervisor.pending
        ]
        if not labels:
            return
        label = self.rng.choice(labels)
        pid = self.system.nodes[label].pid
        if label == "reward_evaluator":
            self.thaw()
        os.kill(pid, signal.SIGKILL)  # the supervisor sees the exit and restarts it
        self.faults.append((self.elapsed(), "kill", label))
        self.log(f"FAULT {label} killed (SIGKILL pid {pid})")

    def on_restart(self, label: str) -> None:
        if label == "sim_bridge":
            self.client._sim_time = None  # the new sim starts its clock at 0

    # -------------------------------------------------------------- runs
    def state(self, run_id: str) -> dict:
        try:
            return json.loads((self.data / "runs" / run_id / "state.json").read_text())
        except (OSError, ValueError):
            return {}

    def _on_run_line(self, line: str) -> None:
        self.log(line)
        if line.startswith("run ") and " started: " in line:
            run_id = line.split()[1]
            if run_id not in self.runs:
                self.runs.append(run_id)
                self.current = run_id
                self.last_progress = (run_id, 0, self.elapsed())

    def follow_run(self, index: int) -> None:
        """One run, followed as ``symlearn learn`` follows it (``run_learning``, in the runner thread): the
        client asks a restarted learner to resume it; a run that ends failed or stopped is resumed."""
        from symlearn_msgs.msg import LearningProgress
        from symlearn_msgs.srv import StartLearning
        from symlearn_ros.client import run_learning
        from symlearn_ros.ros_client import RosError

        strategy = "SL" if index % 2 == 0 else "RSL"
        new = StartLearning.Request(
            strategy=strategy,
            task="path_plane",
            surface="plane",
            n_updates=self.args.updates,
            n_rollouts=self.args.rollouts,
            seed=index + 1,
        )
        self.current = None
        while True:
            request = new if self.current is None else StartLearning.Request(resume_run_id=self.current)
            try:
                final, response = run_learning(
                    self.client, request, timeout=24 * 3600.0, log=self._on_run_line, rollouts=False
                )
            except RosError as exc:  # the learner is not reachable yet, or refused while restarting
                self.log(f"learn: {exc} (trying again)")
                time.sleep(1.0)
                continue
            if final.state == LearningProgress.STATE_COMPLETED:
                self.log(
                    f"run {response.run_id} completed: {len(self.state(response.run_id).get('history', []))} iterations"
                )
                self.current = None
                return
            self.log(f"run {response.run_id} ended in state {final.state} ({final.message}); resuming it")

    def check_progress(self) -> None:
        if self.current is None:
            return
        state = self.state(self.current)
        if state.get("next_index", -1) != self.last_progress[1]:
            self.last_progress = (self.current, state.get("next_index", -1), self.elapsed())
        if self.elapsed() - self.last_progress[2] > self.args.stall:
            raise RuntimeError(f"run {self.current} made no progress for {self.args.stall:.0f} s")

    # -------------------------------------------------------------- main
    def loop(self) -> None:
        a = self.args
        next_fault = self.elapsed() + a.warmup + self.rng.uniform(0.5, 1.5) * a.fault_every
        next_track = 0.0
        next_status = 60.0
        while True:
            now = self.elapsed()
            if now >= next_track:
                self.track()
                next_track = now + 10.0
            reason = self.supervisor.check()
            if reason:
                raise RuntimeError(f"the supervisor gave up: {reason}")
            if self.thaw_at is not None and now >= self.thaw_at:
                self.thaw()
            finishing = now >= a.minutes * 60
            if not finishing and now >= next_fault:
                self.inject()
                next_fault = now + self.rng.uniform(0.5, 1.5) * a.fault_every
            if self.runner is None or not self.runner.is_alive():
                if finishing:
                    if self.frozen is None and not self.supervisor.pending:
                        break
                else:
                    self.runner = threading.Thread(
                        target=self.follow_run, args=(len(self.runs),), name="runner", daemon=True
                    )
                    self.runner.start()
            self.check_progress()
            if now >= next_status:
                rss = ", ".join(f"{label} {rss_kib(n.pid) / 1024:.0f}" for label, n in self.system.nodes.items())
                done = sum(len(self.state(r).get("history", [])) for r in self.runs)
                self.log(
                    f"status: {len(self.runs)} runs, {done} iterations done, {len(self.faults)} faults; RSS MiB: {rss}"
                )
                next_status = now + 60.0
            time.sleep(0.5)
        self.thaw()


def iterations_started(log_dir: Path, run_id: str) -> set[int]:
    """Iteration indices that appear in rollout ids of ``run_id`` in any node log (started iterations)."""
    started = set()
    for path in log_dir.glob("*.log"):
        for line in path.read_text(errors="replace").splitlines():
            at = line.find(f"{run_id}-i")
            if at >= 0:
                digits = line[at + len(run_id) + 2 : at + len(run_id) + 6]
                if digits.isdigit():
                    started.add(int(digits))
    return started


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--minutes", type=float, default=10.0, help="learning time under faults (the last run then finishes)"
    )
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--updates", type=int, default=4, help="updates per run")
    parser.add_argument("--rollouts", type=int, default=3, help="rollouts per update")
    parser.add_argument("--fault-every", type=float, default=35.0, help="mean seconds between faults")
    parser.add_argument(
        "--warmup", type=float, default=90.0, help="seconds of each process's life before its RSS baseline"
    )
    parser.add_argument(
        "--freeze-share",
        type=float,
        default=0.15,
        help="share of faults that freeze the evaluator instead of killing a node",
    )
    parser.add_argument(
        "--kill",
        nargs="+",
        default=[
            "left_arm_executor",
            "right_arm_executor",
            "reward_evaluator",
            "learner",
            "demo_recorder",
            "sim_bridge",
        ],
    )
    parser.add_argument("--drop-reply", type=float, default=0.08, help="share of evaluate replies the relay drops")
    parser.add_argument("--delay-reply", type=float, default=0.25, help="share of evaluate replies the relay delays")
    parser.add_argument(
        "--drop-command", type=float, default=1e-4, help="share of left effort commands the relay drops"
    )
    parser.add_argument("--service-timeout", type=float, default=5.0)
    parser.add_argument("--stall", type=float, default=300.0, help="fail if a run makes no progress for this long [s]")
    parser.add_argument("--data", type=Path, default=None, help="data directory (default: a temporary one)")
    parser.add_argument("--relay", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.relay:
        return run_relay(args)

    from symlearn_ros.client import record_demos, system_params
    from symlearn_ros.launcher import NodeSystem, ros_environment, use_ros_environment
    from symlearn_ros.ros_domain import pick_domain_id
    from symlearn_ros.supervisor import Supervisor

    tmp = Path(tempfile.mkdtemp(prefix="symlearn_soak_")) if args.data is None else args.data
    data, logs = tmp / "data", tmp / "logs"
    domain = pick_domain_id(random.Random(args.seed * 31 + os.getpid()))
    use_ros_environment(domain)  # this process's client joins the nodes' domain and transport
    params = system_params(data)
    params["learner"] = {
        "rollout_timeout": 60.0,
        "service_timeout": args.service_timeout,
        "result_grace": 2.0,
        "retry_pause": 1.0,
    }
    params["left_arm_executor"] = params["right_arm_executor"] = {"state_timeout": 2.0}
    params["sim_bridge"] = {**params.get("sim_bridge", {}), "command_timeout": 0.3}
    system = NodeSystem(domain, logs, params)
    system.nodes["learner"].command += ["-r", f"/reward_evaluator/evaluate:={RELAY_EVALUATE}"]
    system.nodes["left_arm_executor"].command += ["-r", f"/left_effort_controller/commands:={RELAY_LEFT_CMD}"]
    relay_cmd = [
        sys.executable,
        str(Path(__file__).resolve()),
        "--relay",
        "--seed",
        str(args.seed),
        "--service-timeout",
        str(args.service_timeout),
    ]
    relay_cmd += [
        "--drop-reply",
        str(args.drop_reply),
        "--delay-reply",
        str(args.delay_reply),
        "--drop-command",
        str(args.drop_command),
    ]
    print(f"soak: ROS_DOMAIN_ID={domain} (localhost only), data and logs in {tmp}", flush=True)
    relay = subprocess.Popen(
        relay_cmd,
        env=ros_environment(domain),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    relay_lines: list[str] = []
    threading.Thread(target=lambda: [relay_lines.append(line) for line in relay.stdout], daemon=True).start()
    system.start()
    from symlearn_ros.ros_client import RosClient

    client = RosClient("soak_client")
    soak = None
    try:
        deadline = time.monotonic() + 90
        names = ("/learner/start_learning", "/demo_recorder/start", "/sim_bridge/reset", RELAY_EVALUATE)
        while not all(n in dict(client.node.get_service_names_and_types()) for n in names):
            if time.monotonic() > deadline or system.dead():
                raise RuntimeError(
                    "the node system did not come up:\n" + "\n".join(system.log_tail(label) for label in system.nodes)
                )
            time.sleep(0.2)
        client.sim_time(60)
        print("recording 4 teacher demonstrations ...", flush=True)
        record_demos(client, "path_plane", 4, seed=args.seed, log=lambda m: print(m, flush=True))
        soak = Soak(args, system, client, data, None, rng=random.Random(args.seed))
        soak.supervisor = Supervisor(
            system, log=lambda m: soak.log(f"supervisor: {m.splitlines()[0]}"), on_restart=soak.on_restart
        )
        print(
            f"learning for {args.minutes:.0f} min with a fault every ~{args.fault_every:.0f} s after "
            f"{args.warmup:.0f} s",
            flush=True,
        )
        soak.loop()
        soak.track()
    finally:
        client.close()
        codes = system.stop()
        os.killpg(relay.pid, signal.SIGINT)
        try:
            relay.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(relay.pid, signal.SIGKILL)
    return report(soak, logs, data, relay_lines, codes) if soak is not None else 1


def report(soak: Soak, logs: Path, data: Path, relay_lines: list[str], codes) -> int:
    ok = True
    print("\n=== soak results ===")
    print(f"duration {soak.elapsed() / 60:.1f} min, {len(soak.runs)} runs")
    total_started = total_done = attempts = failed = 0
    for run_id in soak.runs:
        state = json.loads((data / "runs" / run_id / "state.json").read_text())
        history = [h["update_index"] for h in state["history"]]
        started = iterations_started(logs, run_id)
        n_failed = sum(len(h["failed"]) for h in state["history"])
        complete = state["status"] == "completed" and (data / "runs" / run_id / "report.md").is_file()
        good = complete and history == list(range(len(history))) and started <= set(history)
        ok &= good
        total_started += len(started)
        total_done += len(history)
        failed += n_failed
        print(
            f"  {run_id}: {state['status']}, iterations started {len(started)}, completed {len(history)} "
            f"(each once: {history == list(range(len(history)))}), failed rollouts {n_failed} "
            f"{'OK' if good else 'PROBLEM'}"
        )
    attempts = (
        (logs / "left_arm_executor.log").read_text(errors="replace").count("done: RMS")
    )  # one per executed rollout
    retries = (logs / "learner.log").read_text(errors="replace").count("attempt 1 failed")
    print(
        f"updates (iterations) started {total_started}, completed {total_done}; rollouts executed {attempts}, "
        f"retried {retries}, failed after retry {failed}"
    )
    kinds: dict[str, int] = {}
    for _, kind, label in soak.faults:
        kinds[f"{kind} {label}"] = kinds.get(f"{kind} {label}", 0) + 1
    print(f"faults injected {len(soak.faults)}: " + ", ".join(f"{k} x{v}" for k, v in sorted(kinds.items())))
    counts = [json.loads(line.split(" ", 1)[1]) for line in relay_lines if line.startswith("counts ")]
    if counts:
        print("relay: " + ", ".join(f"{k} {v}" for k, v in counts[-1].items()))
    print(f"exit codes at stop: {codes}")
    print("\nresident memory per node process (MiB): start of life, after warm-up, end, change after warm-up")
    warm = soak.args.warmup
    for inc in soak.incarnations:
        if not inc.samples:
            continue
        life = inc.samples[-1][0] - inc.started
        base = [kib for t, kib in inc.samples if t >= inc.started + warm]
        if life < warm + 60 or len(base) < 3:
            print(f"  {inc.label:20s} pid {inc.pid:7d} lived {life:5.0f} s (shorter than warm-up + 60 s; not judged)")
            continue
        b, end, peak = base[0], base[-1], max(base)
        change = (max(end, peak) - b) / b
        flat = change <= 0.10
        ok &= flat
        print(
            f"  {inc.label:20s} pid {inc.pid:7d} lived {life:5.0f} s: {inc.samples[0][1] / 1024:6.1f} -> "
            f"{b / 1024:6.1f} -> {end / 1024:6.1f} "
            f"(peak {peak / 1024:6.1f}), {100 * change:+5.1f} % {'flat' if flat else 'GROWS'}"
        )
    print(
        f"\nsoak {'PASSED' if ok else 'FAILED'}: every run completed, each update exactly once, RSS flat within 10 % "
        "after warm-up"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())

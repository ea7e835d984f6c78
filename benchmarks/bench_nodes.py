"""Node-system benchmark: lockstep speed, rollout execution quality and cost,
and learning over ROS against the same learning without ROS.

Run: ``PYTHONPATH=. .venv/bin/python benchmarks/bench_nodes.py [--updates 8 --rollouts 6]``

Prints
1. the lockstep real-time factor of sim_bridge + both arm executors at the
   500 Hz control rate, the CPU time per control step of each process and the
   lockstep holds, with the arms alone and in the towel scene, for separate
   processes and for the composed robot (``symlearn up --composed``: the three
   nodes in one process; the CPU of its process and of each node's loop thread),
   alternated ``--repeats`` times in one run, with the medians against issue 12's
   targets (>= 6 arms alone, >= 4 towel scene);
2. for typical ProMP rollouts of ``path_plane`` (sampled like the learner
   samples them): the wall and sim time of a rollout (IK + approach +
   execution + reward), the end-effector tracking RMS / max error per arm;
3. a learning run over the node system (RSL on ``path_plane``) and the same
   run replayed without ROS (same demonstrations, ProMPs, surface, seed: the
   rollouts of iteration 0 are identical; the rewards then differ only by
   what the robot executes), both curves in one plot (``--out``);
4. with ``--idle-seconds N``: the CPU of each node process of an idle session
   (every node started, nothing sent) over N wall seconds after the sim's idle
   switch, paced (``idle_rate`` default) and unpaced, against the target of
   issue 12 (<= 5 % of one core in total); ``--idle-only`` skips 1-3;
5. with ``--main-job``: the main job (``symlearn main``, the paper's protocol;
   ``--main-quick`` its short one) one after the other with 1 robot, 2 robots
   and 2 composed robots (``make demo``), their wall times against the first
   one's and against issue 12's target for ``make demo``, and whether every
   rollout reward and final mean-policy reward equals the first run's, float
   for float; ``--main-only`` skips 1-4.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from symlearn_ros.client import record_demos, run_learning, system_params
from symlearn_ros.launcher import COMPOSED_LABEL, NodeSystem, use_ros_environment
from symlearn_ros.ros_domain import pick_domain_id

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from reliability_helpers import READY as NODE_READY


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process [s]."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


#: The processes whose CPU the lockstep measurement reports (those of them the system has).
LOCKSTEP_PROCESSES = ("sim_bridge", "left_arm_executor", "right_arm_executor", COMPOSED_LABEL)
#: The kernel names of the control loops' threads (:func:`symlearn_ros.nodes.common.name_os_thread`), by node.
LOOP_THREADS = {"sim_bridge": "sim_loop", "left_arm_executor": "left_control", "right_arm_executor": "right_control"}
#: The lockstep's variants: (``NodeSystem.composed``, ``NodeSystem.composed_over_dds``) by name.
LOCKSTEP_VARIANTS = {"separate": (False, False), "composed-dds": (True, True), "composed": (True, False)}
#: Issue 12's lockstep targets at 500 Hz: the real-time factor with the arms alone and in the towel scene.
LOCKSTEP_TARGETS = {"arms only": 6.0, "towel scene": 4.0}


def thread_cpu_seconds(pid: int, comm: str) -> float | None:
    """User + system CPU time [s] of the threads of process ``pid`` named ``comm`` (None if it has none)."""
    times = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            if (task / "comm").read_text().strip() == comm:
                fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
                times.append((int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK"))
        except OSError:
            pass  # the thread ended meanwhile
    return sum(times) if times else None


def holds(system: NodeSystem) -> int:
    """Lockstep holds (an arm's command missed ``command_timeout``) the sim bridge has logged so far."""
    label = COMPOSED_LABEL if system.composed else "sim_bridge"
    return Path(system.nodes[label].log_path).read_text(errors="replace").count("holding the last one")


def lockstep_cpu(system: NodeSystem) -> dict[str, float]:
    """CPU seconds so far of the lockstep's processes, their total (of several), and in a composed process each loop
    thread's
    (the in-process hand-off has the sim bridge's only: it runs the executors' control)."""
    out = {label: cpu_seconds(system.nodes[label].pid) for label in LOCKSTEP_PROCESSES if label in system.nodes}
    if len(out) > 1:
        out["total"] = sum(out.values())
    if system.composed:
        pid = system.nodes[COMPOSED_LABEL].pid
        for node, comm in LOOP_THREADS.items():
            seconds = thread_cpu_seconds(pid, comm)
            if seconds is not None:
                out[f"  {node} loop thread"] = seconds
    return out


def lockstep_speed(
    system: NodeSystem, client, label: str, seconds: float = 6.0, control_rate: float = 500.0
) -> tuple[float, dict[str, float]]:
    """Measure the lockstep while the arms hold still for ``seconds`` of wall time; print and return the real-time
    factor and the CPU per control step [us] of each process (and loop thread, :func:`lockstep_cpu`)."""
    client.sim_time(60)
    time.sleep(2.0)
    c0 = lockstep_cpu(system)
    h0, t0, w0 = holds(system), client.sim_time(), time.monotonic()
    time.sleep(seconds)
    t1, w1 = client.sim_time(), time.monotonic()
    c1 = lockstep_cpu(system)
    steps = (t1 - t0) * control_rate
    rtf = (t1 - t0) / (w1 - w0)
    per_step = {k: (c1[k] - c0[k]) / steps * 1e6 for k in c0}
    print(
        f"lockstep, {label}, both arms at {control_rate:.0f} Hz: real-time factor {rtf:.2f} "
        f"({steps / (w1 - w0):.0f} control steps/s), {holds(system) - h0} holds in {w1 - w0:.0f} s, "
        f"load {os.getloadavg()[0]:.2f}"
    )
    for k, us in per_step.items():
        print(f"  {k:30s} {us:6.0f} us CPU per control step")
    return rtf, per_step


def lockstep_comparison(tmp: Path, domain: int, repeats: int, arms_seconds: float, towel_seconds: float) -> None:
    """The lockstep at 500 Hz of each of :data:`LOCKSTEP_VARIANTS` (separate processes; the robot's sim bridge and
    executors in one process with the control path over DDS; the same with it in-process, ``symlearn up
    --composed``), alternated ``repeats`` times in one run; prints each measurement, then the medians against
    :data:`LOCKSTEP_TARGETS`."""
    from symlearn_ros.ros_client import RosClient

    results: dict[tuple[str, str], list[tuple[float, dict[str, float]]]] = {}
    for k in range(repeats):
        for variant, composed in LOCKSTEP_VARIANTS.items():
            folder = tmp / f"lockstep-{k}-{variant.split()[0]}"
            params = system_params(folder / "data")
            params["sim_bridge"]["idle_rate"] = 100000.0  # no idle pacing: the arms hold still while measured
            system = NodeSystem(domain, folder / "logs", params, composed=composed[0], composed_over_dds=composed[1])
            system.start()
            try:
                with RosClient("bench_nodes") as client:
                    scenes = [("arms only", "", arms_seconds)]
                    scenes += [("towel scene", "towel_fold", towel_seconds)] if towel_seconds > 0 else []
                    for scene, task, seconds in scenes:
                        reset_scene(client, task)
                        name = f"{variant}, {scene} (repeat {k + 1}/{repeats})"
                        results.setdefault((variant, scene), []).append(lockstep_speed(system, client, name, seconds))
            finally:
                system.stop()
    print(f"lockstep at 500 Hz, medians of {repeats} alternated repeats (load {os.getloadavg()[0]:.2f} now):")
    for (variant, scene), runs in results.items():
        rtf = float(np.median([r for r, _ in runs]))
        cpu = {key: float(np.median([c[key] for _, c in runs])) for key in runs[0][1]}
        target = LOCKSTEP_TARGETS[scene]
        verdict = "met" if rtf >= target else "missed"
        print(f"  {variant:12s} {scene:11s}: real-time factor {rtf:.2f} (target >= {target:g}: {verdict})")
        for key, us in cpu.items():
            print(f"    {key:30s} {us:6.0f} us CPU per control step")


#: A line each node logs once it is ready; the sim bridge's is its idle switch (the measurement starts there).
READY = {**NODE_READY, "sim_bridge": "idle: pacing the lockstep"}
#: Issue 12's target: an idle session's nodes together [% of one core].
IDLE_TARGET = 5.0


def idle_cpu(tmp: Path, domain: int | None, seconds: float, sim: dict, label: str) -> float:
    """Start every node (sim bridge parameters ``sim``), wait until all are ready and the sim went idle,
    then print each node's CPU over ``seconds`` of wall time [% of one core]; return the total."""
    folder = tmp / label.split()[0]
    system = NodeSystem(domain, folder / "logs", {**system_params(folder / "data"), "sim_bridge": sim})
    system.start()
    try:
        deadline = time.monotonic() + 180.0
        while not all(line in Path(system.nodes[k].log_path).read_text(errors="replace") for k, line in READY.items()):
            if system.dead() or time.monotonic() > deadline:
                raise RuntimeError(f"the idle session did not come up ({system.dead()} died)")
            time.sleep(0.5)
        c0, w0 = {k: cpu_seconds(n.pid) for k, n in system.nodes.items()}, time.monotonic()
        time.sleep(seconds)
        c1, w1 = {k: cpu_seconds(n.pid) for k, n in system.nodes.items()}, time.monotonic()
    finally:
        system.stop()
    shares = {k: 100.0 * (c1[k] - c0[k]) / (w1 - w0) for k in c0}
    total = sum(shares.values())
    verdict = "met" if total <= IDLE_TARGET else "missed"
    print(
        f"idle session, {label}, {w1 - w0:.0f} s: {total:.1f} % of a core in total "
        f"(target <= {IDLE_TARGET:g} %: {verdict})"
    )
    for k, share in shares.items():
        print(f"  {k:22s} {share:5.1f} %")
    return total


def reset_scene(client, task: str) -> None:
    """Reset the sim to ``task``'s default start (``"towel_fold"``: cloth stepped, Kinect images published)."""
    from symlearn_msgs.srv import ResetSim

    reset = client.call(ResetSim, "/sim_bridge/reset", ResetSim.Request(task=task), 30.0)
    if not reset.success:
        raise RuntimeError(reset.message)


def rollouts(client, n: int, seed: int) -> None:
    """Execute ``n`` sampled ProMP rollouts of path_plane and report quality and cost."""
    from symlearn_msgs.action import ExecuteRollout
    from symlearn_msgs.msg import CartesianRollout
    from symlearn_msgs.srv import EvaluateRollout
    from symlearn_ros.experiments.path_tasks import EXPLORATION, make_path_task
    from symlearn_ros.nodes.common import array_to_points, sec_to_time
    from symlearn_ros.promp import ProMP

    task = make_path_task("path_plane")
    left, right = task.demos(5, np.random.default_rng(seed))
    rng = np.random.default_rng(seed + 1)
    samples = {
        arm: ProMP(10, 0.02, min_variance=EXPLORATION).fit(d).sample(n, rng)
        for arm, d in (("left", left), ("right", right))
    }
    dt = task.duration / (task.n_steps - 1)
    walls, sims, errors = [], [], {"left": [], "right": []}
    import threading

    for k in range(n):
        w0, t0 = time.monotonic(), client.sim_time()
        start = sec_to_time(t0 + 2.0)
        results = {}

        def go(arm: str) -> None:
            goal = ExecuteRollout.Goal()
            goal.rollout = CartesianRollout(
                rollout_id=f"bench-{k}", arm=arm, start_time=start, dt=dt, positions=array_to_points(samples[arm][k])
            )
            results[arm] = client.send_goal(ExecuteRollout, f"/{arm}/arm_executor/execute_rollout", goal, timeout=300)[
                1
            ].result

        threads = [threading.Thread(target=go, args=(arm,)) for arm in ("left", "right")]
        [t.start() for t in threads]
        [t.join() for t in threads]
        reward = client.call(
            EvaluateRollout,
            "/reward_evaluator/evaluate",
            EvaluateRollout.Request(task="path_plane", left=results["left"], right=results["right"]),
        ).reward
        walls.append(time.monotonic() - w0)
        sims.append(client.sim_time() - t0)
        for arm in ("left", "right"):
            if results[arm].success:
                errors[arm].append((results[arm].rms_tracking_error, results[arm].max_tracking_error))
            else:
                print(f"  rollout {k}: {arm} arm aborted: {results[arm].message}")
        print(
            f"  rollout {k}: {walls[-1]:.2f} s wall for {sims[-1]:.2f} s sim (2 s approach + {task.duration:.0f} s "
            f"path), reward {reward.reward:.2f} ({reward.message})"
        )
    print(
        f"full rollout (IK + approach + execution + reward): median {np.median(walls):.2f} s wall, "
        f"{np.median(sims):.2f} s sim"
    )
    print(f"aborted rollouts: {sum(n - len(errors[arm]) for arm in errors)} arm rollouts of {2 * n}")
    for arm in ("left", "right"):
        e = np.array(errors[arm]) * 1e3
        if e.size:
            print(
                f"  {arm:5s} tracking error over {len(e)} rollouts: RMS median {np.median(e[:, 0]):.3f} mm (worst "
                f"{e[:, 0].max():.3f}), max {e[:, 1].max():.3f} mm (target RMS < 5 mm)"
            )


def learning_comparison(client, data: Path, out: Path, updates: int, n_rollouts: int, seed: int) -> None:
    """RSL on path_plane over the node system, and the same run replayed without ROS."""
    from symlearn_msgs.srv import LearningStatus, StartLearning
    from symlearn_ros.demos import DemoStore
    from symlearn_ros.experiments.path_tasks import make_path_task
    from symlearn_ros.report import plot_reward_curves
    from symlearn_ros.run import LearningRun, RunConfig, mean_ci95

    request = StartLearning.Request(
        strategy="RSL", task="path_plane", surface="plane", n_updates=updates, n_rollouts=n_rollouts, seed=seed
    )
    w0 = time.monotonic()
    _final, response = run_learning(client, request, timeout=7200, log=lambda m: print("  " + m))
    wall = time.monotonic() - w0
    status = client.call(LearningStatus, "/learner/status", LearningStatus.Request(run_id=response.run_id))
    node_state = json.loads((Path(status.run_dir) / "state.json").read_text())
    cfg = RunConfig(**node_state["config"])
    demos = DemoStore(data).load_task("path_plane", make_path_task("path_plane").n_steps)
    task = make_path_task("path_plane")
    with tempfile.TemporaryDirectory() as tmp:
        replay = LearningRun.create(Path(tmp) / "replay", cfg, demos, "replay")
        while not replay.finished:
            proposal = replay.propose()
            replay.complete(proposal, task.reward(proposal.left, proposal.right))
        replay_hist = replay.history
    node_hist = [h for h in node_state["history"]]
    curves = []
    for label, hist in (
        ("node system (executed)", [np.array(h["rewards"]) for h in node_hist]),
        ("ROS-free (commanded)", [np.array(h.rewards) for h in replay_hist]),
    ):
        stats = np.array([mean_ci95(r) for r in hist])
        curves.append((label, np.arange(len(hist)), stats[:, 0], stats[:, 1], stats[:, 2]))
    out.mkdir(parents=True, exist_ok=True)
    plot_reward_curves(curves, out / "node_vs_rosfree.png", "RSL on path_plane: node system vs ROS-free, same seed")
    print(f"learning over the node system: {updates} updates x {n_rollouts} rollouts in {wall / 60:.1f} min wall")
    print("  iteration   node mean reward   ROS-free mean reward   difference")
    for i, (a, b) in enumerate(zip(node_hist, replay_hist)):
        na, nb = float(np.mean(a["rewards"])), float(np.mean(b.rewards))
        print(f"  {i:9d}   {na:16.3f}   {nb:20.3f}   {na - nb:+10.3f}")
    print(f"  plot: {out / 'node_vs_rosfree.png'}")


#: The main job's variants: (name, extra arguments of ``symlearn main``); the first is the baseline.
MAIN_VARIANTS = (
    ("1 robot", ["--robots", "1"]),
    ("2 robots", ["--robots", "2"]),
    ("2 robots composed (make demo)", ["--robots", "2", "--composed"]),
)
#: Issue 12's target for ``make demo`` with the paper's full protocol [s]: the 4.1 min of the short protocol then.
MAIN_TARGET = 246.0


def main_job_rewards(out: Path) -> dict[str, tuple[list[list[float]], float]]:
    """Every iteration's rollout rewards and the final mean-policy reward of each run of a main job's folder."""
    runs = {}
    for state_file in sorted((out / "data" / "runs").glob("*/state.json")):
        state = json.loads(state_file.read_text(encoding="utf-8"))
        strategy = state["run_id"].split("-")[1]
        runs[strategy] = ([h["rewards"] for h in state["history"]], state["final_mean"]["reward"])
    return runs


def main_job_comparison(quick: bool, seed: int, timeout: float) -> None:
    """Run ``symlearn main`` for each of :data:`MAIN_VARIANTS`, one after the other; print wall times and ratios
    against the first, and whether the rewards equal the first run's. A run that fails or exceeds ``timeout``
    wall seconds is reported and skipped (``subprocess.run`` kills it; its nodes end with it: parent-death
    signal)."""
    symlearn = [sys.executable, "-m", "symlearn_ros.cli", "main", "--seed", str(seed)] + (["--quick"] if quick else [])
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, extra in MAIN_VARIANTS:
            out = Path(tmp) / name.split(" (")[0].replace(" ", "_")
            load = os.getloadavg()[0]
            tic = time.monotonic()
            try:
                done = subprocess.run(symlearn + extra + ["--out", str(out)], capture_output=True, timeout=timeout)
                ok, why = done.returncode == 0, f"exit {done.returncode}: {done.stderr.decode()[-300:]}"
            except subprocess.TimeoutExpired:
                ok, why = False, f"killed after {timeout:g} s"
            wall = time.monotonic() - tic
            print(f"  {name}: {wall:.0f} s (load {load:.1f} -> {os.getloadavg()[0]:.1f})" + ("" if ok else f", {why}"))
            results.append((name, wall, main_job_rewards(out) if ok else None))
    base_name, base_wall, base = results[0]
    print(f"the main job ({'--quick' if quick else 'the paper protocol, 5 updates x 12 rollouts'}), seed {seed}:")
    for name, wall, runs in results:
        if runs is None or base is None:
            same = "not compared (a run failed)"
        elif name == base_name:
            same = f"the baseline: {sum(len(r) for h, _ in runs.values() for r in h)} rollout rewards"
        else:
            same = f"{'the same' if runs == base else 'NOT the same'} rollout and final rewards as {base_name}"
        print(f"  {name:32s} {wall:7.0f} s  {wall / base_wall:5.2f}x {base_name}'s  {same}")
    if not quick:
        composed = results[-1][1]
        verdict = "met" if composed <= MAIN_TARGET else "MISSED"
        print(f"  make demo's target (issue 12): <= {MAIN_TARGET:.0f} s with the full protocol: {verdict}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rollouts-only", type=int, default=4, help="sampled rollouts for the execution figures")
    parser.add_argument("--updates", type=int, default=8, help="updates of the learning comparison (0 skips it)")
    parser.add_argument("--rollouts", type=int, default=6, help="rollouts per update of the learning comparison")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--towel-seconds", type=float, default=30.0, help="lockstep measurement in the towel scene (0 skips it)"
    )
    parser.add_argument("--arms-seconds", type=float, default=10.0, help="lockstep measurement with the arms alone")
    parser.add_argument(
        "--repeats", type=int, default=3, help="alternated repeats of the separate and the composed lockstep (0 skips)"
    )
    parser.add_argument("--lockstep-only", action="store_true", help="only the lockstep comparison")
    parser.add_argument("--composed", action="store_true", help="rollouts and learning with the composed robot")
    parser.add_argument("--out", default="benchmarks/out", help="folder of the comparison plot")
    parser.add_argument("--idle-seconds", type=float, default=0.0, help="idle-session CPU measurement (0 skips it)")
    parser.add_argument("--idle-only", action="store_true", help="only the idle-session measurement")
    parser.add_argument("--domain-id", type=int, default=None, help="ROS domain of the nodes (default: a free one)")
    parser.add_argument("--main-job", action="store_true", help="the main job with 1, 2 and 2 composed robots")
    parser.add_argument("--main-quick", action="store_true", help="the main job's short protocol (--quick)")
    parser.add_argument("--main-only", action="store_true", help="only the main-job comparison")
    parser.add_argument("--main-timeout", type=float, default=3600.0, help="longest wall time of one main job [s]")
    args = parser.parse_args()
    if args.main_job or args.main_only:
        print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
        main_job_comparison(args.main_quick, args.seed, args.main_timeout)
        if args.main_only:
            return 0
    domain = pick_domain_id() if args.domain_id is None else args.domain_id
    use_ros_environment(domain)  # this process's client joins the nodes' domain and transport
    print(f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    if args.idle_seconds > 0:
        with tempfile.TemporaryDirectory() as tmp:
            idle_cpu(Path(tmp), domain, args.idle_seconds, {}, "paced (idle_rate default)")
            idle_cpu(Path(tmp), domain, args.idle_seconds, {"idle_rate": 100000.0}, "unpaced (idle_rate 100000)")
        print(f"load average after the idle sessions: {os.getloadavg()[0]:.2f}")
        if args.idle_only:
            return 0
    if args.repeats > 0:
        with tempfile.TemporaryDirectory() as tmp:
            lockstep_comparison(Path(tmp), domain, args.repeats, args.arms_seconds, args.towel_seconds)
        if args.lockstep_only:
            return 0
    from symlearn_ros.ros_client import RosClient

    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "data"
        system = NodeSystem(domain, Path(tmp) / "logs", system_params(data), composed=args.composed)
        system.start()
        try:
            with RosClient("bench_nodes") as client:
                rollouts(client, args.rollouts_only, args.seed)
                if args.updates > 0:
                    record_demos(client, "path_plane", 5, seed=args.seed, log=lambda _m: None)
                    learning_comparison(client, data, Path(args.out), args.updates, args.rollouts, args.seed)
        finally:
            system.stop()
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

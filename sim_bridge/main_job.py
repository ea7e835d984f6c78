"""README's main job: towel folding end to end through the node system.

``symlearn main`` brings up every node on a private ROS domain (localhost
only), lets the scripted teacher fold the towel a few times while the demo
recorder records, learns with RSL and then with DL (for comparison) through
the start-learning service, and writes a report folder: ``report.md`` with
the table next to the paper's Table II, reward curves with 95 % CIs, the
towel strip (start, after update 1, final) per strategy, the fold check of
each final mean policy, and each run's own report. It prints where the
report is. ``--quick`` runs a short protocol (for a smoke test); ``--robots N`` runs
the rollouts on N simulated robots (the teacher demonstrates on robot0).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from importlib import resources
from pathlib import Path

import cv2
import numpy as np

from symlearn_ros import towel_fold
from symlearn_ros.client import record_demos, run_learning, system_params
from symlearn_ros.launcher import NodeSystem, use_ros_environment
from symlearn_ros.markdown import markdown_table
from symlearn_ros.report import plot_reward_curves
from symlearn_ros.robot_names import robot_name, robot_namespaces
from symlearn_ros.run import mean_ci95

#: Protocols: (demonstrations, updates, rollouts per update, rollouts reused). FULL is Table II's (5 updates of 12
#: rollouts reusing 12, the paper's towel protocol) with one seed, so the report's table is comparable with the
#: paper's row for row; until 2026-12-24 it was cut to 3 updates of 10 to fit 10 minutes on 2 cores, which left
#: too few updates to tell learning from START's spread. The same protocol over several seeds is
#: ``symlearn experiment table2`` (ROS-free, the same task and scoring).
FULL = (5, towel_fold.UPDATES, towel_fold.ROLLOUTS, towel_fold.REUSE)
QUICK = (3, 2, 4, 4)
STRATEGIES = ("RSL", "DL")
#: Longest wait [s] for a node's service at start between two checks that no node exited.
START_CHECK_PERIOD = 1.0
#: How long the lockstep sim waits for a late command before it holds the arm [s, wall]: a hold makes
#: a run depend on the machine's load, and on a loaded 2-core machine an executor can be descheduled
#: for more than the node's default 0.5 s. Same seed, same table needs no hold; an executor that died
#: has its arm held after this long.
COMMAND_TIMEOUT = 10.0
#: Relative tolerance of the folded towel's sides against A_r, B_r (the issue's "within 10 %").
SIDE_TOLERANCE = 0.10


class Progress:
    """Prints one line per step with the elapsed wall time."""

    def __init__(self) -> None:
        self.t0 = time.monotonic()

    def __call__(self, text: str) -> None:
        print(f"[{time.monotonic() - self.t0:6.1f} s] {text}", flush=True)


def _wait_for_services(client, system: NodeSystem, timeout: float = 120.0, robots: tuple[str, ...] = ("",)) -> None:
    """Wait until every node's service the main job calls is available, and fail early if a node exits first.

    Each service is waited for with its client's ``wait_for_service``, at most :data:`START_CHECK_PERIOD` at a
    time: between two waits the nodes are checked for one that exited (its log tail is the error). Each robot's
    (``robots``: their namespaces) are waited for.
    """
    from std_srvs.srv import Trigger

    from symlearn_msgs.srv import EvaluateRollout, ResetSim, StartLearning

    services = {"/learner/start_learning": StartLearning, "/demo_recorder/start": Trigger}
    for robot in robots:
        services[robot_name(robot, "/sim_bridge/reset")] = ResetSim
        services[robot_name(robot, "/reward_evaluator/evaluate")] = EvaluateRollout
    deadline = time.monotonic() + timeout
    for name, srv_type in services.items():
        probe = client.node.create_client(srv_type, name)
        try:
            while not probe.wait_for_service(timeout_sec=min(START_CHECK_PERIOD, deadline - time.monotonic())):
                dead = system.dead()
                if dead:
                    tails = "\n".join(system.log_tail(d) for d in dead)
                    raise RuntimeError(f"{', '.join(dead)} exited at start:\n{tails}")
                if time.monotonic() >= deadline:
                    raise RuntimeError(f"service {name} did not come up within {timeout:.0f} s")
        finally:
            client.node.destroy_client(probe)


def flat_towel_slope() -> float:
    """Wrinkle indicator (mean depth slope) of the flat, unfolded towel as the Kinect sees it."""
    from sim_bridge.camera import KINECT_DEPTH_NOISE, KINECT_DROPOUT, VirtualKinect
    from sim_bridge.towel_scene import TowelScene
    from symlearn_ros.perception.towel_reward import r_wrinkle, segment_towel

    camera = VirtualKinect(rng=np.random.default_rng(0), depth_noise=KINECT_DEPTH_NOISE, dropout=KINECT_DROPOUT)
    scene = TowelScene(np.random.default_rng(0), camera=camera)
    rgb, depth = scene.render()
    return -r_wrinkle(depth, segment_towel(rgb), camera.K, wrinkle_weight=1.0)


def _strip(images: dict[str, list[tuple[str, Path | None]]], path: Path) -> Path:
    """One row per strategy of towel images (start, after update 1, final)."""
    import matplotlib.pyplot as plt

    rows = list(images)
    cols = max(len(v) for v in images.values())
    fig, axes = plt.subplots(len(rows), cols, figsize=(3.2 * cols, 2.6 * len(rows)), squeeze=False)
    for r, name in enumerate(rows):
        for c, (label, img_path) in enumerate(images[name]):
            ax = axes[r][c]
            ax.axis("off")
            if img_path is not None and img_path.is_file():
                img = cv2.cvtColor(cv2.imread(str(img_path)), cv2.COLOR_BGR2RGB)
                h, w = img.shape[:2]
                ax.imshow(img[h // 5 : 4 * h // 5, w // 5 : 4 * w // 5])
            ax.set_title(f"{name}: {label}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _rollout_cell(rewards: np.ndarray) -> str:
    """Mean ± std of an iteration's executed rollouts, and how many were not executed (NaN: refused or failed)."""
    done = rewards[np.isfinite(rewards)]
    if done.size == 0:
        return f"none of {rewards.size} executed"
    cell = f"{done.mean():.2f} ± {done.std():.2f}"
    return cell + (f" ({rewards.size - done.size} of {rewards.size} not executed)" if done.size < rewards.size else "")


def learning_check(history: list[dict]) -> dict:
    """Whether a run learned: its last iteration's rollouts against START's.

    Parameters
    ----------
    history : list of dict
        The run's iterations (state.json ``history``: ``rewards``, NaN where not executed).

    Returns
    -------
    dict
        ``start``, ``start_half_width`` (of the 95 % CI of START's mean), ``end``, ``gain`` (end - start),
        ``learned`` (the gain exceeds the half-width), ``worst_not_executed`` (the largest share of an
        iteration's rollouts not executed) and ``executed_ok`` (at most 1 in 10 in every iteration).
    """
    start, low, _ = mean_ci95(np.array(history[0]["rewards"], dtype=float))
    end = mean_ci95(np.array(history[-1]["rewards"], dtype=float))[0]
    missing = max(float(np.mean(~np.isfinite(np.array(h["rewards"], dtype=float)))) for h in history)
    return {
        "start": start,
        "start_half_width": start - low,
        "end": end,
        "gain": end - start,
        "learned": bool(end - start > start - low),
        "worst_not_executed": missing,
        "executed_ok": missing <= 0.1,
    }


def write_report(out: Path, runs: dict[str, Path], seconds: float, protocol: tuple[int, int, int, int]) -> Path:
    """The main job's report: table vs the paper, curves, strip, videos of the final folds, fold check."""
    states = {name: json.loads((d / "state.json").read_text()) for name, d in runs.items()}
    _plot_rewards(states, out / "rewards.png")
    rollouts = out / "data" / "rollouts"
    _strip(_strip_images(states, rollouts), out / "towel_strip.png")
    d, updates, rollouts_n, reuse = protocol
    lines = [
        "# Towel folding through the node system (main job)",
        "",
        f"Simulated dual-arm Baxter, {d} kinesthetic demonstrations by the scripted teacher, ProMPs with M = 15, h = "
        "0.0167, "
        f"{updates} updates of {rollouts_n} rollouts reusing the previous {reuse}, one seed; wall time "
        f"{seconds / 60:.1f} min.",
        "Rewards are R = R_acc + R_shape + R_wrinkle (eqs. 11-12) from the roof Kinect; 0 is best. "
        "Ours: mean ± std over the executed rollouts of each iteration (the paper's statistic over its rollouts); "
        "a rollout is not executed when an executor refuses its path (joint limits, workspace, IK) or fails it.",
        "",
        *_results_table(states),
        "",
        "![rewards](rewards.png)",
        "",
        *_learning_section(states),
        "",
        "## Towel (start, after update 1, final mean policy)",
        "",
        "![strip](towel_strip.png)",
        "",
        "Videos of the roof camera during each final mean-policy rollout (from its start to the scoring frame, in "
        "sim time): "
        + ", ".join(
            f"[{name}](data/rollouts/{states[name]['run_id']}-final-mean.mp4)"
            for name in runs
            if (rollouts / f"{states[name]['run_id']}-final-mean.mp4").is_file()
        ),
        "",
        *_fold_section(states),
        "",
        "## Runs",
        "",
    ]
    lines += [f"- {name}: [{runs[name].name}](data/runs/{runs[name].name}/report.md)" for name in runs]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def _results_table(states: dict[str, dict]) -> list[str]:
    """Each strategy's row (its rollouts per iteration, :func:`_rollout_cell`) and the paper's Table II row."""
    paper = json.loads(resources.files("symlearn_ros").joinpath("data/paper_tables.json").read_text())["table2"][
        "towel_fold"
    ]
    n_it = max(len(s["history"]) for s in states.values())
    header = ["", "START"] + [f"{k} update{'s' if k > 1 else ''}" for k in range(1, n_it)]
    rows = []
    for name, state in states.items():
        rows.append([f"{name} ours"] + [_rollout_cell(np.array(r["rewards"], dtype=float)) for r in state["history"]])
        if name in paper:
            rows.append(
                [f"{name} paper"]
                + [f"{m:.2f} ± {s:.2f}" for m, s in zip(paper[name]["mean"][:n_it], paper[name]["std"][:n_it])]
            )
    return markdown_table(header, rows)


def _plot_rewards(states: dict[str, dict], path: Path) -> None:
    """Each strategy's mean rollout reward per iteration and its 95 % CI."""
    curves = []
    for name, state in states.items():
        stats = np.array([mean_ci95(np.array(r["rewards"])) for r in state["history"]])
        curves.append((name, np.arange(len(stats)), stats[:, 0], stats[:, 1], stats[:, 2]))
    plot_reward_curves(curves, path, "towel_fold over the node system (mean and 95% CI of the rollouts)")


def _strip_images(states: dict[str, dict], rollouts: Path) -> dict[str, list[tuple[str, Path | None]]]:
    """The towel images of :func:`_strip` per strategy: start, after update 1, final mean policy."""
    images = {}
    for name, state in states.items():
        rid = state["run_id"]
        starts = sorted(rollouts.glob(f"{rid}-i0000-r*_before.png"))
        firsts = sorted(rollouts.glob(f"{rid}-i0001-r*_after.png"))  # the first executed rollout of the iteration
        images[name] = [
            ("start", starts[0] if starts else None),
            (
                f"after update 1 (rollout {firsts[0].stem.split('-r')[-1].split('_')[0]})"
                if firsts
                else "after update 1",
                firsts[0] if firsts else None,
            ),
            ("final mean policy", rollouts / f"{rid}-final-mean_after.png"),
        ]
    return images


def _learning_section(states: dict[str, dict]) -> list[str]:
    """ "Did it learn?": :func:`learning_check` of each strategy's run."""
    return [
        "## Did it learn? (the last iteration's rollouts against START's)",
        "",
        *markdown_table(
            ["strategy", "START (95 % CI half-width)", "last iteration", "gain", "learned", "worst share not executed"],
            [
                [
                    name,
                    f"{c['start']:.2f} (± {c['start_half_width']:.2f})",
                    f"{c['end']:.2f}",
                    f"{c['gain']:+.2f}",
                    "yes" if c["learned"] else "**no**",
                    f"{100 * c['worst_not_executed']:.0f} %",
                ]
                for name, c in ((n, learning_check(st["history"])) for n, st in states.items())
            ],
        ),
        "",
        "*learned*: the last iteration's mean rollout reward is above START's by more than the half-width of START's "
        "95 % "
        "confidence interval.",
    ]


def _fold_section(states: dict[str, dict]) -> list[str]:
    """ "Is the learned fold a fold?": each final mean policy's rectangle and wrinkle slope against the references."""
    from symlearn_ros.perception.towel_reward import A_REF, B_REF

    flat = flat_towel_slope()
    fold_rows = []
    for name, state in states.items():
        final = state.get("final_mean") or {}
        if not final.get("success"):
            fold_rows.append([name, "rollout failed", "", "", "", ""])
            continue
        m = final["metrics"]
        sides_ok = (
            abs(m["side_a"] - A_REF) <= SIDE_TOLERANCE * A_REF and abs(m["side_b"] - B_REF) <= SIDE_TOLERANCE * B_REF
        )
        fold_rows.append(
            [
                name,
                f"{final['reward']:.3f}",
                f"{m['side_a']:.3f} x {m['side_b']:.3f}",
                "yes" if sides_ok else "no",
                f"{m['wrinkle_slope']:.4f}",
                f"{m['fill_ratio']:.3f}",
            ]
        )
    header = [
        "strategy",
        "final mean-policy reward",
        "rectangle A x B [m]",
        "within 10 %",
        "wrinkle slope",
        "fill ratio",
    ]
    return [
        f"## Is the learned fold a fold? (reference A_r x B_r = {A_REF:.2f} x {B_REF:.2f} m, tolerance "
        f"{SIDE_TOLERANCE:.0%}; "
        f"flat unfolded towel's wrinkle slope {flat:.4f})",
        "",
        *markdown_table(header, fold_rows),
    ]


def run(args: argparse.Namespace) -> int:
    """Run the main job; returns the exit code."""
    log = Progress()
    protocol = QUICK if args.quick else FULL
    n_demos, updates, rollouts, reuse = protocol
    out = Path(args.out or Path("symlearn_data") / f"main-{time.strftime('%Y%m%d-%H%M%S')}").resolve()
    data = out / "data"
    if (data / "demos").exists() and any((data / "demos").iterdir()):
        # The learner takes every demonstration of the task in its data folder: an earlier job's would join these.
        print(
            f"main job refused: {out} already holds demonstrations of an earlier job ({data / 'demos'}); give a "
            "new --out, or remove that folder",
            file=sys.stderr,
        )
        return 2
    params = system_params(data)
    params["sim_bridge"].update(
        task="towel_fold",
        seed=args.seed,
        control_rate=towel_fold.CONTROL_RATE,
        physics_substeps=towel_fold.PHYSICS_SUBSTEPS,
        command_timeout=COMMAND_TIMEOUT,
    )
    robots = tuple(robot_namespaces(getattr(args, "robots", 1)))
    system = NodeSystem(None, out / "logs", params, robots=len(robots), composed=getattr(args, "composed", False))
    domain = system.reserve()
    use_ros_environment(domain)  # this process's client joins the nodes' domain and transport
    log(f"starting {len(system.nodes)} nodes on ROS_DOMAIN_ID={domain} (localhost only); logs in {out / 'logs'}")
    system.start()
    runs: dict[str, Path] = {}
    from symlearn_msgs.srv import LearningStatus, StartLearning
    from symlearn_ros.ros_client import RosClient, RosError

    try:
        with RosClient("symlearn_main") as client:
            _wait_for_services(client, system, robots=robots)
            log(f"nodes up; the teacher folds the towel {n_demos} times while the recorder records")
            record_demos(client, "towel_fold", n_demos, seed=args.seed, log=log, robot=robots[0])
            for strategy in STRATEGIES:
                log(f"learning with {strategy}: {updates} updates x {rollouts} rollouts, reusing {reuse}")
                request = StartLearning.Request(
                    strategy=strategy,
                    task="towel_fold",
                    surface="plane",
                    n_updates=updates,
                    n_rollouts=rollouts,
                    n_reuse=reuse,
                    seed=args.seed,
                )
                final, response = run_learning(client, request, timeout=3600.0, log=log, robots=robots)
                status = client.call(LearningStatus, "/learner/status", LearningStatus.Request(run_id=response.run_id))
                runs[strategy] = Path(status.run_dir)
                if final.state != final.STATE_COMPLETED:
                    raise RosError(f"{strategy} run ended as {final.state}: {final.message}")
    except (RosError, RuntimeError) as exc:
        print(f"main job failed: {exc}", file=sys.stderr)
        return 1
    finally:
        system.stop()
    report = write_report(out, runs, time.monotonic() - log.t0, protocol)
    log(f"done. Report: {report}")
    return 0

"""Reports of learning runs: markdown plus plots (ROS-free).

:func:`write_run_report` writes into a run folder ``report.md``,
``rewards.png`` (mean reward and 95 % CI per update, Figs. 8-9 style, the
cost ``-R`` on a log scale) and ``trajectories.png`` (demonstrations and the
mean policy of both arms, with the symmetry surface's trace).
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from symlearn_ros.markdown import markdown_table
from symlearn_ros.storage import write_bytes_atomic
from symlearn_ros.surfaces import Plane, Surface


def _save(fig: plt.Figure, path: Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return write_bytes_atomic(path, buf.getvalue())


def plot_reward_curves(
    curves: Sequence[tuple[str, np.ndarray, np.ndarray, np.ndarray, np.ndarray]], path: Path, title: str
) -> Path:
    """Mean reward with its 95 % CI band per update, one curve per label.

    Parameters
    ----------
    curves : sequence of (label, update (n,), mean (n,), low (n,), high (n,))
        Rewards are negative (0 best); the plot shows the cost ``-R`` on a log axis, the
        band's lower edge clipped at 1 % of the mean.
    path : Path
        PNG to write.
    """
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for label, x, mean, low, high in curves:
        cost = np.maximum(-np.asarray(mean), 1e-9)
        line = ax.plot(x, cost, marker="o", ms=3, label=label)[0]
        # On the log axis the band's lower edge is clipped at 1 % of the mean (as in the Table I/II plots).
        ax.fill_between(
            x,
            np.maximum(-np.asarray(high), 0.01 * cost),
            np.maximum(-np.asarray(low), cost),
            color=line.get_color(),
            alpha=0.2,
        )
    ax.set_yscale("log")
    ax.set_xlabel("policy update")
    ax.set_ylabel("-reward (log scale; lower is better)")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    return _save(fig, path)


def plot_trajectories(
    demos_left: np.ndarray,
    demos_right: np.ndarray,
    mean_left: np.ndarray,
    mean_right: np.ndarray,
    surface: Surface | None,
    path: Path,
    title: str,
) -> Path:
    """Top (x-y) and front (y-z) views of demonstrations and mean policy trajectories [m]."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    for ax, (i, j), names in zip(axes, ((1, 0), (1, 2)), (("y [m]", "x [m]"), ("y [m]", "z [m]"))):
        for d in demos_left:
            ax.plot(d[:, i], d[:, j], color="tab:blue", alpha=0.25, lw=0.8)
        for d in demos_right:
            ax.plot(d[:, i], d[:, j], color="tab:red", alpha=0.25, lw=0.8)
        ax.plot(mean_left[:, i], mean_left[:, j], color="tab:blue", lw=2, label="left arm (policy mean)")
        ax.plot(mean_right[:, i], mean_right[:, j], color="tab:red", lw=2, label="right arm (policy mean)")
        mid = 0.5 * (mean_left + mean_right)
        ax.plot(mid[:, i], mid[:, j], color="k", ls="--", lw=1, label="midpoint")
        if isinstance(surface, Plane):
            c = mid.mean(axis=0)
            n = surface.normal
            p = c - (n @ c + surface.offset) * n
            d = np.cross(n, np.eye(3)[3 - i - j]) if abs(n[3 - i - j]) < 0.99 else np.eye(3)[i]
            seg = p + np.outer([-0.3, 0.3], d / max(np.linalg.norm(d), 1e-9))
            ax.plot(seg[:, i], seg[:, j], color="tab:green", lw=1.5, label="symmetry plane")
        ax.set_xlabel(names[0])
        ax.set_ylabel(names[1])
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        ax.invert_xaxis()  # y to the left, as seen from behind the robot
    axes[0].legend(fontsize=7, loc="best")
    fig.suptitle(title)
    return _save(fig, path)


def write_run_report(run, demos, extra: str = "") -> Path:
    """Write ``report.md`` and its plots into the run folder.

    Parameters
    ----------
    run : symlearn_ros.run.LearningRun
    demos : symlearn_ros.demos.TaskDemos
        The demonstrations the run learned from (for the trajectory plot).
    extra : str
        Markdown appended at the end (e.g. rollout images).

    Returns
    -------
    Path
        The report file.
    """
    _plot_run(run, demos)
    rows = [
        [
            h.update_index,
            len(h.rewards),
            f"{h.mean_reward:.4g}",
            f"[{h.ci95_low:.4g}, {h.ci95_high:.4g}]",
            len(h.failed),
            f"{h.kl:.3g}",
        ]
        for h in run.history
    ]
    lines = [
        *_run_summary(run),
        "",
        "## Rewards per update (0 is best)",
        "",
        *markdown_table(["update", "rollouts", "mean reward", "95% CI", "failed", "KL(new||old)"], rows),
        "",
        "![rewards](rewards.png)",
        "",
        "![trajectories](trajectories.png)",
        "",
        extra,
    ]
    return write_bytes_atomic(run.run_dir / "report.md", "\n".join(lines).encode())


def _plot_run(run, demos) -> None:
    """``rewards.png`` and ``trajectories.png`` of a run report (see :func:`write_run_report`)."""
    cfg = run.config
    history = run.history
    x = np.array([h.update_index for h in history])
    mean = np.array([h.mean_reward for h in history])
    low = np.array([h.ci95_low for h in history])
    high = np.array([h.ci95_high for h in history])
    plot_reward_curves(
        [(cfg.strategy, x, mean, low, high)],
        run.run_dir / "rewards.png",
        f"{cfg.task}: {cfg.strategy} over the node system",
    )
    mean_left, mean_right = run.strategy.mean_trajectories()
    plot_trajectories(
        demos.left,
        demos.right,
        mean_left,
        mean_right,
        run.surface(),
        run.run_dir / "trajectories.png",
        f"{cfg.task}: demos and final mean policy",
    )


def _run_summary(run) -> list[str]:
    """The title and the list of a run report: settings, status, demonstrations, surface, final mean policy."""
    cfg = run.config
    surface = run.state["surface"]
    lines = [
        f"# Learning run `{run.run_id}`",
        "",
        f"- task **{cfg.task}**, strategy **{cfg.strategy}**, {cfg.n_updates} updates x {cfg.n_rollouts} rollouts, "
        f"{cfg.n_reuse} reused, REPS epsilon {cfg.epsilon:g}, seed {cfg.seed}; {run.state['n_params']} policy "
        "parameters",
        f"- status: **{run.state['status']}** {run.state.get('message', '')}",
        f"- demonstrations: {', '.join(run.state['demos'])}"
        + (f" (skipped: {'; '.join(run.state['demo_problems'])})" if run.state["demo_problems"] else ""),
        f"- symmetry surface: {surface['kind']} — {surface['how']}",
        f"- surface before and after refinement: {run.surface_summary()}",
    ]
    if "kl" in surface:
        lines.append(
            "- KL(ProMP2 || ProMP1^s) per candidate: " + ", ".join(f"{k} {v:.4g}" for k, v in surface["kl"].items())
        )
    if run.surface() is not None:
        lines.append(f"- final mean surface parameters: {np.round(run.surface().params, 4).tolist()}")
    final = run.state.get("final_mean")
    if final:
        if final.get("success"):
            terms = ", ".join(f"{k} {v:.4g}" for k, v in final["terms"].items())
            metrics = ", ".join(f"{k} {v:.4g}" for k, v in final["metrics"].items() if k != "frame_time")
            lines.append(
                f"- final mean policy (executed once, no exploration): reward **{final['reward']:.4g}** ({terms}); "
                f"{metrics}"
            )
        else:
            lines.append("- final mean policy: its rollout failed (see the learner log)")
    return lines

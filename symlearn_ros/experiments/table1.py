"""The simulation study of Section V-A (Table I, Figs. 7-8) plus an anti-symmetric valve task.

Scenarios (``table1.json`` keys): ``{plane,sphere,cylinder,valve}_{known,unknown}``.
A scenario fits the ProMPs (``M = 10``, ``h = 0.02``) to ``--demos`` synthetic
demonstrations of its task (the same demonstrations for every seed, as the
paper's START column with "± 0.0" implies), estimates the symmetry ``rho_0``
and its parameter covariance (:func:`~symlearn_ros.estimation.estimate_surface`),
and learns with DL and SL ("known": the true surface is ``rho_0``) or DL and
RSL ("unknown": the true surface is a random rigid displacement of ``rho_0``,
:func:`~symlearn_ros.experiments.path_tasks.perturb_surface`, drawn per seed
and shared by both methods).

Reported values are the reward of the *mean policy* (no exploration) after
``k`` updates, mean ± sample standard deviation over the seeds; the mean
reward of the rollouts is stored too.

Every (scenario, method) pair is one job that learns all seeds at once (a
strategy with ``n_runs = seeds``); jobs run on ``--workers`` processes. Every
random stream comes from ``numpy.random.SeedSequence([seed, stream, ...])``,
so the results depend on ``--seed`` only, not on the number of workers.

Command line::

    python -m symlearn_ros.experiments.table1 --out runs/table1 [--scenarios plane_known ...]
        [--seeds 10] [--updates 500] [--rollouts 10] [--workers 2]

writes ``table1.json`` (DESIGN.md §6 schema), ``table1.md`` (ours next to the
paper's) and PNG plots (``rewards_<scenario>.png`` in the style of Fig. 8,
``trajectories_<scenario>.png`` in the style of Fig. 7, ``rewards_all.png``).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import queue
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from importlib import resources
from pathlib import Path

import numpy as np
from scipy import stats

from symlearn_ros.experiments.path_tasks import (
    EXPLORATION,
    REWARDS,
    PathTask,
    make_path_task,
    outward_normal,
    perturb_surface,
    project_onto,
)
from symlearn_ros.estimation import estimate_surface
from symlearn_ros.learning import DEFAULT_EPSILON, DEFAULT_REUSE, make_strategy
from symlearn_ros.promp import ProMP
from symlearn_ros.reps import DEFAULT_COV_SHARE, check_cov_share, check_epsilon
from symlearn_ros.surfaces import Surface
from symlearn_ros.validation import positive_float, positive_int

#: Scenario key → (task name, surface known).
SCENARIOS: dict[str, tuple[str, bool]] = {
    "plane_known": ("path_plane", True),
    "plane_unknown": ("path_plane", False),
    "sphere_known": ("path_sphere", True),
    "sphere_unknown": ("path_sphere", False),
    "cylinder_known": ("path_cylinder", True),
    "cylinder_unknown": ("path_cylinder", False),
    "valve_known": ("valve", True),
    "valve_unknown": ("valve", False),
}
#: Methods compared in known / unknown scenarios (Table I).
METHODS = {True: ("DL", "SL"), False: ("DL", "RSL")}
#: Updates at which Table I reports the rewards.
AT = (0, 10, 50, 100, 200, 500)
#: Independent random streams of the study (first entry after the root seed).
DEMO_STREAM, PERTURB_STREAM, LEARN_STREAM = 1, 2, 3
#: Updates between two progress messages of a job.
PROGRESS_EVERY = 10
#: Exploration variance added to the fitted ProMPs' weight covariance [m²]
#: (``ProMP(min_variance=...)``): 2 cm standard deviation per weight.
DEFAULT_EXPLORATION = EXPLORATION


@dataclass(frozen=True)
class Config:
    """Settings of one study (see :func:`add_arguments` for their meaning)."""

    scenarios: tuple[str, ...] = tuple(SCENARIOS)
    seeds: int = 10
    updates: int = 500
    rollouts: int = 10
    epsilon: float = DEFAULT_EPSILON
    reuse: int = DEFAULT_REUSE
    cov_share: float = DEFAULT_COV_SHARE
    n_basis: int = 10
    width: float = 0.02
    n_steps: int = 100
    demos: int = 5
    exploration: float = DEFAULT_EXPLORATION
    seed: int = 0

    def __post_init__(self) -> None:
        unknown = [s for s in self.scenarios if s not in SCENARIOS]
        if unknown or not self.scenarios:
            raise ValueError(f"scenarios must be a non-empty subset of {list(SCENARIOS)}, got {list(self.scenarios)}")
        positive_int(self.seeds, "seeds", minimum=2)
        positive_int(self.updates, "updates")
        positive_int(self.rollouts, "rollouts")
        check_epsilon(self.epsilon)
        positive_int(self.reuse, "reuse", minimum=0)
        check_cov_share(self.cov_share)
        positive_int(self.n_basis, "n_basis", minimum=2)
        positive_float(self.width, "width")
        positive_int(self.n_steps, "n_steps", minimum=2)
        positive_int(self.demos, "demos", minimum=2)
        positive_float(self.exploration, "exploration")
        positive_int(self.seed, "seed", minimum=0)

    @property
    def at(self) -> list[int]:
        """The Table I update counts that this run reaches."""
        return [a for a in AT if a <= self.updates]

    def jobs(self) -> list[tuple[str, str]]:
        """All (scenario, method) pairs, in table order."""
        return [(key, method) for key in self.scenarios for method in METHODS[SCENARIOS[key][1]]]


def _rng(config: Config, *keys: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([config.seed, *keys]))


@dataclass(frozen=True)
class Scenario:
    """A scenario set up for learning.

    Attributes
    ----------
    key : str
    task : PathTask
        The task with its design surface (demonstrations come from it).
    left_demos, right_demos : numpy.ndarray, shape (K, N_t, 3)
    promp_left, promp_right : ProMP
        Fitted to the demonstrations (with the exploration variance).
    surface : Surface
        Estimate ``rho_0``.
    surface_cov : numpy.ndarray, shape (P, P)
        Covariance of the estimate's parameters.
    tasks : list of PathTask
        The task of every seed, with its true surface.
    """

    key: str
    task: PathTask
    left_demos: np.ndarray
    right_demos: np.ndarray
    promp_left: ProMP
    promp_right: ProMP
    surface: Surface
    surface_cov: np.ndarray
    tasks: list[PathTask]


def build_scenario(config: Config, key: str) -> Scenario:
    """Demonstrations, ProMPs, estimate and per-seed true surfaces of a scenario (deterministic)."""
    name, known = SCENARIOS[key]
    task_index = list(dict.fromkeys(t for t, _ in SCENARIOS.values())).index(name)
    task = make_path_task(name, n_steps=config.n_steps)
    left, right = task.demos(config.demos, _rng(config, DEMO_STREAM, task_index))
    fit = {"n_basis": config.n_basis, "width": config.width, "min_variance": config.exploration}
    promp_left, promp_right = ProMP(**fit).fit(left), ProMP(**fit).fit(right)
    surface, surface_cov = estimate_surface(task.surface_kind, left, right)
    if known:
        tasks = [task.with_surface(surface)] * config.seeds
    else:
        tasks = [
            task.with_surface(perturb_surface(surface, task.anchor, _rng(config, PERTURB_STREAM, task_index, i)))
            for i in range(config.seeds)
        ]
    return Scenario(key, task, left, right, promp_left, promp_right, surface, surface_cov, tasks)


@dataclass(frozen=True)
class JobResult:
    """Learning curves of one (scenario, method) pair over all seeds.

    Attributes
    ----------
    policy : numpy.ndarray, shape (updates + 1, seeds)
        Mean-policy reward before the first update (START) and after every update.
    rollout : numpy.ndarray, shape (updates, seeds)
        Row ``k``: mean reward of the rollouts drawn from the policy after ``k`` updates.
    start_left, start_right, final_left, final_right : numpy.ndarray, shape (N_t, 3)
        Mean-policy trajectories of seed 0 at START and after the last update.
    seconds : float
        Wall time of the learning loop (proposals, rewards, updates).
    n_params : int
        Dimension of the searched parameter vector.
    """

    key: str
    method: str
    policy: np.ndarray
    rollout: np.ndarray
    start_left: np.ndarray
    start_right: np.ndarray
    final_left: np.ndarray
    final_right: np.ndarray
    seconds: float
    n_params: int


_PROGRESS: "mp.Queue[int] | None" = None


def _init_worker(progress: "mp.Queue[int] | None") -> None:
    global _PROGRESS
    _PROGRESS = progress


def run_job(config: Config, key: str, method: str) -> JobResult:
    """Learn one method on one scenario for all seeds (deterministic given ``config``)."""
    scenario = build_scenario(config, key)
    method_index = ("DL", "SL", "RSL").index(method)
    scenario_index = list(SCENARIOS).index(key)
    strategy = make_strategy(
        method,
        scenario.promp_left,
        scenario.promp_right,
        scenario.surface,
        scenario.surface_cov,
        epsilon=config.epsilon,
        reuse=config.reuse,
        cov_share=config.cov_share,
        n_steps=config.n_steps,
        n_runs=config.seeds,
    )
    rngs = [_rng(config, LEARN_STREAM, scenario_index, method_index, i) for i in range(config.seeds)]
    reward = REWARDS[scenario.task.objective]
    n_targets = len(scenario.task.targets)
    targets = [np.stack([t.targets[j] for t in scenario.tasks]) for j in range(n_targets)]  # (B, N_t, 3) each
    per_rollout = [t[:, None] for t in targets]  # (B, 1, N_t, 3)
    policy = np.empty((config.updates + 1, config.seeds))
    rollout = np.empty((config.updates, config.seeds))
    start_left, start_right = strategy.mean_trajectories_batch()
    policy[0] = reward(start_left, start_right, *targets)
    tic = time.perf_counter()
    for k in range(config.updates):
        proposal = strategy.propose_batch(config.rollouts, rngs)
        rewards = reward(proposal.left, proposal.right, *per_rollout)
        strategy.update_batch(proposal, rewards)
        rollout[k] = rewards.mean(axis=1)
        policy[k + 1] = reward(*strategy.mean_trajectories_batch(), *targets)
        if _PROGRESS is not None and (k + 1) % PROGRESS_EVERY == 0:
            _PROGRESS.put(PROGRESS_EVERY)
    seconds = time.perf_counter() - tic
    if _PROGRESS is not None and config.updates % PROGRESS_EVERY:
        _PROGRESS.put(config.updates % PROGRESS_EVERY)
    final_left, final_right = strategy.mean_trajectories_batch()
    return JobResult(
        key, method, policy, rollout, start_left[0], start_right[0], final_left[0], final_right[0], seconds, strategy.n_params
    )


def run_study(config: Config, workers: int = 2, progress: bool = True) -> list[JobResult]:
    """Run every job of the study on ``workers`` processes (1: in this process).

    Returns
    -------
    list of JobResult
        In the order of :meth:`Config.jobs`.
    """
    n_workers = positive_int(workers, "workers")
    jobs = config.jobs()
    bar = _progress_bar(len(jobs) * config.updates, progress)
    if n_workers == 1:
        _init_worker(None)
        results = []
        for key, method in jobs:
            results.append(run_job(config, key, method))
            bar.update(config.updates)
        bar.close()
        return results
    ctx = mp.get_context("spawn")
    messages: "mp.Queue[int]" = ctx.Queue()
    # One BLAS thread per worker: the workers already use the cores.
    saved = {k: os.environ.get(k) for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    os.environ.update({k: "1" for k in saved})
    try:
        with ProcessPoolExecutor(min(n_workers, len(jobs)), mp_context=ctx, initializer=_init_worker, initargs=(messages,)) as pool:
            futures = [pool.submit(run_job, config, key, method) for key, method in jobs]
            while not all(f.done() for f in futures):
                try:
                    bar.update(messages.get(timeout=0.1))
                except queue.Empty:
                    pass
            results = [f.result() for f in futures]
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    bar.n = bar.total
    bar.close()
    return results


def _progress_bar(total: int, enabled: bool):  # noqa: ANN202 - tqdm type
    from tqdm import tqdm

    return tqdm(total=total, desc="table1", unit="upd", disable=not enabled, file=sys.stderr)


# ------------------------------------------------------------------ results
def load_paper_tables() -> dict:
    """Tables I and II of the paper as printed (``symlearn_ros/data/paper_tables.json``)."""
    text = resources.files("symlearn_ros").joinpath("data/paper_tables.json").read_text(encoding="utf-8")
    return json.loads(text)


def _summary(result: JobResult, at: list[int]) -> dict:
    policy, rollout = result.policy, result.rollout
    std = lambda a: np.std(a, axis=-1, ddof=1)  # noqa: E731 - sample std over seeds
    # Rollouts drawn after k updates (row k); after the last update none are drawn: use the last batch.
    rows = [min(a, rollout.shape[0] - 1) for a in at]
    return {
        "at": at,
        "mean": policy[at].mean(axis=1).tolist(),
        "std": std(policy[at]).tolist(),
        "curve_mean": policy.mean(axis=1).tolist(),
        "curve_std": std(policy).tolist(),
        "rollout_mean": rollout[rows].mean(axis=1).tolist(),
        "rollout_std": std(rollout[rows]).tolist(),
        "n_params": result.n_params,
        "seconds": result.seconds,
    }


def _first_sustained_lead(a: np.ndarray, b: np.ndarray, hold: int) -> int | None:
    """First update k >= 1 from which mean curve ``a`` stays above ``b`` for ``hold`` updates (or to the end)."""
    better = a > b
    for k in range(1, a.size):
        if better[k : k + hold].all():
            return k
    return None


def evaluate_claims(results: dict[str, dict[str, JobResult]], updates: int) -> dict[str, dict]:
    """The paper's qualitative claims, scenario by scenario.

    For every scenario, with ``sym`` = SL (known) or RSL (unknown):

    * ``early_updates``: the updates checked (1 .. min(150, updates));
    * ``sym_ahead_fraction``: fraction of them where sym's mean reward is above DL's;
    * ``welch_p``: one-sided Welch t-test p-values of "sym better than DL" at
      10, 50, 100 updates (where reached);
    * ``dl_overtakes_at``: first update from which DL's mean stays above sym's
      for 10 % of the run (None: never);
    * ``final_difference``: mean(sym) - mean(DL) after the last update and its
      two-sided Welch p-value.
    """
    out = {}
    hold = max(1, updates // 10)
    for key, methods in results.items():
        sym = "SL" if SCENARIOS[key][1] else "RSL"
        a, b = methods[sym].policy, methods["DL"].policy
        early = np.arange(1, min(150, updates) + 1)
        ma, mb = a.mean(axis=1), b.mean(axis=1)
        welch = {}
        for k in (10, 50, 100):
            if k <= updates:
                welch[str(k)] = float(stats.ttest_ind(a[k], b[k], equal_var=False, alternative="greater").pvalue)
        overtake = _first_sustained_lead(mb, ma, hold)
        out[key] = {
            "symmetric": sym,
            "early_updates": [int(early[0]), int(early[-1])],
            "sym_ahead_fraction": float(np.mean(ma[early] > mb[early])),
            "welch_p": welch,
            "dl_overtakes_at": overtake,
            "final_difference": float(ma[-1] - mb[-1]),
            "final_p": float(stats.ttest_ind(a[-1], b[-1], equal_var=False).pvalue),
        }
    return out


def build_json(config: Config, results: list[JobResult], claims: dict[str, dict]) -> dict:
    """The ``table1.json`` document (DESIGN.md §6 schema, plus ``settings`` and ``claims``)."""
    at = config.at
    scenarios: dict[str, dict] = {}
    for r in results:
        scenarios.setdefault(r.key, {})[r.method] = _summary(r, at)
    paper = load_paper_tables()["table1"]
    settings = asdict(config)
    settings["scenarios"] = list(config.scenarios)
    return {
        "protocol": {
            "n_basis": config.n_basis,
            "width": config.width,
            "updates": config.updates,
            "rollouts": config.rollouts,
            "seeds": config.seeds,
        },
        "settings": settings,
        "scenarios": scenarios,
        "paper": {k: v for k, v in paper.items() if k in scenarios},
        "claims": claims,
    }


def _fmt(mean: float, std: float) -> str:
    scale = max(abs(mean), 1e-12)
    digits = 1 if scale >= 10 else 2 if scale >= 1 else 3 if scale >= 0.1 else 4
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


def build_markdown(doc: dict, total_seconds: float) -> str:
    """``table1.md``: our table next to the paper's and the claims."""
    proto = doc["protocol"]
    at = next(iter(next(iter(doc["scenarios"].values())).values()))["at"]
    header = ["scenario", "method", "source"] + ["START" if a == 0 else f"{a} updates" for a in at]
    lines = [
        "# Table I: reward while learning to follow a path with the end-effectors' midpoint",
        "",
        f"Mean-policy reward (eq. 10, 0 is best), mean ± std over {proto['seeds']} seeds; "
        f"ProMPs M = {proto['n_basis']}, h = {proto['width']}; {proto['updates']} updates × {proto['rollouts']} rollouts; "
        f"REPS epsilon = {doc['settings']['epsilon']}, reuse = {doc['settings']['reuse']}. "
        "`paper` rows: Table I as printed (the valve rows are ours only).",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
    ]
    for key, methods in doc["scenarios"].items():
        for method, res in methods.items():
            lines.append("| " + " | ".join([key, method, "ours"] + [_fmt(m, s) for m, s in zip(res["mean"], res["std"])]) + " |")
            paper = doc["paper"].get(key, {}).get(method)
            if paper is not None:
                cells = [_fmt(m, s) for a, m, s in zip(paper["at"], paper["mean"], paper["std"]) if a in at]
                lines.append("| " + " | ".join([key, method, "paper"] + cells) + " |")
    lines += ["", "## The paper's qualitative claims on our study", ""]
    lines += [
        "| scenario | sym | sym ahead of DL in updates 1-150 | p(sym > DL) at 10 / 50 / 100 | DL overtakes from update | final sym − DL (p) |",
        "|---|---|---|---|---|---|",
    ]
    for key, c in doc["claims"].items():
        pvals = " / ".join(f"{p:.2g}" for p in c["welch_p"].values())
        over = "never" if c["dl_overtakes_at"] is None else str(c["dl_overtakes_at"])
        lines.append(
            f"| {key} | {c['symmetric']} | {100 * c['sym_ahead_fraction']:.0f} % | {pvals} | {over} | "
            f"{c['final_difference']:+.3g} ({c['final_p']:.2g}) |"
        )
    lines += [
        "",
        "*sym ahead*: share of the updates 1-150 where the symmetric method's mean reward is above DL's; "
        "*p*: one-sided Welch t-test of \"sym better than DL\" over the seeds; *DL overtakes from*: first update "
        "from which DL's mean stays above sym's for 10 % of the run (\"never\": it does not); *final*: difference "
        "of the means after the last update and its two-sided Welch p-value.",
        "",
        "Plots: `rewards_<scenario>.png` (Fig. 8 style: −R on a log scale, mean and 95 % CI of the mean over the "
        "seeds, lower edge clipped at 1 % of the mean; dots: the paper's Table I, ± std), "
        "`trajectories_<scenario>.png` (Fig. 7 style: both arms of seed 0 at START and after learning, the "
        "midpoint, the reference and the true surface), `rewards_all.png`.",
        "",
        f"Total wall time: {total_seconds:.1f} s.",
        "",
    ]
    return "\n".join(lines)


# -------------------------------------------------------------------- plots
def _ci95(values: np.ndarray) -> np.ndarray:
    n = values.shape[1]
    return stats.t.ppf(0.975, n - 1) * values.std(axis=1, ddof=1) / np.sqrt(n)


COLORS = {"DL": "tab:blue", "SL": "tab:red", "RSL": "tab:green"}


def _plot_rewards(ax, key: str, methods: dict[str, JobResult], paper: dict) -> None:  # noqa: ANN001
    for method, r in methods.items():
        cost = -r.policy  # > 0: log scale
        mean, ci = cost.mean(axis=1), _ci95(cost)
        x = np.arange(cost.shape[0])
        ax.plot(x, mean, color=COLORS[method], label=f"{method} ({r.n_params} params)")
        # 95 % CI of the mean over seeds; on the log axis its lower edge is clipped at 1 % of the mean.
        ax.fill_between(x, np.maximum(mean - ci, 0.01 * mean), mean + ci, color=COLORS[method], alpha=0.25, lw=0)
        if method in paper:
            p = paper[method]
            ax.errorbar(p["at"], -np.asarray(p["mean"]), yerr=p["std"], fmt="o", ms=3, color=COLORS[method], alpha=0.6, label=f"{method} paper")
    ax.set_yscale("log")
    ax.set_title(key)
    ax.set_xlabel("updates")
    ax.set_ylabel("−R (log scale)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)


def _surface_patch(task: PathTask, half: float = 0.25, n: int = 15) -> np.ndarray | None:
    """Grid (n, n, 3) of the true surface around the task's anchor (None for composed planes)."""
    if task.surface_kind == "composed":
        return None
    nu = project_onto(task.surface, task.anchor)
    normal = outward_normal(task.surface, nu)
    u = np.array([1.0, 0.0, 0.0]) - normal[0] * normal
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    g = np.linspace(-half, half, n)
    pts = nu + g[:, None, None] * u + g[None, :, None] * v
    return project_onto(task.surface, pts)


def _plot_trajectories(fig, key: str, scenario: Scenario, methods: dict[str, JobResult]) -> None:  # noqa: ANN001
    task = scenario.tasks[0]
    patch = _surface_patch(task)
    for i, (method, r) in enumerate(methods.items()):
        ax = fig.add_subplot(1, len(methods), i + 1, projection="3d")
        if patch is not None:
            ax.plot_wireframe(patch[..., 0], patch[..., 1], patch[..., 2], color="0.7", lw=0.4)
        ax.plot(*r.start_left.T, color="tab:blue", lw=0.8, ls=":", label="left, START")
        ax.plot(*r.start_right.T, color="tab:red", lw=0.8, ls=":", label="right, START")
        ax.plot(*r.final_left.T, color="tab:blue", lw=2, label="left (ProMP$_1$)")
        ax.plot(*r.final_right.T, color="tab:red", lw=2, label="right" + (" (ProMP$_1^s$)" if method != "DL" else " (ProMP$_2$)"))
        if task.reference_right is None:
            ax.plot(*(0.5 * (r.final_left + r.final_right)).T, color="tab:green", lw=1.5, label="midpoint")
            ax.plot(*task.reference.T, color="k", ls="--", lw=1.2, label="reference")
        else:
            ax.plot(*task.reference.T, color="k", ls="--", lw=1.2, label="grip targets")
            ax.plot(*task.reference_right.T, color="k", ls="--", lw=1.2)
        ax.set_title(f"{key}: {method} after {r.policy.shape[0] - 1} updates (seed 0)", fontsize=9)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        ax.view_init(elev=20, azim=-60)
        ax.set_box_aspect(np.ptp(np.concatenate([r.final_left, r.final_right, r.start_left, r.start_right]), axis=0) + 0.05)
        if i == 0:
            ax.legend(fontsize=6, loc="upper left")


def write_plots(out: Path, config: Config, grouped: dict[str, dict[str, JobResult]], paper: dict) -> list[Path]:
    """Reward curves (Fig. 8 style) and trajectories (Fig. 7 style) as PNG files."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    n = len(grouped)
    cols = min(4, n)
    rows = int(np.ceil(n / cols))
    fig_all, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.4 * rows), squeeze=False)
    for ax, (key, methods) in zip(axes.flat, grouped.items()):
        _plot_rewards(ax, key, methods, paper.get(key, {}))
        fig, single = plt.subplots(figsize=(6, 4))
        _plot_rewards(single, key, methods, paper.get(key, {}))
        fig.tight_layout()
        path = out / f"rewards_{key}.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        written.append(path)
        fig = plt.figure(figsize=(11, 5))
        _plot_trajectories(fig, key, build_scenario(config, key), methods)
        fig.tight_layout()
        path = out / f"trajectories_{key}.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        written.append(path)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    fig_all.tight_layout()
    path = out / "rewards_all.png"
    fig_all.savefig(path, dpi=110)
    plt.close(fig_all)
    written.append(path)
    return written


# ---------------------------------------------------------------------- CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``symlearn experiment table1``."""
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), choices=list(SCENARIOS), metavar="SCENARIO",
                        help=f"scenarios to run (default: all of {', '.join(SCENARIOS)})")
    parser.add_argument("--seeds", type=int, default=10, help="independent runs per method (default 10)")
    parser.add_argument("--updates", type=int, default=500, help="REPS updates per run (default 500)")
    parser.add_argument("--rollouts", type=int, default=10, help="rollouts per update (default 10)")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--epsilon", type=float, default=DEFAULT_EPSILON, help=f"REPS KL bound per update (default {DEFAULT_EPSILON})")
    parser.add_argument("--reuse", type=int, default=DEFAULT_REUSE, help=f"rollouts of the previous update reused (default {DEFAULT_REUSE})")
    parser.add_argument("--cov-share", type=float, default=DEFAULT_COV_SHARE, help=f"share of epsilon for the covariance (default {DEFAULT_COV_SHARE})")
    parser.add_argument("--demos", type=int, default=5, help="synthetic demonstrations per task (default 5)")
    parser.add_argument("--exploration", type=float, default=DEFAULT_EXPLORATION,
                        help=f"variance added to the ProMP weight covariance [m^2] (default {DEFAULT_EXPLORATION})")
    parser.add_argument("--seed", type=int, default=0, help="root seed of all random streams (default 0)")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def config_from_args(args: argparse.Namespace) -> Config:
    """The :class:`Config` of parsed arguments."""
    return Config(
        scenarios=tuple(args.scenarios),
        seeds=args.seeds,
        updates=args.updates,
        rollouts=args.rollouts,
        epsilon=args.epsilon,
        reuse=args.reuse,
        cov_share=args.cov_share,
        demos=args.demos,
        exploration=args.exploration,
        seed=args.seed,
    )


def run(args: argparse.Namespace) -> int:
    """Run the study of parsed arguments and write the outputs; 0 on success, 2 on bad options."""
    try:
        config = config_from_args(args)
        positive_int(args.workers, "workers")
    except ValueError as exc:
        print(f"symlearn experiment table1: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tic = time.perf_counter()
    results = run_study(config, workers=args.workers, progress=not args.quiet)
    grouped: dict[str, dict[str, JobResult]] = {}
    for r in results:
        grouped.setdefault(r.key, {})[r.method] = r
    claims = evaluate_claims(grouped, config.updates)
    doc = build_json(config, results, claims)
    learn_seconds = time.perf_counter() - tic
    (out / "table1.json").write_text(json.dumps(doc, indent=1), encoding="utf-8")
    if not args.no_plots:
        write_plots(out, config, grouped, doc["paper"])
    total = time.perf_counter() - tic
    (out / "table1.md").write_text(build_markdown(doc, total), encoding="utf-8")
    print(f"table1: {len(results)} runs × {config.seeds} seeds in {learn_seconds:.1f} s (with outputs {total:.1f} s); results in {out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m symlearn_ros.experiments.table1``."""
    parser = argparse.ArgumentParser(prog="python -m symlearn_ros.experiments.table1", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())

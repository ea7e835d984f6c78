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
import multiprocessing as mp
import queue
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from symlearn_ros.experiments import study
from symlearn_ros.experiments.path_tasks import (
    EXPLORATION,
    REWARDS,
    PathTask,
    make_path_task,
    outward_normal,
    perturb_surface,
    project_onto,
)
from symlearn_ros.experiments.study import COLORS, Setup, load_paper_tables, seeded_rng
from symlearn_ros.learning import DEFAULT_EPSILON, DEFAULT_REUSE, make_strategy
from symlearn_ros.reps import DEFAULT_COV_SHARE
from symlearn_ros.validation import positive_int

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
        study.check_settings(self)

    @property
    def at(self) -> list[int]:
        """The Table I update counts that this run reaches."""
        return [a for a in AT if a <= self.updates]

    def jobs(self) -> list[tuple[str, str]]:
        """All (scenario, method) pairs, in table order."""
        return [(key, method) for key in self.scenarios for method in METHODS[SCENARIOS[key][1]]]


@dataclass(frozen=True)
class Scenario(Setup):
    """A scenario set up for learning.

    Its :class:`~symlearn_ros.experiments.study.Setup` attributes (the
    demonstrations, the ProMPs fitted to them and the estimate ``rho_0``)
    come from the task's design surface; in addition:

    Attributes
    ----------
    key : str
    task : PathTask
        The task with its design surface (demonstrations come from it).
    tasks : list of PathTask
        The task of every seed, with its true surface.
    """

    key: str
    task: PathTask
    tasks: list[PathTask]


def build_scenario(config: Config, key: str) -> Scenario:
    """Demonstrations, ProMPs, estimate and per-seed true surfaces of a scenario (deterministic)."""
    name, known = SCENARIOS[key]
    task_index = list(dict.fromkeys(t for t, _ in SCENARIOS.values())).index(name)
    task = make_path_task(name, n_steps=config.n_steps)
    left, right = task.demos(config.demos, seeded_rng(config.seed, DEMO_STREAM, task_index))
    setup = study.fit_setup(left, right, task.surface_kind, n_basis=config.n_basis, width=config.width, exploration=config.exploration)
    if known:
        tasks = [task.with_surface(setup.surface)] * config.seeds
    else:
        tasks = [
            task.with_surface(perturb_surface(setup.surface, task.anchor, seeded_rng(config.seed, PERTURB_STREAM, task_index, i)))
            for i in range(config.seeds)
        ]
    return Scenario(**vars(setup), key=key, task=task, tasks=tasks)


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
    rngs = [seeded_rng(config.seed, LEARN_STREAM, scenario_index, method_index, i) for i in range(config.seeds)]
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
    """Run every job of the study on ``workers`` spawned processes.

    Every job runs in a worker with one BLAS thread, also when ``workers`` is 1: a multi-threaded BLAS
    rounds some products differently (measured here: 1e-15 relative differences that REPS then carries),
    so results computed in the caller's process would depend on its thread settings.

    Returns
    -------
    list of JobResult
        In the order of :meth:`Config.jobs`.
    """
    n_workers = positive_int(workers, "workers")
    jobs = config.jobs()
    bar = study.progress_bar(len(jobs) * config.updates, "table1", "upd", progress)
    messages: "mp.Queue[int]" = mp.get_context("spawn").Queue()
    with study.one_blas_thread(), study.process_pool(min(n_workers, len(jobs)), _init_worker, (messages,)) as pool:
        futures = [pool.submit(run_job, config, key, method) for key, method in jobs]
        while not all(f.done() for f in futures):
            try:
                bar.update(messages.get(timeout=0.1))
            except queue.Empty:
                pass
        results = [f.result() for f in futures]
    bar.n = bar.total
    bar.close()
    return results


# ------------------------------------------------------------------ results
def _summary(result: JobResult, at: list[int]) -> dict:
    rollout = result.rollout
    # Rollouts drawn after k updates (row k); after the last update none are drawn: use the last batch.
    rows = [min(a, rollout.shape[0] - 1) for a in at]
    return {
        **study.curve_summary(result.policy, at),
        "rollout_mean": rollout[rows].mean(axis=1).tolist(),
        "rollout_std": study.sample_std(rollout[rows]).tolist(),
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
                welch[str(k)] = study.welch_p(a[k], b[k])
        overtake = _first_sustained_lead(mb, ma, hold)
        out[key] = {
            "symmetric": sym,
            "early_updates": [int(early[0]), int(early[-1])],
            "sym_ahead_fraction": float(np.mean(ma[early] > mb[early])),
            "welch_p": welch,
            "dl_overtakes_at": overtake,
            "final_difference": float(ma[-1] - mb[-1]),
            "final_p": study.welch_p(a[-1], b[-1], "two-sided"),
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
        "protocol": study.protocol(config),
        "settings": settings,
        "scenarios": scenarios,
        "paper": {k: v for k, v in paper.items() if k in scenarios},
        "claims": claims,
    }


def build_markdown(doc: dict, total_seconds: float) -> str:
    """``table1.md``: our table next to the paper's and the claims."""
    proto = doc["protocol"]
    at = next(iter(next(iter(doc["scenarios"].values())).values()))["at"]
    header = ["scenario", "method", "source"] + [study.iteration_label(a) for a in at]
    lines = [
        "# Table I: reward while learning to follow a path with the end-effectors' midpoint",
        "",
        f"Mean-policy reward (eq. 10, 0 is best), mean ± std over {proto['seeds']} seeds; "
        f"ProMPs M = {proto['n_basis']}, h = {proto['width']}; {proto['updates']} updates × {proto['rollouts']} rollouts; "
        f"REPS epsilon = {doc['settings']['epsilon']}, reuse = {doc['settings']['reuse']}. "
        "`paper` rows: Table I as printed (the valve rows are ours only).",
        "",
        *study.markdown_head(header),
    ]
    for key, methods in doc["scenarios"].items():
        for method, res in methods.items():
            lines += study.comparison_rows([key, method], res, doc["paper"].get(key, {}).get(method), at)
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
    ]
    lines += study.markdown_footer(
        "Plots: `rewards_<scenario>.png` (Fig. 8 style: −R on a log scale, mean and 95 % CI of the mean over the "
        "seeds, lower edge clipped at 1 % of the mean; dots: the paper's Table I, ± std), "
        "`trajectories_<scenario>.png` (Fig. 7 style: both arms of seed 0 at START and after learning, the "
        "midpoint, the reference and the true surface), `rewards_all.png`.",
        total_seconds,
    )
    return "\n".join(lines)


# -------------------------------------------------------------------- plots
def _plot_rewards(ax, key: str, methods: dict[str, JobResult], paper: dict) -> None:  # noqa: ANN001
    for method, r in methods.items():
        study.plot_cost_band(ax, r.policy, COLORS[method], f"{method} ({r.n_params} params)")
        if method in paper:
            study.plot_paper_points(ax, paper[method], COLORS[method], f"{method} paper", fmt="o")
    ax.set_title(key)
    study.finish_cost_axes(ax, "updates")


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
    plt = study.pyplot()
    written = []
    n = len(grouped)
    cols = min(4, n)
    rows = int(np.ceil(n / cols))
    fig_all, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.4 * rows), squeeze=False)
    for ax, (key, methods) in zip(axes.flat, grouped.items()):
        _plot_rewards(ax, key, methods, paper.get(key, {}))
        fig, single = plt.subplots(figsize=(6, 4))
        _plot_rewards(single, key, methods, paper.get(key, {}))
        written.append(study.save_figure(fig, out / f"rewards_{key}.png", 120))
        fig = plt.figure(figsize=(11, 5))
        _plot_trajectories(fig, key, build_scenario(config, key), methods)
        written.append(study.save_figure(fig, out / f"trajectories_{key}.png", 120))
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    written.append(study.save_figure(fig_all, out / "rewards_all.png", 110))
    return written


# ---------------------------------------------------------------------- CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``symlearn experiment table1``."""
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), choices=list(SCENARIOS), metavar="SCENARIO",
                        help=f"scenarios to run (default: all of {', '.join(SCENARIOS)})")
    study.add_study_arguments(parser, Config, demos_help="synthetic demonstrations per task", plots_help="skip the PNG plots")


def config_from_args(args: argparse.Namespace) -> Config:
    """The :class:`Config` of parsed arguments."""
    return study.build_config(Config, args, scenarios=tuple(args.scenarios))


def _learn(config: Config, workers: int, progress: bool) -> study.StudyOutput:
    """Run the study and evaluate it (:func:`run`)."""
    tic = time.perf_counter()
    results = run_study(config, workers=workers, progress=progress)
    grouped: dict[str, dict[str, JobResult]] = {}
    for r in results:
        grouped.setdefault(r.key, {})[r.method] = r
    doc = build_json(config, results, evaluate_claims(grouped, config.updates))
    return study.StudyOutput(
        doc,
        lambda out: write_plots(out, config, grouped, doc["paper"]),
        f"{len(results)} runs × {config.seeds} seeds in {time.perf_counter() - tic:.1f} s",
    )


#: ``symlearn experiment table1`` and ``python -m symlearn_ros.experiments.table1``.
COMMAND = study.StudyCommand("table1", __doc__.splitlines()[0], add_arguments, config_from_args, _learn, build_markdown)
run = COMMAND.run
main = COMMAND.main


if __name__ == "__main__":
    sys.exit(main())

"""The simulation study of Section V-A (Table I, Figs. 7-8) plus an anti-symmetric valve task.

Scenarios (``table1.json`` keys): ``{plane,sphere,cylinder,valve}_{known,unknown}``.
A scenario fits the ProMPs (``M = 10``, ``h = 0.02``) to ``--demos`` synthetic
demonstrations of its task (the same for every seed, as the paper's START
column with "± 0.0" implies), estimates the symmetry and its covariance and
refines it within the estimate's trust region into ``rho_0``
(:func:`~symlearn_ros.experiments.study.fit_setup`; ``--no-refine`` skips
it) into ``rho_0``, and learns with DL and SL ("known": the true surface is
``rho_0``) or DL and RSL ("unknown": the true surface is a random rigid
displacement of ``rho_0``,
:func:`~symlearn_ros.experiments.path_tasks.perturb_surface`, drawn per seed
and shared by both methods), with each REPS M-step of ``--m-steps``
(:data:`~symlearn_ros.reps.M_STEPS`) on the same random streams. Reported
values are the reward of the *mean policy* (no exploration) after ``k``
updates, mean ± sample standard deviation over the seeds.

Every (scenario, method, M-step) triple is one job that learns all seeds at
once (``n_runs = seeds``); the setups and the jobs run on ``--workers``
processes or as the tasks of a Ray cluster (``--ray ADDRESS``,
:mod:`~symlearn_ros.experiments.ray_jobs`), each worker learning its group of
jobs in lockstep (:func:`run_jobs`). Every random stream comes from
``numpy.random.SeedSequence([seed, stream, ...])`` and a job's arithmetic
does not depend on the jobs it runs with, so the results depend on
``--seed`` only.

Run ``python -m symlearn_ros.experiments.table1 --out runs/table1`` (``--help``
for the options); what it writes (``table1.json`` with the docs/design.md §7
schema, ``table1.md``, the plots): docs/learning.md
("``symlearn_ros/experiments/table1.py``: command line and output").
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import queue
import sys
import time
from collections.abc import Sequence
from concurrent.futures import FIRST_COMPLETED, wait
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
from symlearn_ros.learning import DEFAULT_EPSILON, DEFAULT_REUSE, make_strategy, update_batches
from symlearn_ros.markdown import markdown_table
from symlearn_ros.reps import DEFAULT_COV_SHARE, M_STEPS, check_m_step, load_kernels
from symlearn_ros.surfaces import surface_from_params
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
#: Tasks of the scenarios, in order (a task's index keys its demonstrations' stream).
TASKS = tuple(dict.fromkeys(task for task, _ in SCENARIOS.values()))
#: Methods compared in known / unknown scenarios (Table I).
METHODS = {True: ("DL", "SL"), False: ("DL", "RSL")}
#: Line style of each M-step in the reward plots.
M_STEP_STYLES = {"kl_split": "-", "weighted_ml": "--"}
#: Margins of a scenario's reward plot (fixed: ``tight_layout`` took a third of the plots' time).
REWARDS_MARGINS = {"left": 0.11, "right": 0.98, "bottom": 0.12, "top": 0.93}
#: Significance level at which table1.md says whether a claim holds.
ALPHA = 0.05
#: Updates at which Table I reports the rewards.
AT = (0, 10, 50, 100, 200, 500)
#: Independent random streams of the study (first entry after the root seed).
DEMO_STREAM, PERTURB_STREAM, LEARN_STREAM = 1, 2, 3
#: Updates between two progress messages of a job.
PROGRESS_EVERY = 10
#: Updates whose exploration noise a job draws at once (:meth:`_JobRun.normals`; the same numbers).
DRAW_CHUNK = 50
#: Exploration variance added to the fitted ProMPs' weight covariance [m²]
#: (``ProMP(min_variance=...)``): 2 cm standard deviation per weight.
DEFAULT_EXPLORATION = EXPLORATION


@dataclass(frozen=True)
class Config:
    """Settings of one study (see :func:`add_arguments` for their meaning)."""

    scenarios: tuple[str, ...] = tuple(SCENARIOS)
    m_steps: tuple[str, ...] = M_STEPS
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
    refine: bool = True

    def __post_init__(self) -> None:
        unknown = [s for s in self.scenarios if s not in SCENARIOS]
        if unknown or not self.scenarios:
            raise ValueError(f"scenarios must be a non-empty subset of {list(SCENARIOS)}, got {list(self.scenarios)}")
        if not self.m_steps or len(set(self.m_steps)) != len(self.m_steps):
            raise ValueError(f"m_steps must be distinct names of {list(M_STEPS)}, got {list(self.m_steps)}")
        for m in self.m_steps:
            check_m_step(m)
        study.check_settings(self)

    @property
    def at(self) -> list[int]:
        """The Table I update counts that this run reaches."""
        return [a for a in AT if a <= self.updates]

    def tasks(self) -> list[str]:
        """The tasks of the scenarios (one setup each), in :data:`TASKS` order."""
        return [t for t in TASKS if any(SCENARIOS[key][0] == t for key in self.scenarios)]

    def jobs(self) -> list[tuple[str, str, str]]:
        """All (scenario, method, M-step) triples: M-step by M-step, each in table order."""
        return [
            (key, method, m) for m in self.m_steps for key in self.scenarios for method in METHODS[SCENARIOS[key][1]]
        ]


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


def build_setup(config: Config, name: str) -> Setup:
    """Demonstrations of a task, the ProMPs fitted to them and the (refined) estimate (deterministic)."""
    task = make_path_task(name, n_steps=config.n_steps)
    left, right = task.demos(config.demos, seeded_rng(config.seed, DEMO_STREAM, TASKS.index(name)))
    return study.fit_setup(
        left,
        right,
        task.surface_kind,
        n_basis=config.n_basis,
        width=config.width,
        exploration=config.exploration,
        refine=config.refine,
    )


def build_scenario(config: Config, key: str, setup: Setup | None = None) -> Scenario:
    """A scenario of its task's ``setup`` (default: :func:`build_setup`) and its per-seed true surfaces (seeded)."""
    name, known = SCENARIOS[key]
    task_index = TASKS.index(name)
    task = make_path_task(name, n_steps=config.n_steps)
    if setup is None:
        setup = build_setup(config, name)
    if known:
        tasks = [task.with_surface(setup.surface)] * config.seeds
    else:
        tasks = [
            task.with_surface(
                perturb_surface(setup.surface, task.anchor, seeded_rng(config.seed, PERTURB_STREAM, task_index, i))
            )
            for i in range(config.seeds)
        ]
    return Scenario(**vars(setup), key=key, task=task, tasks=tasks)


@dataclass(frozen=True)
class JobResult:
    """Learning curves of one (scenario, method, M-step) triple over all seeds.

    Attributes
    ----------
    key, method, m_step : str
        The scenario, the strategy and the REPS M-step.
    policy : numpy.ndarray, shape (updates + 1, seeds)
        Mean-policy reward before the first update (START) and after every update.
    rollout : numpy.ndarray, shape (updates, seeds)
        Row ``k``: mean reward of the rollouts drawn from the policy after ``k`` updates.
    start_left, start_right, final_left, final_right : numpy.ndarray, shape (N_t, 3)
        Mean-policy trajectories of seed 0 at START and after the last update.
    seconds : float
        Wall time of the lockstep loop that learned this job with the others of its group
        (:func:`run_jobs`: proposals, rewards, updates).
    n_params : int
        Dimension of the searched parameter vector.
    """

    key: str
    method: str
    m_step: str
    policy: np.ndarray
    rollout: np.ndarray
    start_left: np.ndarray
    start_right: np.ndarray
    final_left: np.ndarray
    final_right: np.ndarray
    seconds: float
    n_params: int


_PROGRESS: mp.Queue[int] | None = None


def _init_worker(progress: mp.Queue[int] | None) -> None:
    """Set up a study worker: its progress queue, and the M-step kernels loaded before its first job."""
    global _PROGRESS
    _PROGRESS = progress
    load_kernels()


class _JobRun:
    """One job's strategy, random streams, reward targets and curves in a lockstep loop (:func:`run_jobs`)."""

    def __init__(self, config: Config, scenario: Scenario, method: str, m_step: str) -> None:
        self.key, self.method, self.m_step = scenario.key, method, m_step
        method_index = ("DL", "SL", "RSL").index(method)
        scenario_index = list(SCENARIOS).index(scenario.key)
        self.strategy = make_strategy(
            method,
            scenario.promp_left,
            scenario.promp_right,
            scenario.surface,
            scenario.surface_cov,
            epsilon=config.epsilon,
            reuse=config.reuse,
            cov_share=config.cov_share,
            m_step=m_step,
            n_steps=config.n_steps,
            n_runs=config.seeds,
        )
        # The learning streams do not depend on the M-step (common random numbers).
        self.rngs = [
            seeded_rng(config.seed, LEARN_STREAM, scenario_index, method_index, i) for i in range(config.seeds)
        ]
        self.reward = REWARDS[scenario.task.objective]
        n_targets = len(scenario.task.targets)
        self.targets = [np.stack([t.targets[j] for t in scenario.tasks]) for j in range(n_targets)]  # (B, N_t, 3) each
        self.per_rollout = [t[:, None] for t in self.targets]  # (B, 1, N_t, 3)
        self.policy = np.empty((config.updates + 1, config.seeds))
        self.rollout = np.empty((config.updates, config.seeds))
        self.start_left, self.start_right = self.strategy.mean_trajectories_batch()
        self.policy[0] = self.reward(self.start_left, self.start_right, *self.targets)
        self._normals = np.empty((0, config.seeds, config.rollouts, self.strategy.n_params))
        self._rollouts, self._updates = config.rollouts, config.updates

    def normals(self, k: int) -> np.ndarray:
        """The standard normal draws (B, R, n_params) of update ``k`` (0, 1, 2, ... in turn).

        Each run's generator draws those of :data:`DRAW_CHUNK` updates in one
        call: ``standard_normal((k, R, n))`` fills in order, so these are the
        numbers of one ``propose_batch`` draw per update, bit for bit.
        """
        j = k % DRAW_CHUNK
        if j == 0:
            chunk = min(DRAW_CHUNK, self._updates - k)
            shape = (chunk, self._rollouts, self.strategy.n_params)
            self._normals = np.stack([rng.standard_normal(shape) for rng in self.rngs], axis=1)  # (chunk, B, R, n)
        return self._normals[j]

    def result(self, seconds: float) -> JobResult:
        final_left, final_right = self.strategy.mean_trajectories_batch()
        return JobResult(
            self.key,
            self.method,
            self.m_step,
            self.policy,
            self.rollout,
            self.start_left[0],
            self.start_right[0],
            final_left[0],
            final_right[0],
            seconds,
            self.strategy.n_params,
        )


def run_jobs(config: Config, jobs: Sequence[tuple[Scenario, str, str]]) -> list[JobResult]:
    """Learn (scenario, method, M-step) jobs, all seeds each, in lockstep (deterministic given ``config``).

    Every update proposes and scores the rollouts of every job, then updates
    all their strategies at once (:func:`~symlearn_ros.learning.update_batches`:
    REPS blocks with the same settings and shapes share each numpy call). A
    job's results are the bits it gets when learned alone: they do not
    depend on which jobs it runs with.

    Returns
    -------
    list of JobResult
        In the order of ``jobs``; ``seconds`` is the wall time of the whole lockstep loop.
    """
    runs = [_JobRun(config, scenario, method, m_step) for scenario, method, m_step in jobs]
    strategies = [run.strategy for run in runs]
    tic = time.perf_counter()
    for k in range(config.updates):
        proposals = [run.strategy.propose_normals(run.normals(k)) for run in runs]
        rewards = [run.reward(p.left, p.right, *run.per_rollout) for run, p in zip(runs, proposals)]
        update_batches(strategies, proposals, rewards, kl=False)  # the study reports no KL
        for run, r in zip(runs, rewards):
            run.rollout[k] = r.mean(axis=1)
            run.policy[k + 1] = run.reward(*run.strategy.mean_trajectories_batch(), *run.targets)
        if _PROGRESS is not None and (k + 1) % PROGRESS_EVERY == 0:
            _PROGRESS.put(PROGRESS_EVERY * len(runs))
    seconds = time.perf_counter() - tic
    if _PROGRESS is not None and config.updates % PROGRESS_EVERY:
        _PROGRESS.put(config.updates % PROGRESS_EVERY * len(runs))
    return [run.result(seconds) for run in runs]


@dataclass(frozen=True)
class StudyResult:
    """Everything the study computed.

    Attributes
    ----------
    results : list of JobResult
        In the order of :meth:`Config.jobs`.
    scenarios : dict of str to Scenario
        Every scenario as learned.
    """

    results: list[JobResult]
    scenarios: dict[str, Scenario]

    def grouped(self) -> dict[str, dict[str, dict[str, JobResult]]]:
        """``[m_step][scenario][method]`` → result, in job order."""
        out: dict[str, dict[str, dict[str, JobResult]]] = {}
        for r in self.results:
            out.setdefault(r.m_step, {}).setdefault(r.key, {})[r.method] = r
        return out


def _drain(messages: mp.Queue[int] | None, bar) -> None:
    """Advance ``bar`` by the updates the workers have reported so far."""
    while messages is not None:
        try:
            bar.update(messages.get_nowait())
        except queue.Empty:
            return


def job_groups(jobs: Sequence[tuple[str, str, str]], n: int) -> list[list[tuple[str, str, str]]]:
    """``jobs`` in ``min(n, len(jobs))`` groups of near-equal size, the first ones larger, scenario by scenario.

    The jobs are ordered by scenario (stably: within a scenario as in ``jobs``)
    and split into contiguous groups, so a group holds every M-step of its
    scenarios: the M-steps cost differently per update (``kl_split``'s
    step-size search against ``weighted_ml``'s one pass), and a group of
    one M-step's jobs would wait for the other.
    """
    order = list(dict.fromkeys(key for key, _, _ in jobs))
    ordered = sorted(jobs, key=lambda job: order.index(job[0]))
    count = min(n, len(ordered))
    size, extra = divmod(len(ordered), count)
    bounds = np.cumsum([0] + [size + (i < extra) for i in range(count)])
    return [list(ordered[a:b]) for a, b in zip(bounds[:-1], bounds[1:])]


def run_study(config: Config, workers: int = 2, progress: bool = True, ray: str | None = None) -> StudyResult:
    """Set up every task, then learn every job of the study, on ``workers`` spawned processes (or on Ray).

    The jobs are split into one group per worker (:func:`job_groups`), each
    learned in lockstep (:func:`run_jobs`); the results do not depend on the
    grouping. Setups and jobs run in workers with one BLAS thread, also when
    ``workers`` is 1: a multi-threaded BLAS rounds some products differently
    (measured here: 1e-15 relative differences that REPS then carries), so
    results computed in the caller's process would depend on its thread
    settings.

    Parameters
    ----------
    config : Config
    workers : int
        Worker processes (without ``ray``).
    progress : bool
        Show a progress bar (on Ray it advances when a group of jobs is done).
    ray : str, optional
        Address of a Ray cluster to run on (:func:`~symlearn_ros.experiments.study.job_pool`).
    """
    n_workers = positive_int(workers, "workers")
    jobs = config.jobs()
    names = config.tasks()
    bar = study.progress_bar(len(jobs) * config.updates, "table1", "upd", progress)
    messages: mp.Queue[int] | None = None if ray is not None else mp.get_context("spawn").Queue()
    with study.job_pool(n_workers, ray, _init_worker, (messages,)) as pool:
        setup_futures = [pool.submit(build_setup, config, name) for name in names]
        setups = {name: f.result() for name, f in zip(names, setup_futures)}
        scenarios = {key: build_scenario(config, key, setups[SCENARIOS[key][0]]) for key in config.scenarios}
        groups = job_groups(jobs, pool.workers)
        futures = [
            pool.submit(run_jobs, config, [(scenarios[key], method, m) for key, method, m in group]) for group in groups
        ]
        pending = dict(zip(futures, groups))
        while pending:
            done, _ = wait(pending, timeout=0.1, return_when=FIRST_COMPLETED)
            for f in done:
                if messages is None:
                    bar.update(len(pending.pop(f)) * config.updates)
                else:
                    del pending[f]
            _drain(messages, bar)
        learned = {(r.key, r.method, r.m_step): r for f in futures for r in f.result()}
        results = [learned[job] for job in jobs]
    bar.n = bar.total
    bar.close()
    return StudyResult(results, scenarios)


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
    """The paper's qualitative claims, scenario by scenario (one M-step's results).

    For every scenario, with ``sym`` = SL (known) or RSL (unknown):

    * ``early_updates``: the updates checked (1 .. min(150, updates));
    * ``sym_ahead_fraction``: fraction of them where sym's mean reward is above DL's;
    * ``welch_p``: one-sided Welch t-test p-values of "sym better than DL" at
      10, 50, 100 updates (where reached);
    * ``late_p``: one-sided p-values of "DL better than sym" at 200 updates
      and at the end (where reached);
    * ``dl_overtakes_at``: first update from which DL's mean stays above sym's
      for 10 % of the run (None: never);
    * ``final_difference``: mean(sym) - mean(DL) after the last update,
      ``final_p`` its two-sided Welch p-value.
    """
    out = {}
    hold = max(1, updates // 10)
    for key, methods in results.items():
        sym = "SL" if SCENARIOS[key][1] else "RSL"
        a, b = methods[sym].policy, methods["DL"].policy
        early = np.arange(1, min(150, updates) + 1)
        ma, mb = a.mean(axis=1), b.mean(axis=1)
        welch = {str(k): study.welch_p(a[k], b[k]) for k in (10, 50, 100) if k <= updates}
        late = {
            str(k): study.welch_p(b[k], a[k]) for k in dict.fromkeys([k for k in (200,) if k < updates] + [updates])
        }
        out[key] = {
            "symmetric": sym,
            "early_updates": [int(early[0]), int(early[-1])],
            "sym_ahead_fraction": float(np.mean(ma[early] > mb[early])),
            "welch_p": welch,
            "late_p": late,
            "dl_overtakes_at": _first_sustained_lead(mb, ma, hold),
            "final_difference": float(ma[-1] - mb[-1]),
            "final_p": study.welch_p(a[-1], b[-1], "two-sided"),
        }
    return out


def _verdict(pvalues: list[float]) -> str:
    """``yes`` if every p-value is below :data:`ALPHA`, ``no`` if none is, ``partly`` otherwise."""
    below = [p < ALPHA for p in pvalues]
    return "yes" if all(below) else "no" if not any(below) else "partly"


def paper_claims(results: dict[str, dict[str, JobResult]], claims: dict[str, dict], updates: int) -> list[dict]:
    """The claims of Section V-A on Table I's scenarios, each with its one-sided Welch p-values.

    Returns
    -------
    list of dict
        ``claim`` (the paper's words), ``scenario``, ``test`` (what is
        better than what), ``at`` (updates), ``p`` (one p-value per entry of
        ``at``) and ``holds`` (:func:`_verdict` at :data:`ALPHA`). Only the
        paper's scenarios (not the valve) are restated.
    """
    rows = []
    early = [k for k in (10, 50, 100) if k <= updates]
    for key, c in claims.items():
        surface, kind = key.split("_")
        if surface == "valve":
            continue
        sym = c["symmetric"]
        if kind == "known":
            rows.append(
                {
                    "claim": "SL converges faster than DL in the early phase (first 100-150 updates)",
                    "scenario": key,
                    "test": "SL > DL",
                    "at": early,
                    "p": [c["welch_p"][str(k)] for k in early],
                }
            )
        else:
            rows.append(
                {
                    "claim": "RSL is still faster than DL at the beginning",
                    "scenario": key,
                    "test": "RSL > DL",
                    "at": early,
                    "p": [c["welch_p"][str(k)] for k in early],
                }
            )
            late = [int(k) for k in c["late_p"]]
            rows.append(
                {
                    "claim": "later (around 150 updates) RSL cannot increase the reward as much as DL",
                    "scenario": key,
                    "test": "DL > RSL",
                    "at": late,
                    "p": [c["late_p"][str(k)] for k in late],
                }
            )
            known = f"{surface}_known"
            if known in results:
                sl, rsl = results[known]["SL"].policy, results[key]["RSL"].policy
                rows.append(
                    {
                        "claim": "RSL converges more slowly than SL (it learns the surface too)",
                        "scenario": f"{known} vs {key}",
                        "test": "SL (known) > RSL (unknown)",
                        "at": early,
                        "p": [study.welch_p(sl[k], rsl[k]) for k in early],
                    }
                )
        rows.append(
            {
                "claim": f"Table I, last column: {sym} ends better than DL",
                "scenario": key,
                "test": f"{sym} > DL",
                "at": [updates],
                "p": [study.welch_p(results[key][sym].policy[-1], results[key]["DL"].policy[-1])],
            }
        )
    for row in rows:
        row["holds"] = _verdict(row["p"])
    return rows


def paper_distance(scenarios: dict[str, dict], paper: dict) -> dict:
    """How close a row set is to the paper's Table I: mean ``|ln(ours / paper)|`` over the cells.

    The cells are every (scenario, method, update) that both have, START
    excluded (it does not depend on the M-step). Rewards are negative, so the
    ratio is positive; 0 is a perfect match, ``ln 2 = 0.69`` a factor of two.

    Returns
    -------
    dict
        ``mean_abs_log_ratio`` (float, None without cells), ``cells`` (int),
        ``per_scenario`` (scenario → mean over its cells).
    """
    per: dict[str, list[float]] = {}
    for key, methods in scenarios.items():
        for method, entry in methods.items():
            ref = paper.get(key, {}).get(method)
            if ref is None:
                continue
            table = dict(zip(ref["at"], ref["mean"]))
            per.setdefault(key, []).extend(
                abs(float(np.log(m / table[k]))) for k, m in zip(entry["at"], entry["mean"]) if k > 0 and k in table
            )
    cells = [v for values in per.values() for v in values]
    return {
        "mean_abs_log_ratio": float(np.mean(cells)) if cells else None,
        "cells": len(cells),
        "per_scenario": {k: float(np.mean(v)) for k, v in per.items() if v},
    }


def _row_set(config: Config, results: dict[str, dict[str, JobResult]]) -> dict:
    """One M-step's ``scenarios``, ``claims`` and ``paper_claims`` entries."""
    claims = evaluate_claims(results, config.updates)
    return {
        "scenarios": {
            key: {method: _summary(r, config.at) for method, r in methods.items()} for key, methods in results.items()
        },
        "claims": claims,
        "paper_claims": paper_claims(results, claims, config.updates),
    }


def build_json(config: Config, result: StudyResult) -> dict:
    """The ``table1.json`` document (its keys: docs/learning.md, "``symlearn_ros/experiments/table1.py``").

    The docs/design.md §7 schema (``protocol``, ``scenarios``, ``paper``) holds
    the first M-step of ``config.m_steps``; ``m_steps`` the others.
    """
    grouped = result.grouped()
    first, *others = config.m_steps
    sets = {m: _row_set(config, grouped[m]) for m in config.m_steps}
    paper_all = load_paper_tables()["table1"]
    paper = {k: v for k, v in paper_all.items() if k in config.scenarios}
    distance = {m: paper_distance(sets[m]["scenarios"], paper) for m in config.m_steps}
    scored = {m: d["mean_abs_log_ratio"] for m, d in distance.items() if d["mean_abs_log_ratio"] is not None}
    settings = asdict(config)
    settings["scenarios"], settings["m_steps"] = list(config.scenarios), list(config.m_steps)
    return {
        "protocol": study.protocol(config),
        "settings": settings,
        "m_step": first,
        **sets[first],
        "paper": paper,
        "m_steps": {m: sets[m] for m in others},
        "paper_distance": distance,
        "closer_to_paper": min(scored, key=scored.__getitem__) if scored else None,
        "refinement": {key: study.refinement_record(sc, config.seeds) for key, sc in result.scenarios.items()},
    }


def _claims_table(c: dict) -> list[str]:
    """The per-scenario claims of one M-step (:func:`evaluate_claims`) as a Markdown table."""
    header = [
        "scenario",
        "sym",
        "sym ahead of DL in updates 1-150",
        "p(sym > DL) at 10 / 50 / 100",
        "p(DL > sym) at 200 / end",
        "DL overtakes from update",
        "final sym − DL (p)",
    ]
    rows = [
        [
            key,
            e["symmetric"],
            f"{100 * e['sym_ahead_fraction']:.0f} %",
            " / ".join(f"{p:.2g}" for p in e["welch_p"].values()),
            " / ".join(f"{p:.2g}" for p in e["late_p"].values()),
            "never" if e["dl_overtakes_at"] is None else str(e["dl_overtakes_at"]),
            f"{e['final_difference']:+.3g} ({e['final_p']:.2g})",
        ]
        for key, e in c.items()
    ]
    return markdown_table(header, rows)


def _paper_claims_table(rows: list[dict]) -> list[str]:
    """The paper's claims restated on our study (:func:`paper_claims`) as a Markdown table."""
    return markdown_table(
        ["the paper says", "scenario", "test", "p at updates", "holds (p < 0.05)"],
        [
            [
                r["claim"],
                r["scenario"],
                r["test"],
                ", ".join(f"{p:.2g} ({k})" for k, p in zip(r["at"], r["p"])),
                r["holds"],
            ]
            for r in rows
        ],
    )


def _results_table(doc: dict, sets: dict[str, dict], m_steps: Sequence[str]) -> list[str]:
    """Our rows of every scenario and method, one per M-step, each followed by the paper's row (if it has one)."""
    at = next(iter(next(iter(doc["scenarios"].values())).values()))["at"]
    rows = []
    for key in doc["scenarios"]:
        for method in doc["scenarios"][key]:
            for m in m_steps:
                e = sets[m]["scenarios"][key][method]
                rows.append(
                    [key, method, f"ours, {m}", *(study.format_mean_std(a, b) for a, b in zip(e["mean"], e["std"]))]
                )
            ref = doc["paper"].get(key, {}).get(method)
            if ref is not None:
                cells = [study.format_mean_std(a, b) for k, a, b in zip(ref["at"], ref["mean"], ref["std"]) if k in at]
                rows.append([key, method, "paper", *cells])
    return markdown_table(["scenario", "method", "source"] + [study.iteration_label(a) for a in at], rows)


def _distance_section(doc: dict) -> list[str]:
    """Which M-step is closer to the paper's Table I (:func:`paper_distance`), overall and per scenario."""
    dist = doc["paper_distance"]
    keys = list(next(iter(dist.values()))["per_scenario"])
    rows = [
        [
            m,
            "—" if d["mean_abs_log_ratio"] is None else f"{d['mean_abs_log_ratio']:.3f}",
            str(d["cells"]),
            *(f"{d['per_scenario'][k]:.3f}" for k in keys),
        ]
        for m, d in dist.items()
    ]
    lines = [
        "## Which M-step is closer to the paper's Table I",
        "",
        "Measure: mean |ln(ours / paper)| of the mean rewards over the paper's cells after 10 to 500 updates "
        "(START excluded: it does not depend on the M-step); 0 is a perfect match, 0.69 a factor of two.",
        "",
        *markdown_table(["M-step", "mean |ln(ours / paper)|", "cells", *keys], rows),
    ]
    if doc["closer_to_paper"] is not None:
        lines += ["", f"Closer to the paper: **{doc['closer_to_paper']}**."]
    return lines


def _refinement_section(refinement: dict[str, dict | None]) -> list[str]:
    """Each scenario's estimated surface before and after :func:`refine_estimate`, with the KL and the change."""
    rows = []
    for key, r in refinement.items():
        if r is None:
            rows.append([key, "(not refined)", "", "", "", ""])
            continue
        before, after = (surface_from_params(r["kind"], r[k]).describe() for k in ("params_before", "params_after"))
        rows.append(
            [
                key,
                before,
                after,
                f"{r['kl_before']:.4g} → {r['kl_after']:.4g}",
                _params(r["param_change"]),
                f"{r['param_change_norm']:.4f}",
            ]
        )
    header = ["scenario", "estimated [m]", "refined [m]", "KL before → after [nats]", "parameter change", "|change|"]
    return [
        "## The estimated symmetry and its refinement",
        "",
        "The surface estimated from the demonstrations (every demo pair, `estimate_surface`) and the same after "
        "minimizing KL(ProMP2 || ProMP1^s) within 3 standard deviations of the estimate (`refine_estimate`: the "
        "per-demo covariance divided by the number of demos); the "
        "demonstrations, hence these, are shared by every seed.",
        "",
        *markdown_table(header, rows),
    ]


def build_markdown(doc: dict, total_seconds: float) -> str:
    """``table1.md``: our row sets next to the paper's, the closeness to it, the refinements and the claims."""
    proto, settings = doc["protocol"], doc["settings"]
    m_steps = settings["m_steps"]
    sets = {doc["m_step"]: doc, **doc["m_steps"]}
    lines = [
        "# Table I: reward while learning to follow a path with the end-effectors' midpoint",
        "",
        f"Mean-policy reward (eq. 10, 0 is best), mean ± std over {proto['seeds']} seeds; "
        f"ProMPs M = {proto['n_basis']}, h = {proto['width']}; {proto['updates']} updates × {proto['rollouts']} "
        "rollouts; "
        f"REPS epsilon = {settings['epsilon']}, reuse = {settings['reuse']}; one row set per REPS M-step "
        f"({', '.join(f'`{m}`' for m in m_steps)}; `kl_split` is the library default, `weighted_ml` the paper's "
        "standard "
        "REPS), the same random streams for both; estimated symmetry "
        f"{'refined' if settings['refine'] else 'not refined'}. "
        "`paper` rows: Table I as printed (the valve rows are ours only).",
        "",
        *_results_table(doc, sets, m_steps),
        "",
        *_distance_section(doc),
        "",
        *_refinement_section(doc["refinement"]),
    ]
    for m in m_steps:
        lines += ["", f"## The paper's claims on our study, M-step `{m}`", ""]
        lines += _paper_claims_table(sets[m]["paper_claims"])
        lines += ["", *_claims_table(sets[m]["claims"])]
    lines += [
        "",
        '*p*: one-sided Welch t-test over the seeds of the test named ("A > B": A\'s mean-policy reward is higher); '
        "*sym ahead*: share of the updates 1-150 where the symmetric method's mean reward is above DL's; "
        "*DL overtakes from*: first update from which DL's mean stays above sym's for 10 % of the run (\"never\": it "
        "does not); *final*: difference of the means after the last update and its two-sided Welch p-value. "
        '"SL (known) > RSL (unknown)" compares two scenarios of the same task whose true surfaces differ.',
    ]
    lines += study.markdown_footer(
        "Plots: `rewards_<scenario>.png` (Fig. 8 style: −R on a log scale, mean and 95 % CI of the mean over the "
        "seeds, lower edge clipped at 1 % of the mean, solid `kl_split`, dashed `weighted_ml`; dots: the paper's "
        f"Table I, ± std), `trajectories_<scenario>.png` (Fig. 7 style, M-step `{doc['m_step']}`: both arms of seed "
        "0 at "
        "START and after learning, the midpoint, the reference and the true surface), `rewards_all.png`.",
        total_seconds,
    )
    return "\n".join(lines)


def _params(values: list[float]) -> str:
    return "[" + ", ".join(f"{v:.3f}" for v in values) + "]"


# -------------------------------------------------------------------- plots
def _plot_rewards(ax, key: str, by_m_step: dict[str, dict[str, JobResult]], paper: dict) -> None:
    """Every M-step's curves of a scenario (:data:`M_STEP_STYLES`) and the paper's points."""
    for m, methods in by_m_step.items():
        for method, r in methods.items():
            study.plot_cost_band(ax, r.policy, COLORS[method], f"{method}, {m} ({r.n_params} params)", M_STEP_STYLES[m])
    for method in next(iter(by_m_step.values())):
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


def _plot_trajectories(fig, key: str, scenario: Scenario, methods: dict[str, JobResult]) -> None:
    task = scenario.tasks[0]
    patch = _surface_patch(task)
    for i, (method, r) in enumerate(methods.items()):
        ax = fig.add_subplot(1, len(methods), i + 1, projection="3d")
        if patch is not None:
            ax.plot_wireframe(patch[..., 0], patch[..., 1], patch[..., 2], color="0.7", lw=0.4)
        ax.plot(*r.start_left.T, color="tab:blue", lw=0.8, ls=":", label="left, START")
        ax.plot(*r.start_right.T, color="tab:red", lw=0.8, ls=":", label="right, START")
        ax.plot(*r.final_left.T, color="tab:blue", lw=2, label="left (ProMP$_1$)")
        ax.plot(
            *r.final_right.T,
            color="tab:red",
            lw=2,
            label="right" + (" (ProMP$_1^s$)" if method != "DL" else " (ProMP$_2$)"),
        )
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
        ax.set_box_aspect(
            np.ptp(np.concatenate([r.final_left, r.final_right, r.start_left, r.start_right]), axis=0) + 0.05
        )
        if i == 0:
            ax.legend(fontsize=6, loc="upper left")


def _scenario_plots(
    out: Path, key: str, by_m_step: dict[str, dict[str, JobResult]], scenario: Scenario, paper: dict
) -> list[Path]:
    """``rewards_<key>.png`` (every M-step of ``by_m_step``) and ``trajectories_<key>.png`` (its first M-step)."""
    plt = study.pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    fig.subplots_adjust(**REWARDS_MARGINS)
    _plot_rewards(ax, key, by_m_step, paper)
    rewards = study.save_figure(fig, out / f"rewards_{key}.png", 120, tight=False)
    fig = plt.figure(figsize=(11, 5))
    fig.subplots_adjust(left=0.0, right=0.97, bottom=0.02, top=0.95, wspace=0.05)
    _plot_trajectories(fig, key, scenario, next(iter(by_m_step.values())))
    return [rewards, study.save_figure(fig, out / f"trajectories_{key}.png", 120, tight=False)]


def _overview_plot(out: Path, by_scenario: dict[str, dict[str, dict[str, JobResult]]], paper: dict) -> Path:
    """``rewards_all.png``: the reward plot of every scenario (``by_scenario[key][m_step][method]``), 4 to a row."""
    plt = study.pyplot()
    n = len(by_scenario)
    cols = min(4, n)
    rows = int(np.ceil(n / cols))
    width, height = 4.2 * cols, 3.4 * rows
    fig, axes = plt.subplots(rows, cols, figsize=(width, height), squeeze=False)
    # Margins in inches (tick labels, axis labels, titles): 0.75 left, 0.1 right, 0.5 bottom, 0.3 top.
    fig.subplots_adjust(
        left=0.75 / width, right=1 - 0.1 / width, bottom=0.5 / height, top=1 - 0.3 / height, wspace=0.3, hspace=0.35
    )
    for ax, (key, by_m_step) in zip(axes.flat, by_scenario.items()):
        _plot_rewards(ax, key, by_m_step, paper.get(key, {}))
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    return study.save_figure(fig, out / "rewards_all.png", 110, tight=False)


def write_plots(out: Path, config: Config, result: StudyResult, paper: dict, workers: int = 2) -> list[Path]:
    """The PNG plots, drawn by ``workers`` spawned processes at once.

    ``rewards_<scenario>.png`` (Fig. 8 style, every M-step),
    ``trajectories_<scenario>.png`` (Fig. 7 style, the first M-step) and
    ``rewards_all.png`` (every scenario's reward plot).

    Returns
    -------
    list of Path
        Scenario by scenario (rewards, trajectories), then ``rewards_all.png``.
    """
    grouped = result.grouped()
    by_scenario = {key: {m: grouped[m][key] for m in config.m_steps} for key in config.scenarios}
    with study.job_pool(workers) as pool:
        overview = pool.submit(_overview_plot, out, by_scenario, paper)  # the largest figure first
        scenarios = [
            pool.submit(_scenario_plots, out, key, by_m_step, result.scenarios[key], paper.get(key, {}))
            for key, by_m_step in by_scenario.items()
        ]
        return [path for f in scenarios for path in f.result()] + [overview.result()]


# ---------------------------------------------------------------------- CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``symlearn experiment table1``."""
    parser.add_argument(
        "--scenarios",
        nargs="+",
        default=list(SCENARIOS),
        choices=list(SCENARIOS),
        metavar="SCENARIO",
        help=f"scenarios to run (default: all of {', '.join(SCENARIOS)})",
    )
    parser.add_argument(
        "--m-steps",
        nargs="+",
        default=list(M_STEPS),
        choices=list(M_STEPS),
        metavar="M_STEP",
        help=f"REPS M-steps, one row set each; the first is table1.json's `scenarios` (default: {' '.join(M_STEPS)})",
    )
    study.add_study_arguments(
        parser, Config, demos_help="synthetic demonstrations per task", plots_help="skip the PNG plots"
    )


def config_from_args(args: argparse.Namespace) -> Config:
    """The :class:`Config` of parsed arguments."""
    return study.build_config(Config, args, scenarios=tuple(args.scenarios), m_steps=tuple(args.m_steps))


def _learn(config: Config, workers: int, progress: bool, ray: str | None) -> study.StudyOutput:
    """Run the study and evaluate it (:func:`run`)."""
    tic = time.perf_counter()
    result = run_study(config, workers=workers, progress=progress, ray=ray)
    doc = build_json(config, result)
    return study.StudyOutput(
        doc,
        lambda out: write_plots(out, config, result, doc["paper"], workers),
        f"{len(result.results)} runs × {config.seeds} seeds in {time.perf_counter() - tic:.1f} s",
    )


#: ``symlearn experiment table1`` and ``python -m symlearn_ros.experiments.table1``.
COMMAND = study.StudyCommand("table1", __doc__.splitlines()[0], add_arguments, config_from_args, _learn, build_markdown)
run = COMMAND.run
main = COMMAND.main


if __name__ == "__main__":
    sys.exit(main())

"""Table I benchmark: the whole simulation study and its outputs in under 10 s, and the REPS M-step study.

Run from the repository root::

    PYTHONPATH=. .venv/bin/python benchmarks/bench_table1.py            # timing
    PYTHONPATH=. .venv/bin/python benchmarks/bench_table1.py --mstep    # M-step comparison
    PYTHONPATH=. .venv/bin/python benchmarks/bench_table1.py --rsl [SCENARIO ...] [--no-refine]  # what RSL pays

Timing: the full study (8 scenarios, both methods each, both REPS M-steps,
10 seeds, 500 updates × 10 rollouts, the setups with their refinement) on 2
worker processes, then its outputs as ``symlearn experiment table1`` writes
them (``table1.json``, the plots on 2 workers, ``table1.md``); prints the wall
time of each phase and the CPU time of the study's and the plots' workers
(what a loaded machine inflates less), the learning time per update of each
worker's lockstep group, and the cost of one single-run update (what the ROS
learner node pays per update: ``propose`` + ``update`` of ``n_runs = 1``). Exits with 1 if the
study and its outputs take 10 s or more.

``--mstep``: the REPS M-steps that were considered, on plane_known and
sphere_known (DL and SL, 10 seeds, 500 updates): the median mean-policy
reward at 10/50/100/200/500 updates and the largest KL(new || old) seen.

``--rsl``: why RSL is ahead of DL on some unknown surfaces and not on others
(issue 11): on each "unknown" scenario (default: plane, sphere, cylinder), the
displacement of the true surface and the scatter of RSL's sampled start
surfaces at the reference path, then the mean-policy reward (mean over 10
seeds at 10/50/100/200/500 updates, M-step ``kl_split``) of DL, RSL, RSL
with its surface covariance scaled (x0: the variance floor only, x0.25, x4),
RSL started at each seed's true surface, SL on ``rho_0`` and SL on the true
surface, with the learning streams of the study.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
from scipy.linalg import solve_triangular  # noqa: E402

from symlearn_ros import reps as reps_module  # noqa: E402
from symlearn_ros.experiments import table1  # noqa: E402
from symlearn_ros.experiments.path_tasks import REWARDS, project_onto  # noqa: E402
from symlearn_ros.experiments.study import seeded_rng  # noqa: E402
from symlearn_ros.learning import SURFACE_MIN_VARIANCE, Strategy, make_strategy  # noqa: E402

#: Wall-time target of the study and its outputs on the 2 cores [s] (issue 12).
BUDGET_SECONDS = 10.0


def _single_run_cost(method: str, updates: int = 200) -> float:
    """Seconds per single-run update (propose 10 rollouts + reward + update) on the plane task."""
    config = table1.Config(scenarios=("plane_known",), seeds=2)
    scenario = table1.build_scenario(config, "plane_known" if method != "RSL" else "plane_unknown")
    strategy = make_strategy(method, scenario.promp_left, scenario.promp_right, scenario.surface, scenario.surface_cov)
    task = scenario.tasks[0]
    rng = np.random.default_rng(0)
    tic = time.perf_counter()
    for _ in range(updates):
        proposal = strategy.propose(10, rng)
        strategy.update(proposal, task.reward(proposal.left, proposal.right))
    return (time.perf_counter() - tic) / updates


def _children_cpu() -> float:
    """CPU seconds (user + system) of this process's finished child processes (the pools' workers)."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def timing() -> int:
    config = table1.Config()
    print(f"load average before: {os.getloadavg()[0]:.2f} (2 cores)")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        cpu0, tic = _children_cpu(), time.perf_counter()
        result = table1.run_study(config, workers=2, progress=False)
        learned, cpu1 = time.perf_counter(), _children_cpu()
        doc = table1.build_json(config, result)
        (out / "table1.json").write_text(json.dumps(doc, indent=1), encoding="utf-8")
        evaluated = time.perf_counter()
        table1.write_plots(out, config, result, doc["paper"], workers=2)
        plotted, cpu2 = time.perf_counter(), _children_cpu()
        (out / "table1.md").write_text(table1.build_markdown(doc, plotted - tic), encoding="utf-8")
        total = time.perf_counter() - tic
    print(
        f"full Table I study: {len(result.results)} runs (8 scenarios × 2 methods × {len(config.m_steps)} M-steps) × "
        f"{config.seeds} seeds × {config.updates} updates × {config.rollouts} rollouts on 2 workers: "
        f"{learned - tic:.1f} s (CPU of the workers {cpu1 - cpu0:.1f} s)"
    )
    print(
        f"  table1.json {evaluated - learned:.1f} s, plots on 2 workers {plotted - evaluated:.1f} s (CPU of the "
        f"workers {cpu2 - cpu1:.1f} s), table1.md {total - (plotted - tic):.2f} s"
    )
    print(
        f"study and outputs: {total:.1f} s "
        f"({'PASS' if total < BUDGET_SECONDS else 'FAIL'}: budget {BUDGET_SECONDS:.0f} s)"
    )
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    print(
        "\nlearning time per update of each worker's lockstep group "
        "(propose + reward + REPS update of its jobs, all seeds):"
    )
    groups: dict[float, list[table1.JobResult]] = {}  # a group's jobs share the wall time of its loop
    for r in result.results:
        groups.setdefault(r.seconds, []).append(r)
    for seconds, jobs in groups.items():
        print(
            f"  {len(jobs):2d} jobs ({', '.join(sorted({j.m_step for j in jobs}))}): "
            f"{1e3 * seconds / config.updates:6.2f} ms"
        )
    print("\nsingle-run update (n_runs = 1, 10 rollouts, the learner node's cost):")
    for method in ("DL", "SL", "RSL"):
        print(f"  {method:4s}: {1e3 * _single_run_cost(method):6.2f} ms per update")
    return 0 if total < BUDGET_SECONDS else 1


# --------------------------------------------------------------- M-step study
def _kl(mean_new, cov_new, mean, chol):
    out = np.empty(mean.shape[0])
    for i in range(mean.shape[0]):
        a = solve_triangular(chol[i], cov_new[i], lower=True)
        a = solve_triangular(chol[i], a.T, lower=True)
        b = solve_triangular(chol[i], mean_new[i] - mean[i], lower=True)
        sign, logdet = np.linalg.slogdet(a)
        out[i] = 0.5 * (np.trace(a) + b @ b - a.shape[0] - logdet) if sign > 0 else np.inf
    return out


def _weighted(samples, rewards, epsilon):
    eta, p, _ = reps_module.solve_temperature(rewards, epsilon)
    mu = np.einsum("bn,bnd->bd", p, samples)
    c = samples - mu[:, None]
    scatter = np.einsum("bn,bnd,bne->bde", p, c, c) / (1.0 - np.sum(p * p, axis=1))[:, None, None]
    return eta, p, mu, scatter


def _result(mean, cov, new_mean, new_cov, chol, eta, p):
    kl = _kl(new_mean, new_cov, mean, chol)
    one = np.ones(mean.shape[0])
    return reps_module.BatchREPSUpdate(
        new_mean, new_cov, kl, kl, np.zeros_like(kl), eta, kl, one, one, 1.0 / np.sum(p * p, axis=1)
    )


def coupled_step(mean, cov, chol, samples, rewards, epsilon, cov_share=None, weights=None):
    """One shared step for mean and covariance: the moment projection of (1 - a) pi_old + a p."""
    eta, p, mu, scatter = _weighted(samples, rewards, epsilon)
    delta = mu - mean
    lo, hi = np.zeros(mean.shape[0]), np.ones(mean.shape[0])
    for _ in range(30):
        a = 0.5 * (lo + hi)
        aa = a[:, None, None]
        c = (1 - aa) * cov + aa * scatter + aa * (1 - aa) * delta[:, :, None] * delta[:, None, :]
        ok = _kl(mean + a[:, None] * delta, c, mean, chol) <= epsilon
        lo, hi = np.where(ok, a, lo), np.where(ok, hi, a)
    aa = lo[:, None, None]
    c = (1 - aa) * cov + aa * scatter + aa * (1 - aa) * delta[:, :, None] * delta[:, None, :]
    return _result(mean, cov, mean + lo[:, None] * delta, 0.5 * (c + c.transpose(0, 2, 1)), chol, eta, p)


def ml_floor_step(mean, cov, chol, samples, rewards, epsilon, cov_share=None, weights=None):
    """Plain weighted ML (a = 1) with a 1e-6 variance floor: the KL is not bounded."""
    eta, p, mu, scatter = _weighted(samples, rewards, epsilon)
    return _result(mean, cov, mu, scatter + 1e-6 * np.eye(mean.shape[1]), chol, eta, p)


def mean_only_step(mean, cov, chol, samples, rewards, epsilon, cov_share=None, weights=None):
    """Fixed covariance, mean step bounded by the full epsilon."""
    eta, p, mu, _ = _weighted(samples, rewards, epsilon)
    delta = mu - mean
    b = np.stack([solve_triangular(chol[i], delta[i], lower=True) for i in range(mean.shape[0])])
    a = np.minimum(1.0, np.sqrt(2 * epsilon / np.maximum(np.sum(b * b, axis=1), 1e-300)))
    return _result(mean, cov, mean + a[:, None] * delta, cov.copy(), chol, eta, p)


def mstep() -> int:
    original = reps_module.reps_step
    variants = [
        ("decoupled (library), eps 1, reuse 10", original, {}),
        ("decoupled, eps 0.5, reuse 10", original, {"epsilon": 0.5}),
        ("decoupled, eps 2, reuse 10", original, {"epsilon": 2.0}),
        ("decoupled, eps 1, no reuse", original, {"reuse": 0}),
        ("decoupled, eps 1, cov_share 0.2", original, {"cov_share": 0.2}),
        ("coupled mixture, eps 0.5, reuse 10", coupled_step, {"epsilon": 0.5}),
        ("weighted ML + 1e-6 floor, eps 1", ml_floor_step, {}),
        ("mean only (fixed cov), eps 1", mean_only_step, {}),
    ]
    at = [10, 50, 100, 200, 500]
    print(
        "median mean-policy reward over 10 seeds at "
        + "/".join(map(str, at))
        + " updates; largest KL(new||old) of any update"
    )
    for label, step, overrides in variants:
        config = table1.Config(scenarios=("plane_known", "sphere_known"), m_steps=("kl_split",), **overrides)
        kls: list[float] = []

        def recording_step(*args, _step=step, **kwargs):
            res = _step(*args, **kwargs)
            kls.append(float(np.max(res.kl)))
            return res

        reps_module.reps_step = recording_step
        cells = []
        try:
            for key, method, m_step in config.jobs():
                tic = len(kls)
                scenario = table1.build_scenario(config, key)
                try:
                    r = table1.run_jobs(config, [(scenario, method, m_step)])[0]
                    cells.append(
                        f"{key.split('_')[0]}/{method}: " + " ".join(f"{np.median(r.policy[a]):.3g}" for a in at)
                    )
                except (ValueError, np.linalg.LinAlgError):
                    # One M-step call per update of a job learned alone (DL's arms share it: same settings, shape).
                    failed_at = len(kls) - tic + 1
                    r = table1.run_jobs(replace(config, updates=failed_at - 1), [(scenario, method, m_step)])[0]
                    reached = " ".join(f"{np.median(r.policy[a]):.3g}" for a in at if a < failed_at)
                    cells.append(
                        f"{key.split('_')[0]}/{method}: {reached} FAILED at update {failed_at} (covariance not "
                        "positive definite)"
                    )
        finally:
            reps_module.reps_step = original
        finite = [k for k in kls if np.isfinite(k)]
        print(f"{label:38s} max KL {max(finite):9.3g} | " + "  ".join(cells), flush=True)
    return 0


# ---------------------------------------------------------- what RSL pays
def _learn(
    strategy: Strategy, scenario: table1.Scenario, config: table1.Config, stream: int, runs: list[int] | None = None
) -> np.ndarray:
    """Mean-policy reward (updates + 1, seeds) of a batched strategy on the scenario's per-seed tasks.

    ``stream``: the method's learning stream in the study (DL 0, SL 1, RSL 2); ``runs``: the seeds' indices.
    """
    reward = REWARDS[scenario.task.objective]
    targets = [np.stack([t.targets[j] for t in scenario.tasks]) for j in range(len(scenario.task.targets))]
    index = list(table1.SCENARIOS).index(scenario.key)
    rngs = [
        seeded_rng(config.seed, table1.LEARN_STREAM, index, stream, i)
        for i in (range(config.seeds) if runs is None else runs)
    ]
    policy = np.empty((config.updates + 1, len(rngs)))
    policy[0] = reward(*strategy.mean_trajectories_batch(), *targets)
    for k in range(config.updates):
        proposal = strategy.propose_batch(config.rollouts, rngs)
        strategy.update_batch(proposal, reward(proposal.left, proposal.right, *[t[:, None] for t in targets]))
        policy[k + 1] = reward(*strategy.mean_trajectories_batch(), *targets)
    return policy


def _path_distance(surface, reference: np.ndarray) -> float:
    """RMS distance [m] of a path (N, 3) from a surface (through the midpoint of a point and its mirror)."""
    return float(np.sqrt(np.mean(np.sum((project_onto(surface, reference) - reference) ** 2, axis=-1))))


def rsl(keys: list[str], refine: bool) -> int:
    config = table1.Config(m_steps=("kl_split",), refine=refine)
    at = [a for a in table1.AT if a > 0]
    print(
        f"mean-policy reward, mean over {config.seeds} seeds, at "
        + "/".join(map(str, at))
        + " updates (M-step kl_split, "
        f"rho_0 {'refined' if refine else 'not refined'})"
    )
    for key in keys:
        sc = table1.build_scenario(config, key)
        kind = type(sc.surface)
        moved = np.mean([_path_distance(sc.surface, t.reference) for t in sc.tasks])
        start_cov = sc.surface_cov + SURFACE_MIN_VARIANCE * np.eye(sc.surface.n_params)
        draws = np.random.default_rng(0).multivariate_normal(sc.surface.params, start_cov, size=200)
        scatter = np.median([_path_distance(kind.from_params(q), sc.task.reference) for q in draws])
        print(
            f"\n{key}: rho_0 = {sc.surface.describe()}; the true surfaces move the reference {100 * moved:.2f} cm "
            "(rms, mean "
            f"over seeds) off rho_0; RSL's sampled start surfaces lie {100 * scatter:.2f} cm (rms, median) off the "
            "design reference"
        )
        common = {
            "n_runs": config.seeds,
            "epsilon": config.epsilon,
            "reuse": config.reuse,
            "cov_share": config.cov_share,
        }
        variants: list[tuple[str, Strategy, int]] = [
            ("DL", make_strategy("DL", sc.promp_left, sc.promp_right, **common), 0)
        ]
        for label, scale in (
            ("RSL", 1.0),
            ("RSL, surface cov x0 (floor only)", 0.0),
            ("RSL, surface cov x0.25", 0.25),
            ("RSL, surface cov x4", 4.0),
        ):
            variants.append(
                (label, make_strategy("RSL", sc.promp_left, None, sc.surface, scale * sc.surface_cov, **common), 2)
            )
        oracle = make_strategy("RSL", sc.promp_left, None, sc.surface, sc.surface_cov, **common)
        n = oracle.promp.n_weights
        for b, task in enumerate(sc.tasks):  # every run's mean surface: its true surface
            oracle._reps[0].mean[b, n:] = task.surface.params
        variants += [
            ("RSL started at the true surface", oracle, 2),
            ("SL on rho_0", make_strategy("SL", sc.promp_left, None, sc.surface, **common), 1),
        ]
        for label, strategy, stream in variants:
            policy = _learn(strategy, sc, config, stream)
            print(f"  {label:34s} " + " ".join(f"{policy[a].mean():8.3g}" for a in at), flush=True)
        true_sl = []
        for b, task in enumerate(sc.tasks):  # one run per seed: SL's surface is shared by its runs
            one = replace(sc, tasks=[task])
            true_sl.append(
                _learn(
                    make_strategy("SL", sc.promp_left, None, task.surface, **{**common, "n_runs": 1}),
                    one,
                    config,
                    1,
                    [b],
                )[:, 0]
            )
        print(
            f"  {'SL on the true surface':34s} " + " ".join(f"{np.array(true_sl)[:, a].mean():8.3g}" for a in at),
            flush=True,
        )
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mstep", action="store_true", help="compare the REPS M-steps instead of timing the study")
    parser.add_argument(
        "--rsl",
        nargs="*",
        metavar="SCENARIO",
        choices=[k for k in table1.SCENARIOS if k.endswith("_unknown")],
        help="what RSL pays on unknown surfaces (default: plane, sphere, cylinder)",
    )
    parser.add_argument("--no-refine", action="store_true", help="--rsl with the estimate as rho_0 (not refined)")
    args = parser.parse_args()
    if args.rsl is not None:
        return rsl(args.rsl or ["plane_unknown", "sphere_unknown", "cylinder_unknown"], not args.no_refine)
    return mstep() if args.mstep else timing()


if __name__ == "__main__":
    sys.exit(main())

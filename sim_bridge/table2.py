"""The towel-folding study of Section V-B (Table II, Fig. 9), without ROS.

Protocol: ``--demos`` teacher demonstrations (:func:`towel_task.demos`, drawn
once per root seed: every run starts from the same policy), ProMPs with
``M = 15``, ``h = 0.0167``, a symmetry plane estimated from the
demonstrations (RSL explores its parameters with their estimated
covariance); DL and RSL learn for ``--updates`` REPS updates of
``--rollouts`` rollouts, each reusing the previous ``--reuse``, in ``--seeds``
independent runs. Every rollout is executed and scored by
:meth:`towel_task.TowelTask.evaluate` as the node system would. Iteration
``k`` (0 = START) draws the rollouts of the policy after ``k`` updates; every
iteration also scores the mean policy.

Reported statistic: ``mean`` / ``std`` are the mean ± sample std over the
seeds of each iteration's mean rollout reward (the paper's Table II
summarizes the rollouts of one real-robot run); ``rollout_spread`` (the std
over an iteration's rollouts, mean over the seeds) is the quantity
comparable with the paper's ±. Common random numbers: rollout ``r`` of
iteration ``k`` of run ``i`` gets the same towel and camera noise for both
methods. Every random stream comes from ``SeedSequence([seed, stream, ...])``
and a rollout's score depends only on its paths and its stream, so the
results do not depend on ``--workers`` or ``--ray`` (:mod:`~symlearn_ros.experiments.ray_jobs`).

Writes ``table2.json`` (docs/design.md §7 schema), ``table2.md`` (ours next to the
paper's, per-iteration diagnostics, the paper's claims with p-values),
``rewards_towel_fold.png`` (Fig. 9 style), ``towel_strip_<method>.png``
(run 0's mean-policy fold at START, after one update and at the end) and
``towel_fold_<method>.mp4`` (the roof camera during run 0's final
mean-policy rollout).
``docs/towel.md`` discusses the results.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, as_completed
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from sim_bridge import towel_task
from sim_bridge.towel_scene import reference_fold_path
from sim_bridge.towel_task import FoldShape, TowelTask
from symlearn_ros import towel_fold
from symlearn_ros.experiments import study
from symlearn_ros.experiments.study import COLORS, Setup, load_paper_tables, seeded_rng
from symlearn_ros.learning import STRATEGIES, demonstrated_start, make_strategy
from symlearn_ros.markdown import markdown_table
from symlearn_ros.perception.towel_reward import A_REF, B_REF
from symlearn_ros.reps import DEFAULT_COV_SHARE
from symlearn_ros.validation import positive_int
from symlearn_ros.video import write_mp4

#: Key of the study in ``table2.json`` (the task name, docs/design.md §7).
SCENARIO = "towel_fold"
#: Methods compared (Table II).
METHODS = ("DL", "RSL")
#: Frame rate [Hz of sim time] and times [s from the rollout's start] of the final mean policy's video
#: (then its scoring frame): the fold and the settling towel.
VIDEO_RATE = 10.0
VIDEO_TIMES = tuple(np.arange(0.0, towel_fold.DURATION + towel_fold.SETTLE_TIME - 1e-9, 1.0 / VIDEO_RATE))
#: Iterations at which Table II reports the rewards (START, 1 .. 5 updates).
AT = (0, 1, 2, 3, 4, 5)
#: Independent random streams of the study (first entry after the root seed).
DEMO_STREAM, LEARN_STREAM, SCORE_STREAM, FLAT_STREAM, REFERENCE_STREAM = 1, 3, 4, 5, 6
#: A learned fold is "a fold" if its bounding rectangle's sides are within this
#: relative error of ``(A_r, B_r)`` ...
SIDE_TOLERANCE = 0.10
#: ... and its wrinkle indicator is at most this multiple of the flat towel's
#: (the ideal scripted fold, with its crease, measures 1.2 times the flat towel).
FLAT_TOLERANCE = 1.5


@dataclass(frozen=True)
class Config:
    """Settings of one study (see :func:`add_arguments` for their meaning)."""

    seeds: int = 5
    updates: int = towel_fold.UPDATES
    rollouts: int = towel_fold.ROLLOUTS
    reuse: int = towel_fold.REUSE
    epsilon: float = towel_fold.EPSILON
    m_step: str = towel_fold.M_STEP
    cov_share: float = DEFAULT_COV_SHARE
    n_basis: int = towel_fold.N_BASIS
    width: float = towel_fold.WIDTH
    demos: int = 5
    exploration: float = towel_fold.EXPLORATION
    seed: int = 0
    refine: bool = True
    grasp_start: bool = True

    def __post_init__(self) -> None:
        study.check_settings(self, {"rollouts": 2})

    @property
    def at(self) -> list[int]:
        """The Table II iterations that this run reaches."""
        return [a for a in AT if a <= self.updates]

    @property
    def strip_at(self) -> tuple[int, ...]:
        """Iterations of the image strips: START, after the first update, final."""
        return (0, 1, self.updates) if self.updates > 1 else (0, self.updates)

    @property
    def n_scores(self) -> int:
        """Rollouts scored by the study (learning rollouts, mean policies, flat towels, reference fold)."""
        return len(METHODS) * (self.updates + 1) * self.seeds * (self.rollouts + 1) + self.seeds + 1


def build_setup(config: Config) -> Setup:
    """Demonstrations, ProMPs and the symmetry plane estimate of a study (``surface_cov`` of shape (4, 4))."""
    left, right = towel_task.demos(config.demos, seeded_rng(config.seed, DEMO_STREAM))
    return study.fit_setup(
        left,
        right,
        "plane",
        n_basis=config.n_basis,
        width=config.width,
        exploration=config.exploration,
        refine=config.refine,
    )


# ------------------------------------------------------------------ scoring
@dataclass(frozen=True)
class Job:
    """One towel rollout to score.

    Attributes
    ----------
    left, right : numpy.ndarray, shape (N_t, 3) or None
        Gripper paths [m]; None for the flat towel (no motion).
    entropy : tuple of int
        Seeds the towel and the camera (``SeedSequence(entropy)``).
    keep_image : bool
        Return the final colour image.
    video : bool
        Return the colour frames of the rollout (:data:`VIDEO_TIMES`).
    """

    left: np.ndarray | None
    right: np.ndarray | None
    entropy: tuple[int, ...]
    keep_image: bool = False
    video: bool = False


@dataclass(frozen=True)
class Score:
    """The outcome of a :class:`Job`, small enough to send between processes.

    Attributes
    ----------
    reward : float
        Eq. (11), or the failure reward.
    failure : str
        Why the rollout failed (``""`` if it did not).
    slipped : bool
        The rollout was executed and the cloth slid in a gripper.
    lost : bool
        The rollout was executed and a gripper ended it holding no cloth.
    shape : FoldShape or None
        Bounding rectangle and wrinkle indicator (None if the towel was not scored).
    rgb : numpy.ndarray, shape (H, W, 3), uint8, or None
        Final colour image (only if the job asked for it).
    frames : tuple of numpy.ndarray
        Colour frames at :data:`VIDEO_TIMES`, then the final one (only if the job asked for a video).
    """

    reward: float
    failure: str = ""
    slipped: bool = False
    lost: bool = False
    shape: FoldShape | None = None
    rgb: np.ndarray | None = None
    frames: tuple[np.ndarray, ...] = ()


_TASK: TowelTask | None = None


def _init_worker() -> None:
    global _TASK
    _TASK = TowelTask()


def score(job: Job, task: TowelTask | None = None) -> Score:
    """Score a job with ``task`` (default: the worker process's task)."""
    scorer = _TASK if task is None else task
    if scorer is None:
        raise ValueError("score needs a task outside a worker process")
    rng = seeded_rng(*job.entropy)
    if job.left is None:
        return Score(0.0, shape=scorer.flat_shape(rng))
    out = scorer.evaluate(job.left, job.right, rng, VIDEO_TIMES if job.video else ())
    slipped, lost = bool(out.slipped.any()), out.lost
    if not out.ok:
        return Score(out.reward, out.failure, slipped, lost)
    assert out.rgb is not None and out.depth is not None
    frames = tuple(out.snapshots[t][0] for t in sorted(out.snapshots)) + (out.rgb,) if job.video else ()
    return Score(
        out.reward, "", slipped, lost, scorer.measure(out.rgb, out.depth), out.rgb if job.keep_image else None, frames
    )


@contextmanager
def _scorer(workers: int, bar, ray: str | None = None) -> Iterator[Callable[[Sequence[Job]], list[Score]]]:
    """A function scoring jobs in order on ``workers`` processes (1: in this process) or on Ray, advancing ``bar``.

    ``ray``: the address of a Ray cluster whose tasks score the jobs
    (:func:`~symlearn_ros.experiments.study.job_pool`); ``workers`` is then ignored.
    """
    if workers == 1 and ray is None:
        task = TowelTask()

        def serial(jobs: Sequence[Job]) -> list[Score]:
            out = []
            for job in jobs:
                out.append(score(job, task))
                bar.update()
            return out

        yield serial
        return
    with study.job_pool(workers, ray, _init_worker) as pool:

        def parallel(jobs: Sequence[Job]) -> list[Score]:
            futures: list[Future[Score]] = [pool.submit(score, job) for job in jobs]
            for _ in as_completed(futures):
                bar.update()
            return [f.result() for f in futures]

        yield parallel


# ------------------------------------------------------------------- study
@dataclass
class MethodResult:
    """Learning curves of one method over all seeds.

    Attributes
    ----------
    method : str
    rollout : numpy.ndarray, shape (updates + 1, seeds, rollouts)
        Reward of every rollout, iteration ``k`` drawn after ``k`` updates.
    slipped, lost, failed : numpy.ndarray, shape (updates + 1, seeds, rollouts), bool
        The cloth slid in a gripper / a gripper ended holding no cloth / the
        rollout was not executed.
    kl, sample_kl : numpy.ndarray, shape (updates, seeds)
        ``KL(new || old)`` of each update and the KL of its sample weights [nats].
    path_std : numpy.ndarray, shape (updates + 1, seeds)
        Standard deviation of the rollouts' gripper positions about their mean
        path, averaged over samples, axes and arms [m] (how much the policy explores).
    policy : numpy.ndarray, shape (updates + 1, seeds)
        Reward of the mean policy after ``k`` updates.
    policy_shape : numpy.ndarray, shape (updates + 1, seeds, 3)
        Its towel's bounding rectangle sides ``a``, ``b`` [m] and wrinkle
        indicator (NaN if not scored).
    images : dict of int to numpy.ndarray, shape (H, W, 3)
        Colour image of run 0's mean-policy fold at the :attr:`Config.strip_at` iterations.
    video : list of numpy.ndarray, each (H, W, 3)
        Colour frames of run 0's final mean-policy rollout (:class:`Score` ``frames``).
    n_params : int
        Dimension of the searched parameter vector.
    """

    method: str
    rollout: np.ndarray
    slipped: np.ndarray
    lost: np.ndarray
    failed: np.ndarray
    kl: np.ndarray
    sample_kl: np.ndarray
    path_std: np.ndarray
    policy: np.ndarray
    policy_shape: np.ndarray
    images: dict[int, np.ndarray] = field(default_factory=dict)
    video: list[np.ndarray] = field(default_factory=list)
    n_params: int = 0


@dataclass(frozen=True)
class StudyResult:
    """Everything a study measured.

    Attributes
    ----------
    config : Config
    methods : dict of str to MethodResult
        In the order of :data:`METHODS`.
    flat : list of FoldShape
        The flat, unfolded towel seen by each run's camera (length seeds).
    reference : Score
        The scripted ideal fold (``reference_fold_path``).
    seconds : float
        Wall time of the study [s].
    refinement : dict or None
        :meth:`~symlearn_ros.estimation.Refinement.record` of the symmetry
        plane's refinement (None if not refined); every seed shares it.
    """

    config: Config
    methods: dict[str, MethodResult]
    flat: list[FoldShape]
    reference: Score
    seconds: float
    refinement: dict | None = None


def _shape_row(s: Score) -> list[float]:
    return [np.nan] * 3 if s.shape is None else [s.shape.a, s.shape.b, s.shape.slope]


def run_study(config: Config, workers: int = 2, progress: bool = True, ray: str | None = None) -> StudyResult:
    """Learn the towel fold with DL and RSL for every seed; score on ``workers`` processes (or on Ray).

    Parameters
    ----------
    config : Config
    workers : int
        Worker processes scoring the rollouts (without ``ray``; 1: in this process).
    progress : bool
        Show a progress bar.
    ray : str, optional
        Address of a Ray cluster whose tasks score the rollouts
        (:func:`~symlearn_ros.experiments.study.job_pool`).

    Returns
    -------
    StudyResult
        Identical for any ``workers`` and on Ray (given ``config``).
    """
    n_workers = positive_int(workers, "workers")
    tic = time.perf_counter()
    setup = build_setup(config)
    b, r, u = config.seeds, config.rollouts, config.updates
    strategies = {
        m: make_strategy(
            m,
            setup.promp_left,
            setup.promp_right,
            setup.surface,
            setup.surface_cov,
            epsilon=config.epsilon,
            reuse=config.reuse,
            cov_share=config.cov_share,
            m_step=config.m_step,
            n_steps=towel_fold.N_STEPS,
            n_runs=b,
            surface_min_variance=towel_fold.SURFACE_MIN_VARIANCE,
            start=demonstrated_start(setup.left_demos, setup.right_demos) if config.grasp_start else None,
        )
        for m in METHODS
    }
    rngs = {m: [seeded_rng(config.seed, LEARN_STREAM, STRATEGIES.index(m), i) for i in range(b)] for m in METHODS}
    flags = (u + 1, b, r)
    results = {
        m: MethodResult(
            m,
            np.empty(flags),
            np.zeros(flags, bool),
            np.zeros(flags, bool),
            np.zeros(flags, bool),
            np.full((u, b), np.nan),
            np.full((u, b), np.nan),
            np.empty((u + 1, b)),
            np.empty((u + 1, b)),
            np.empty((u + 1, b, 3)),
            n_params=strategies[m].n_params,
        )
        for m in METHODS
    }
    bar = study.progress_bar(config.n_scores, "table2", "rollout", progress)
    with _scorer(min(n_workers, config.n_scores), bar, ray) as run_jobs:
        extra = [Job(None, None, (config.seed, FLAT_STREAM, i)) for i in range(b)]
        extra.append(Job(*reference_fold_path(towel_fold.N_STEPS), (config.seed, REFERENCE_STREAM)))
        for k in range(u + 1):
            # Slot j < r: rollout j; slot r: the mean policy. The same streams for both methods.
            proposals = {m: strategy.propose_batch(r, rngs[m]) for m, strategy in strategies.items()}
            jobs = list(extra) if k == 0 else []
            for m, strategy in strategies.items():
                mean_left, mean_right = strategy.mean_trajectories_batch()
                p = proposals[m]
                for i in range(b):
                    jobs += [Job(p.left[i, j], p.right[i, j], (config.seed, SCORE_STREAM, i, k, j)) for j in range(r)]
                    jobs.append(
                        Job(
                            mean_left[i],
                            mean_right[i],
                            (config.seed, SCORE_STREAM, i, k, r),
                            keep_image=i == 0 and k in config.strip_at,
                            video=i == 0 and k == u,
                        )
                    )
            scores = run_jobs(jobs)
            if k == 0:
                flat, reference = [x.shape for x in scores[:b]], scores[b]
                scores = scores[b + 1 :]
            for n, m in enumerate(METHODS):
                res = results[m]
                block = scores[n * b * (r + 1) : (n + 1) * b * (r + 1)]
                res.path_std[k] = path_std(proposals[m].left, proposals[m].right)
                for i in range(b):
                    runs, mean = block[i * (r + 1) : i * (r + 1) + r], block[i * (r + 1) + r]
                    res.rollout[k, i] = [x.reward for x in runs]
                    res.slipped[k, i] = [x.slipped for x in runs]
                    res.lost[k, i] = [x.lost for x in runs]
                    res.failed[k, i] = [bool(x.failure) for x in runs]
                    res.policy[k, i] = mean.reward
                    res.policy_shape[k, i] = _shape_row(mean)
                    if mean.rgb is not None:
                        res.images[k] = mean.rgb
                    if mean.frames:
                        res.video = list(mean.frames)
                if k < u:
                    info = strategies[m].update_batch(proposals[m], res.rollout[k])
                    res.kl[k], res.sample_kl[k] = info.kl, info.sample_kl
    bar.close()
    return StudyResult(config, results, flat, reference, time.perf_counter() - tic, study.refinement_record(setup, b))


def path_std(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Spread of proposed rollouts in path space: std over the rollouts, mean over samples, axes and arms.

    Parameters
    ----------
    left, right : numpy.ndarray, shape (B, R, N_t, 3)
        Gripper paths [m] of ``R`` rollouts of ``B`` runs.

    Returns
    -------
    numpy.ndarray, shape (B,)
        [m]
    """
    both = np.stack([left, right])  # (2, B, R, N_t, 3)
    return both.std(axis=2, ddof=1).mean(axis=(0, 2, 3))


# ------------------------------------------------------------------ results
def _summary(res: MethodResult, at: list[int]) -> dict:
    """A method's ``table2.json`` entry (docs/design.md §7 keys first; lists over the iterations 0 .. updates).

    ``mean``/``std`` at ``at`` and ``curve_mean``/``curve_std``: each iteration's mean rollout reward over the
    seeds; ``rollout_spread``: the std over an iteration's rollouts, mean over the seeds; ``policy_mean``/
    ``policy_std``: the mean policy's reward; ``kept_mean``: mean reward of the rollouts that kept the towel
    (None if none did); ``slipped``/``lost``/``failed``: shares of the rollouts; ``kl``/``sample_kl``: the
    update made from the iteration's rollouts (mean over the seeds; None for the last iteration, which feeds
    no update); ``path_std``: :func:`path_std` [m], mean over the seeds; ``final_policy``: the final mean
    policies' rectangle sides and wrinkle indicator per seed; ``rollouts``: every rollout's reward
    [iteration][seed][rollout], so that a spread can be traced to the rollouts that make it.
    """
    means = res.rollout.mean(axis=2)  # (updates + 1, seeds): each iteration's mean rollout reward
    return {
        **study.curve_summary(means, at),
        "rollout_spread": res.rollout.std(axis=2, ddof=1).mean(axis=1).tolist(),
        "policy_mean": res.policy.mean(axis=1).tolist(),
        "policy_std": study.sample_std(res.policy).tolist(),
        "kept_mean": [float(x[c].mean()) if c.any() else None for x, c in zip(res.rollout, ~(res.lost | res.failed))],
        "slipped": res.slipped.mean(axis=(1, 2)).tolist(),
        "lost": res.lost.mean(axis=(1, 2)).tolist(),
        "failed": res.failed.mean(axis=(1, 2)).tolist(),
        "kl": [*res.kl.mean(axis=1).tolist(), None],
        "sample_kl": [*res.sample_kl.mean(axis=1).tolist(), None],
        "path_std": res.path_std.mean(axis=1).tolist(),
        "final_policy": {name: res.policy_shape[-1, :, j].tolist() for j, name in enumerate(("a", "b", "slope"))},
        "n_params": res.n_params,
        "rollouts": res.rollout.tolist(),
    }


def fold_check(shape: np.ndarray, flat_slope: np.ndarray, a_ref: float, b_ref: float) -> dict:
    """Whether final mean policies fold the towel: sides near ``(A_r, B_r)`` and flat.

    Parameters
    ----------
    shape : numpy.ndarray, shape (seeds, 3)
        Sides ``a >= b`` [m] and wrinkle indicator of each run's final mean policy
        (NaN: the towel was not scored).
    flat_slope : numpy.ndarray, shape (seeds,)
        Wrinkle indicator of the flat towel under each run's camera.
    a_ref, b_ref : float
        Reference sides [m].

    Returns
    -------
    dict
        ``side_error`` (seeds, 2): relative errors of ``a`` and ``b``;
        ``slope_ratio`` (seeds,): wrinkle indicator over the flat towel's;
        ``sides_ok``, ``flat_ok`` (seeds,) bool; ``holds``: every run passes both.
    """
    s = np.asarray(shape, dtype=float)
    err = np.abs(s[:, :2] / [a_ref, b_ref] - 1.0)
    ratio = s[:, 2] / np.asarray(flat_slope, dtype=float)
    sides_ok = np.all(err <= SIDE_TOLERANCE, axis=1)  # NaN compares False
    flat_ok = ratio <= FLAT_TOLERANCE
    return {
        "side_error": err.tolist(),
        "slope_ratio": ratio.tolist(),
        "sides_ok": sides_ok.tolist(),
        "flat_ok": flat_ok.tolist(),
        "holds": bool(np.all(sides_ok & flat_ok)),
    }


def evaluate_claims(result: StudyResult) -> dict:
    """The paper's claims on the towel (Section V-B) checked on our study.

    Returns
    -------
    dict
        * ``start``, ``after_first_update``, ``end``: at iterations 0, 1 and
          the last, ``difference`` = mean over the seeds of RSL's mean rollout
          reward minus DL's (> 0: RSL ahead), ``p`` the one-sided Welch
          p-value of "RSL better" over the seeds, and the same for the mean
          policy (``policy_difference``, ``policy_p``). The paper: RSL behind
          at START (-6.80 against -4.82), ahead from the first update on.
        * ``rsl_ahead_after_first_update``, ``rsl_ahead_at_end``: whether the
          two differences are > 0 (on the mean);
        * ``spread``: per method, the within-iteration standard deviation of
          the rollout rewards (mean over the seeds) at START and at the end;
        * ``fold``: per method, :func:`fold_check` of the final mean policies;
        * ``holds``: both "ahead" claims and both methods' folds hold.
    """
    dl, rsl = result.methods["DL"], result.methods["RSL"]

    def compare(k: int) -> dict:
        a, b = rsl.rollout[k].mean(axis=1), dl.rollout[k].mean(axis=1)
        return {
            "iteration": k,
            "difference": float(a.mean() - b.mean()),
            "p": study.welch_p(a, b),
            "policy_difference": float(rsl.policy[k].mean() - dl.policy[k].mean()),
            "policy_p": study.welch_p(rsl.policy[k], dl.policy[k]),
        }

    first, end = compare(1), compare(result.config.updates)
    flat = np.array([f.slope for f in result.flat])
    folds = {m: fold_check(r.policy_shape[-1], flat, A_REF, B_REF) for m, r in result.methods.items()}
    ahead_first, ahead_end = first["difference"] > 0, end["difference"] > 0
    return {
        "start": compare(0),
        "after_first_update": first,
        "end": end,
        "rsl_ahead_after_first_update": ahead_first,
        "rsl_ahead_at_end": ahead_end,
        "spread": {
            m: {
                "start": float(r.rollout[0].std(axis=1, ddof=1).mean()),
                "end": float(r.rollout[-1].std(axis=1, ddof=1).mean()),
            }
            for m, r in result.methods.items()
        },
        "fold": folds,
        "holds": bool(ahead_first and ahead_end and all(f["holds"] for f in folds.values())),
    }


def build_json(result: StudyResult, claims: dict) -> dict:
    """The ``table2.json`` document (docs/design.md §7 schema, plus ``settings``, ``references`` and ``claims``)."""
    config = result.config
    ref = result.reference
    return {
        "protocol": {
            **study.protocol(config, "reuse"),
            "statistic": "mean ± sample std over the seeds of each iteration's mean rollout reward",
        },
        "settings": asdict(config),
        "scenarios": {SCENARIO: {m: _summary(r, config.at) for m, r in result.methods.items()}},
        "paper": {SCENARIO: load_paper_tables()["table2"][SCENARIO]},
        "references": {
            "a_ref": A_REF,
            "b_ref": B_REF,
            "flat_slope": [f.slope for f in result.flat],
            "reference_fold": {
                "reward": ref.reward,
                "slipped": ref.slipped,
                **({} if ref.shape is None else asdict(ref.shape)),
            },
        },
        "claims": claims,
        "refinement": {SCENARIO: result.refinement},
        "seconds": result.seconds,
    }


def _yes(flag: bool) -> str:
    return "yes" if flag else "**no**"


def _p(value: float) -> str:
    return f"{value:.2g}" if value < 0.01 else f"{value:.2f}"


def build_markdown(doc: dict, total_seconds: float) -> str:
    """``table2.md``: our table next to the paper's, diagnostics and the claims."""
    proto, settings = doc["protocol"], doc["settings"]
    methods = doc["scenarios"][SCENARIO]
    paper = doc["paper"][SCENARIO]
    at = next(iter(methods.values()))["at"]
    header = ["method", "source"] + [study.iteration_label(a) for a in at]
    lines = [
        "# Table II: reward while learning to fold a towel",
        "",
        f"`ours`: mean ± std over {proto['seeds']} seeds of each iteration's mean reward over its "
        f"{proto['rollouts']} rollouts (eq. 11, 0 is best; iteration k: the policy after k updates). "
        f"ProMPs M = {proto['n_basis']}, h = {proto['width']}, exploration variance {settings['exploration']:g} m²; "
        f"{settings['demos']} demonstrations, estimated symmetry plane"
        f"{' refined by eq. (8)' if settings.get('refine', True) else ''}; rollouts start "
        f"{'at the demonstrated grasp points' if settings.get('grasp_start', True) else 'where sampled'}; "
        f"{proto['updates']} updates × "
        f"{proto['rollouts']} rollouts reusing the previous {proto['reuse']}; REPS epsilon = {settings['epsilon']}, "
        f"M-step `{settings['m_step']}`. "
        "`paper`: Table II as printed (one real-robot run; its ± is the spread over the rollouts, comparable with "
        "our *rollout spread* below, not with our ± over seeds).",
        "",
        *markdown_table(
            header, [r for m, res in methods.items() for r in study.comparison_rows([m], res, paper[m], at)]
        ),
        "",
        "## Per iteration (ours)",
        "",
        *_per_iteration_table(methods),
        "",
        "*mean policy*: reward of the policy mean (no exploration), mean ± std over the seeds; *rollout spread*: "
        "std over an iteration's rollouts, mean over the seeds; *rollouts that kept the towel*: mean reward of the "
        "rollouts (all seeds) that were executed and ended with cloth in both grippers; *cloth slid*: share of the "
        "rollouts in which the towel's pull exceeded a grip's friction at least once; *towel lost*: a gripper "
        "ended holding nothing (it closed beside the towel, or the cloth slid out); *refused*: not executed, "
        f"reward {towel_task.FAILURE_REWARD:g}; *path std*: std of the rollouts' gripper positions about their mean "
        "path; *KL*: of the update made from that iteration's rollouts (mean over the seeds).",
        "",
        *_claims_section(doc["claims"], doc["references"], methods),
    ]
    lines += study.markdown_footer(
        "Plots: `rewards_towel_fold.png` (Fig. 9 style: −R on a log scale, mean and 95 % CI of the mean over the "
        "seeds, the band's lower edge clipped at 1 % of the mean; left the mean rollout reward with the paper's "
        "Table II, right the mean policy's), `towel_strip_<method>.png` (roof-camera colour image of run 0's "
        "mean-policy fold at START, after the first update and at the end) and the roof camera's video of run 0's "
        f"final mean-policy rollout at {VIDEO_RATE:g} frames per second of sim time: "
        + ", ".join(f"[{m}](towel_fold_{m}.mp4)" for m in METHODS)
        + ".",
        total_seconds,
    )
    return "\n".join(lines)


def _per_iteration_table(methods: dict[str, dict]) -> list[str]:
    """Our diagnostics per iteration: mean policy, rollout spread, towel kept, slid and lost, refused, KL."""
    n_iter = len(next(iter(methods.values()))["curve_mean"])
    rows = []
    for m, res in methods.items():
        quantities = {
            "mean policy": [study.format_mean_std(a, b) for a, b in zip(res["policy_mean"], res["policy_std"])],
            "rollout spread": [f"{v:.2f}" for v in res["rollout_spread"]],
            "rollouts that kept the towel": ["—" if v is None else f"{v:.2f}" for v in res["kept_mean"]],
            "cloth slid in a grip": [f"{100 * v:.0f} %" for v in res["slipped"]],
            "towel lost by a grip": [f"{100 * v:.0f} %" for v in res["lost"]],
            "refused (workspace, IK, limits)": [f"{100 * v:.0f} %" for v in res["failed"]],
            "path std [mm]": [f"{1e3 * v:.2f}" for v in res["path_std"]],
            "KL(new ‖ old) [nats]": ["—" if v is None else f"{v:.3g}" for v in res["kl"]],
            "sample-weight KL [nats]": ["—" if v is None else f"{v:.3g}" for v in res["sample_kl"]],
        }
        rows += [[m, label, *cells] for label, cells in quantities.items()]
    return markdown_table(["method", "quantity", *map(str, range(n_iter))], rows)


def _claims_section(c: dict, refs: dict, methods: dict[str, dict]) -> list[str]:
    """The paper's claims on our study (:func:`evaluate_claims`): RSL against DL, then the fold of every seed."""
    rf = refs["reference_fold"]
    claims = [
        ["START (paper: RSL behind)", c["start"], "—"],
        ["RSL ahead after the first update", c["after_first_update"], _yes(c["rsl_ahead_after_first_update"])],
        ["RSL ahead at the end", c["end"], _yes(c["rsl_ahead_at_end"])],
    ]
    return [
        "## The paper's claims on our study",
        "",
        *markdown_table(
            ["claim", "RSL − DL, rollouts (p)", "RSL − DL, mean policy (p)", "holds"],
            [
                [
                    claim,
                    f"{e['difference']:+.2f} ({_p(e['p'])})",
                    f"{e['policy_difference']:+.2f} ({_p(e['policy_p'])})",
                    holds,
                ]
                for claim, e, holds in claims
            ],
        ),
        "",
        '*p*: one-sided Welch t-test of "RSL better than DL" over the seeds.',
        "",
        "Rollout spread START → end: "
        + "; ".join(f"{m} {v['start']:.2f} → {v['end']:.2f}" for m, v in c["spread"].items())
        + ".",
        "",
        f"The learned fold (final mean policy, every seed): bounding rectangle within {100 * SIDE_TOLERANCE:.0f} % of "
        f"A_r × B_r = {100 * refs['a_ref']:.1f} × {100 * refs['b_ref']:.1f} cm and wrinkle indicator at most "
        f"{FLAT_TOLERANCE} × the flat towel's (flat towel {np.mean(refs['flat_slope']):.3f}; the scripted ideal fold "
        f"{rf.get('slope', float('nan')):.3f}, reward {rf['reward']:.2f}).",
        "",
        *_fold_table(c["fold"], methods),
        "",
        f"All claims hold: {_yes(c['holds'])}.",
    ]


def _fold_table(fold: dict[str, dict], methods: dict[str, dict]) -> list[str]:
    """The final mean policy's fold of every method and seed: rectangle, side errors, wrinkles, verdict."""
    rows = []
    for m, res in methods.items():
        check, final = fold[m], res["final_policy"]
        for i, (a, b) in enumerate(zip(final["a"], final["b"])):
            err = check["side_error"][i]
            rows.append(
                [
                    m,
                    i,
                    f"{100 * a:.1f} × {100 * b:.1f}",
                    f"{100 * err[0]:.0f} %, {100 * err[1]:.0f} %",
                    f"{check['slope_ratio'][i]:.2f}",
                    _yes(check["sides_ok"][i] and check["flat_ok"][i]),
                ]
            )
    return markdown_table(["method", "seed", "A × B [cm]", "side errors", "wrinkle / flat", "fold"], rows)


# -------------------------------------------------------------------- plots
def _plot_rewards(ax, result: StudyResult, policy: bool, paper: dict | None) -> None:
    """Fig. 9 style: −R (log scale) per iteration, mean and 95 % CI of the mean over the seeds.

    ``policy`` selects the mean-policy reward instead of the mean rollout
    reward; ``paper`` (Table II) adds its values with their ± as dots.
    """
    for m, res in result.methods.items():
        values = res.policy if policy else res.rollout.mean(axis=2)  # (iterations, seeds)
        study.plot_cost_band(ax, values, COLORS[m], f"{m} ({res.n_params} params)", "o-", ms=3)
        if paper is not None:
            study.plot_paper_points(
                ax, paper[m], COLORS[m], f"{m} paper (± std over rollouts)", shift=0.05, fmt="s", capsize=2
            )
    ax.set_title(
        ("mean-policy reward" if policy else "mean rollout reward") + f", {result.config.seeds} seeds", fontsize=10
    )
    study.finish_cost_axes(ax, "policy updates")


def _strip(path: Path, method: str, res: MethodResult, strip_at: Sequence[int]) -> Path:
    from symlearn_ros.perception.towel_reward import segment_towel

    plt = study.pyplot()
    frames = [res.images[k] for k in strip_at]
    towel = np.any([segment_towel(rgb) for rgb in frames], axis=0)
    rows, cols = np.flatnonzero(towel.any(axis=1)), np.flatnonzero(towel.any(axis=0))
    crop = np.s_[max(rows[0] - 30, 0) : rows[-1] + 30, max(cols[0] - 30, 0) : cols[-1] + 30]
    height, width = towel[crop].shape
    fig, axes = plt.subplots(
        1, len(frames), figsize=(3.4 * len(frames), 3.4 * height / width + 0.9), layout="constrained"
    )
    for ax, rgb, k in zip(axes, frames, strip_at):
        a, b, slope = res.policy_shape[k, 0]
        when = "START" if k == 0 else f"after {k} update{'s' if k > 1 else ''}"
        ax.imshow(rgb[crop])
        ax.set_title(
            f"{when}: R = {res.policy[k, 0]:.2f}\n{100 * a:.1f} × {100 * b:.1f} cm, wrinkle {slope:.3f}", fontsize=9
        )
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(
        f"{method}: mean policy of run 0, roof camera (A_r × B_r = {100 * A_REF:.0f} × {100 * B_REF:.0f} cm)",
        fontsize=10,
    )
    return study.save_figure(fig, path, 90, tight=False)


def write_plots(out: Path, result: StudyResult) -> list[Path]:
    """Reward curves (Fig. 9 style) and the towel image strips as PNG files."""
    plt = study.pyplot()
    paper = load_paper_tables()["table2"][SCENARIO]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    _plot_rewards(axes[0], result, False, paper)
    _plot_rewards(axes[1], result, True, None)
    axes[1].yaxis.set_tick_params(labelleft=True)
    fig.suptitle("Towel fold (Table II / Fig. 9): 95 % CI of the mean over the seeds", fontsize=10)
    path = study.save_figure(fig, out / f"rewards_{SCENARIO}.png", 110)
    videos = [write_mp4(out / f"towel_fold_{m}.mp4", r.video, VIDEO_RATE) for m, r in result.methods.items() if r.video]
    return (
        [path]
        + [_strip(out / f"towel_strip_{m}.png", m, r, result.config.strip_at) for m, r in result.methods.items()]
        + videos
    )


# ---------------------------------------------------------------------- CLI
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``symlearn experiment table2``."""
    study.add_study_arguments(
        parser,
        Config,
        demos_help="teacher demonstrations",
        plots_help="skip the PNG plots and image strips",
        workers_help="worker processes scoring the rollouts",
    )
    parser.add_argument(
        "--free-start",
        dest="grasp_start",
        action="store_false",
        help="start each rollout where its sampled trajectory starts, not at the towel's corners "
        "(the demonstrations' grasp points; symlearn_ros.learning.pin_start)",
    )


def config_from_args(args: argparse.Namespace) -> Config:
    """The :class:`Config` of parsed arguments."""
    return study.build_config(Config, args, grasp_start=args.grasp_start)


def _learn(config: Config, workers: int, progress: bool, ray: str | None) -> study.StudyOutput:
    """Run the study and evaluate it (:func:`run`)."""
    result = run_study(config, workers=workers, progress=progress, ray=ray)
    return study.StudyOutput(
        build_json(result, evaluate_claims(result)),
        lambda out: write_plots(out, result),
        f"{len(METHODS)} methods × {config.seeds} seeds, {config.n_scores} rollouts scored in {result.seconds:.1f} s",
    )


#: ``symlearn experiment table2`` and ``python -m sim_bridge.table2``.
COMMAND = study.StudyCommand("table2", __doc__.splitlines()[0], add_arguments, config_from_args, _learn, build_markdown)
run = COMMAND.run
main = COMMAND.main


if __name__ == "__main__":
    sys.exit(main())

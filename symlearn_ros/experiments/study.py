"""What the paper's studies share: :mod:`~symlearn_ros.experiments.table1` and :mod:`~sim_bridge.table2`.

* Seeded random streams (:func:`seeded_rng`) and the learning settings both
  configurations validate (:func:`check_settings`).
* The starting point of the learners: ProMPs and a symmetry estimate fitted
  to demonstrations and refined (:class:`Setup`, :func:`fit_setup`,
  :func:`refinement_record`).
* Where the jobs run (:func:`job_pool`: spawned worker processes, or the
  tasks of a Ray cluster with ``--ray``, :mod:`~symlearn_ros.experiments.ray_jobs`),
  with one BLAS thread each (:func:`one_blas_thread`), and progress bars
  (:func:`progress_bar`).
* Statistics over the seeds (:func:`sample_std`, :func:`ci95_halfwidth`,
  :func:`welch_p`, :func:`curve_summary`).
* The outputs: the paper's tables (:func:`load_paper_tables`), the JSON
  ``protocol`` entry (:func:`protocol`), Markdown cells, rows and footer
  (:func:`format_mean_std`, :func:`comparison_rows`, :func:`markdown_footer`;
  the tables: :func:`symlearn_ros.markdown.markdown_table`),
  reward plots (:func:`plot_cost_band`, :func:`plot_paper_points`,
  :func:`finish_cost_axes`, :func:`save_figure`).
* The command line: the shared options (:func:`add_study_arguments`,
  :func:`build_config`) and the run that writes ``<name>.json``, the plots
  and ``<name>.md`` (:class:`StudyCommand`).

Every random stream of a study is ``numpy.random.SeedSequence([seed, stream,
...])``, so its results depend on the root seed only, not on the number of
worker processes.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any, Generic, TypeVar

import numpy as np

from symlearn_ros.estimation import Refinement, estimate_surface, refine_estimate
from symlearn_ros.parent_death import end_with_parent
from symlearn_ros.promp import ProMP
from symlearn_ros.reps import M_STEPS, check_cov_share, check_epsilon, check_m_step
from symlearn_ros.surfaces import Surface
from symlearn_ros.validation import positive_float, positive_int

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure
    from tqdm import tqdm

ConfigT = TypeVar("ConfigT")

#: Line and band colour of every method in the plots.
COLORS = {"DL": "tab:blue", "SL": "tab:red", "RSL": "tab:green"}
#: Smallest accepted value of the integer settings :func:`check_settings` knows.
INT_SETTINGS = {"seeds": 2, "updates": 1, "rollouts": 1, "reuse": 0, "n_basis": 2, "n_steps": 2, "demos": 2, "seed": 0}
#: Command-line options that set a field of the study's configuration, in no particular order.
SETTING_OPTIONS = (
    "seeds",
    "updates",
    "rollouts",
    "reuse",
    "epsilon",
    "m_step",
    "cov_share",
    "demos",
    "exploration",
    "seed",
    "refine",
)
#: Help texts of the setting options but ``--demos`` (each study names its demonstrations); the default is appended.
SETTING_HELP = {
    "seeds": "independent runs per method",
    "updates": "REPS updates per run",
    "rollouts": "rollouts per update",
    "reuse": "rollouts of the previous update reused",
    "epsilon": "REPS KL bound per update",
    "m_step": "REPS M-step",
    "cov_share": "share of epsilon for the covariance",
    "exploration": "variance added to the ProMP weight covariance [m^2]",
    "seed": "root seed of all random streams",
    "refine": "do not refine the estimated symmetry by KL(ProMP2 || ProMP1^s) (refined by default)",
}
#: Setting options that take a float (the others take an int).
FLOAT_OPTIONS = frozenset({"epsilon", "cov_share", "exploration"})
#: Environment variables that set the thread count of the BLAS libraries.
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


# ------------------------------------------------------- settings and setup
def seeded_rng(seed: int, *keys: int) -> np.random.Generator:
    """The generator of one random stream of a study.

    Parameters
    ----------
    seed : int
        Root seed of the study (``--seed``).
    *keys : int
        The stream and its indices (scenario, method, run, ...).

    Returns
    -------
    numpy.random.Generator
        Seeded with ``numpy.random.SeedSequence([seed, *keys])``.
    """
    return np.random.default_rng(np.random.SeedSequence([seed, *keys]))


def check_settings(settings: object, minima: Mapping[str, int] | None = None) -> None:
    """Validate the learning settings of a study's configuration, field by field in declaration order.

    Parameters
    ----------
    settings : dataclass instance
        A study's configuration. Its integer fields named in
        :data:`INT_SETTINGS` must be at least their minimum there, ``width``
        and ``exploration`` [m²] finite and > 0, ``epsilon`` a valid KL bound,
        ``cov_share`` in (0, 1), ``m_step`` a known M-step; other fields are
        not checked.
    minima : mapping of str to int, optional
        Minimums that replace those of :data:`INT_SETTINGS`.

    Raises
    ------
    ValueError
        Naming the first field, in declaration order, that is out of range.
    """
    bounds = {**INT_SETTINGS, **(minima or {})}
    for f in fields(settings):  # type: ignore[arg-type]
        value = getattr(settings, f.name)
        if f.name in bounds:
            positive_int(value, f.name, minimum=bounds[f.name])
        elif f.name in ("width", "exploration"):
            positive_float(value, f.name)
        elif f.name == "epsilon":
            check_epsilon(value)
        elif f.name == "cov_share":
            check_cov_share(value)
        elif f.name == "m_step":
            check_m_step(value)


@dataclass(frozen=True)
class Setup:
    """What the learners of a study start from: demonstrations, ProMPs and a symmetry estimate.

    Attributes
    ----------
    left_demos, right_demos : numpy.ndarray, shape (K, N_t, 3)
        The demonstrations of both arms [m].
    promp_left, promp_right : ProMP
        Fitted to them, with the exploration variance.
    surface : Surface
        The symmetry ``rho_0`` estimated from them, refined unless asked not to.
    surface_cov : numpy.ndarray, shape (P, P)
        Covariance of the estimate's parameters (what RSL explores with).
    refinement : Refinement or None
        How the refinement moved the estimate (None if not refined).
    """

    left_demos: np.ndarray
    right_demos: np.ndarray
    promp_left: ProMP
    promp_right: ProMP
    surface: Surface
    surface_cov: np.ndarray
    refinement: Refinement | None


def fit_setup(
    left: np.ndarray,
    right: np.ndarray,
    surface_kind: str,
    *,
    n_basis: int,
    width: float,
    exploration: float,
    refine: bool = True,
) -> Setup:
    """Fit the ProMPs, estimate the symmetry of demonstrations and refine it (deterministic).

    Parameters
    ----------
    left, right : numpy.ndarray, shape (K, N_t, 3)
        The demonstrations of both arms [m].
    surface_kind : str
        Kind of the symmetry to estimate (see :func:`~symlearn_ros.estimation.estimate_surface`).
    n_basis : int
        Basis functions of the ProMPs (``M``).
    width : float
        Variance ``h`` of the Gaussian basis functions over the phase in [0, 1].
    exploration : float
        Variance added to the ProMPs' weight covariance [m²].
    refine : bool
        Refine the estimate with :func:`~symlearn_ros.estimation.refine_estimate`
        (``KL(ProMP_2 || ProMP_1^s)`` of these ProMPs, within the estimate's
        trust region), as the paper does after estimating.

    Returns
    -------
    Setup
        With the ProMPs fitted to ``left`` / ``right`` and the estimate of
        :func:`~symlearn_ros.estimation.estimate_surface`, refined if asked.
    """
    fit = {"n_basis": n_basis, "width": width, "min_variance": exploration}
    promp_left, promp_right = ProMP(**fit).fit(left), ProMP(**fit).fit(right)
    surface, surface_cov = estimate_surface(surface_kind, left, right)
    refinement = None
    if refine:
        refinement = refine_estimate(
            promp_left, promp_right, surface, surface_cov, left.shape[0], n_steps=left.shape[1]
        )
        surface = refinement.surface
    return Setup(left, right, promp_left, promp_right, surface, surface_cov, refinement)


def refinement_record(setup: Setup, seeds: int) -> dict | None:
    """The JSON entry of a setup's refinement (:meth:`~symlearn_ros.estimation.Refinement.record`), or None if
    not refined; ``shared_by_seeds``: the number of seeds that learn from it (all: the demonstrations are shared)."""
    return None if setup.refinement is None else {**setup.refinement.record(), "shared_by_seeds": seeds}


# ------------------------------------------------- processes and progress
@contextmanager
def one_blas_thread() -> Iterator[None]:
    """Let processes started inside the block use one BLAS thread each (they already use the cores).

    Sets :data:`BLAS_THREAD_VARIABLES` to ``"1"`` and restores them on exit.
    """
    saved = {k: os.environ.get(k) for k in BLAS_THREAD_VARIABLES}
    os.environ.update({k: "1" for k in saved})
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class WorkersUnavailable(RuntimeError):
    """The workers asked for cannot be had (``--ray``: Ray is not installed, or no cluster answers at the address)."""


@dataclass(frozen=True)
class JobPool:
    """Where a study's jobs run (see :func:`job_pool`).

    Attributes
    ----------
    submit : callable
        ``submit(fn, *args)`` runs ``fn(*args)`` in a worker and returns a
        :class:`concurrent.futures.Future` of its result; ``fn`` must be a
        module-level function, its arguments and result picklable.
    workers : int
        Jobs that run at the same time (worker processes, the cluster's CPUs).
    """

    submit: Callable[..., Future]
    workers: int


def _start_worker(parent: int, initializer: Callable[..., object] | None, initargs: tuple[Any, ...]) -> None:
    """A pool worker's set-up: it ends with the study process (a study killed by SIGKILL leaves no worker behind)."""
    end_with_parent(parent, "the study process")
    if initializer is not None:
        initializer(*initargs)


@contextmanager
def job_pool(
    workers: int,
    ray: str | None = None,
    initializer: Callable[..., object] | None = None,
    initargs: tuple[Any, ...] = (),
) -> Iterator[JobPool]:
    """The workers of a study, each set up by ``initializer(*initargs)`` and using one BLAS thread; shut down on exit.

    Parameters
    ----------
    workers : int
        Spawned worker processes (without ``ray``).
    ray : str, optional
        Address of a Ray cluster (``"auto"``: the one running on this
        machine): the jobs run as its tasks instead
        (:func:`~symlearn_ros.experiments.ray_jobs.ray_pool`; Ray is imported
        only then). The results are the same bits.
    initializer, initargs
        Run once in every worker process before its first job. A worker ends with this process, however
        it ends (:func:`~symlearn_ros.parent_death.end_with_parent`): submit its jobs from a thread that lives as
        long as the pool, since a worker is started by the thread that submits and the kernel's signal
        follows that thread.

    Yields
    ------
    JobPool

    Raises
    ------
    WorkersUnavailable
        With ``ray``: Ray is not installed, or no cluster answers at the address.
    """
    if ray is not None:
        from symlearn_ros.experiments.ray_jobs import ray_pool

        with ray_pool(ray, initializer, initargs) as pool:
            yield pool
        return
    n = positive_int(workers, "workers")
    with (
        one_blas_thread(),
        ProcessPoolExecutor(
            n,
            mp_context=mp.get_context("spawn"),
            initializer=_start_worker,
            initargs=(os.getpid(), initializer, initargs),
        ) as pool,
    ):
        yield JobPool(pool.submit, n)


def progress_bar(total: int, desc: str, unit: str, enabled: bool) -> tqdm:
    """A tqdm progress bar on stderr over ``total`` ``unit`` s (a silent one if not ``enabled``)."""
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, disable=not enabled, file=sys.stderr)


# -------------------------------------------------------------- statistics
def sample_std(values: np.ndarray) -> np.ndarray:
    """Sample standard deviation (``ddof = 1``) over the seeds.

    Parameters
    ----------
    values : numpy.ndarray, shape (..., seeds)

    Returns
    -------
    numpy.ndarray, shape (...)
    """
    return np.std(values, axis=-1, ddof=1)


def ci95_halfwidth(values: np.ndarray) -> np.ndarray:
    """Half-width of the 95 % Student-t confidence interval of the mean over the seeds.

    Parameters
    ----------
    values : numpy.ndarray, shape (iterations, seeds)

    Returns
    -------
    numpy.ndarray, shape (iterations,)
        In the unit of ``values``.
    """
    from scipy import stats  # here, not at import: worker processes that only learn skip its import time

    n = values.shape[1]
    return stats.t.ppf(0.975, n - 1) * values.std(axis=1, ddof=1) / np.sqrt(n)


def welch_p(a: np.ndarray, b: np.ndarray, alternative: str = "greater") -> float:
    """p-value of Welch's t-test (unequal variances) of ``mean(a)`` against ``mean(b)``.

    Parameters
    ----------
    a, b : numpy.ndarray, shape (seeds,)
    alternative : {"greater", "less", "two-sided"}
        ``"greater"``: the one-sided test of "mean(a) > mean(b)".

    Returns
    -------
    float
        NaN if both samples are constant.
    """
    from scipy import stats

    return float(stats.ttest_ind(a, b, equal_var=False, alternative=alternative).pvalue)


def curve_summary(values: np.ndarray, at: list[int]) -> dict:
    """The docs/design.md §7 keys of a method's JSON entry: a curve's mean and sample std over the seeds.

    Parameters
    ----------
    values : numpy.ndarray, shape (iterations, seeds)
        Row ``k``: the value after ``k`` updates of every seed.
    at : list of int
        The iterations the table reports.

    Returns
    -------
    dict
        ``at``; ``mean``, ``std`` (lists of length ``len(at)``) at those
        iterations; ``curve_mean``, ``curve_std`` (lists of length
        ``iterations``) at every iteration.
    """
    return {
        "at": at,
        "mean": values[at].mean(axis=1).tolist(),
        "std": sample_std(values[at]).tolist(),
        "curve_mean": values.mean(axis=1).tolist(),
        "curve_std": sample_std(values).tolist(),
    }


# ------------------------------------------------------------------ tables
def load_paper_tables() -> dict:
    """Tables I and II of the paper as printed (``symlearn_ros/data/paper_tables.json``)."""
    text = resources.files("symlearn_ros").joinpath("data/paper_tables.json").read_text(encoding="utf-8")
    return json.loads(text)


def protocol(config: object, *more: str) -> dict:
    """The ``protocol`` entry of a study's JSON document: ProMP basis and learning budget.

    Parameters
    ----------
    config : dataclass instance
        The study's configuration.
    *more : str
        Names of further settings to list, before ``seeds``.

    Returns
    -------
    dict
        ``n_basis``, ``width``, ``updates``, ``rollouts``, ``*more``, ``seeds``: their values in ``config``.
    """
    return {name: getattr(config, name) for name in ("n_basis", "width", "updates", "rollouts", *more, "seeds")}


def format_mean_std(mean: float, std: float) -> str:
    """``"mean ± std"`` with 1 to 4 decimals, fewer the larger ``|mean|`` is."""
    scale = max(abs(mean), 1e-12)
    digits = 1 if scale >= 10 else 2 if scale >= 1 else 3 if scale >= 0.1 else 4
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


def iteration_label(k: int) -> str:
    """Column title of iteration ``k``: ``START``, ``1 update``, ``k updates``."""
    return "START" if k == 0 else f"{k} update{'s' if k > 1 else ''}"


def comparison_rows(labels: Sequence[str], ours: Mapping, paper: Mapping | None, at: Sequence[int]) -> list[list[str]]:
    """The cells of our row and the paper's (if given) of a results table: ``mean ± std`` at the iterations ``at``.

    Parameters
    ----------
    labels : sequence of str
        The first cells (scenario, method, ...); the source ``ours`` / ``paper`` follows.
    ours, paper : mapping
        Entries with ``at``, ``mean`` and ``std`` (lists of equal length);
        only their iterations in ``at`` are shown.
    at : sequence of int
    """
    rows = [(ours, "ours")] + ([] if paper is None else [(paper, "paper")])
    return [
        [*labels, source, *(format_mean_std(m, s) for k, m, s in zip(e["at"], e["mean"], e["std"]) if k in at)]
        for e, source in rows
    ]


def markdown_footer(plots: str, total_seconds: float) -> list[str]:
    """The last lines of a study's Markdown report: what the plots show and the wall time [s]."""
    return ["", plots, "", f"Total wall time: {total_seconds:.1f} s.", ""]


# ------------------------------------------------------------------- plots
def pyplot():
    """``matplotlib.pyplot`` on the non-interactive Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_cost_band(ax: Axes, rewards: np.ndarray, color: str, label: str, *fmt: str, **line_kw: Any) -> None:
    """The cost −R of a method: mean over the seeds and the 95 % CI band of the mean.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    rewards : numpy.ndarray, shape (iterations, seeds)
        Rewards (< 0); iteration ``k`` is plotted at ``x = k``.
    color, label : str
        Of the line and the band.
    *fmt : str
        Format string of the line (``ax.plot``).
    **line_kw
        More ``ax.plot`` options.

    Notes
    -----
    On a log axis the band's lower edge is clipped at 1 % of the mean.
    """
    cost = -rewards  # > 0: log scale
    mean, ci = cost.mean(axis=1), ci95_halfwidth(cost)
    x = np.arange(cost.shape[0])
    ax.plot(x, mean, *fmt, color=color, label=label, **line_kw)
    ax.fill_between(x, np.maximum(mean - ci, 0.01 * mean), mean + ci, color=color, alpha=0.25, lw=0)


def plot_paper_points(
    ax: Axes, entry: Mapping, color: str, label: str, *, shift: float = 0.0, **errorbar_kw: Any
) -> None:
    """The paper's values of a method as dots with their ± as error bars.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    entry : mapping
        ``at`` (iterations), ``mean`` (rewards) and ``std``, as in ``paper_tables.json``.
    color, label : str
    shift : float
        Added to the iterations (to set the dots beside ours).
    **errorbar_kw
        More ``ax.errorbar`` options (``fmt``, ``capsize``, ...).
    """
    x = np.asarray(entry["at"]) + shift
    ax.errorbar(
        x, -np.asarray(entry["mean"]), yerr=entry["std"], ms=3, color=color, alpha=0.6, label=label, **errorbar_kw
    )


def finish_cost_axes(ax: Axes, xlabel: str) -> None:
    """Log-scale y axis of −R, labels, grid and legend of a reward plot."""
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("−R (log scale)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)


def save_figure(fig: Figure, path: Path, dpi: int, *, tight: bool = True) -> Path:
    """Write ``fig`` to ``path`` at ``dpi`` (after ``tight_layout`` if ``tight``), close it and return ``path``."""
    if tight:
        fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)
    return path


# --------------------------------------------------------------------- CLI
def add_study_arguments(
    parser: argparse.ArgumentParser,
    config_type: type,
    *,
    demos_help: str,
    plots_help: str,
    workers_help: str = "worker processes",
) -> None:
    """Add the options every study has, with the defaults of its configuration.

    The setting options (:data:`SETTING_OPTIONS`) that are fields of
    ``config_type`` come in its field order (a boolean field ``refine`` as
    the switch ``--no-refine``), ``--out``, ``--workers`` and ``--ray`` right
    before ``--epsilon``; ``--no-plots`` and ``--quiet`` last.

    Parameters
    ----------
    parser : argparse.ArgumentParser
    config_type : type
        The study's configuration dataclass; its field defaults are the options'.
    demos_help, plots_help, workers_help : str
        Help of ``--demos``, ``--no-plots`` and ``--workers``.
    """
    texts = {**SETTING_HELP, "demos": demos_help}
    for f in fields(config_type):
        if f.name == "epsilon":
            parser.add_argument("--out", type=Path, required=True, help="output folder")
            parser.add_argument("--workers", type=int, default=2, help=f"{workers_help} (default 2)")
            parser.add_argument(
                "--ray",
                metavar="ADDRESS",
                help="run the jobs as tasks of the Ray cluster at ADDRESS "
                "(auto: the one running on this machine) instead of --workers processes; needs the "
                "studies extra (pip install 'symlearn_ros[studies]')",
            )
        if f.name == "m_step":
            parser.add_argument(
                "--m-step", choices=M_STEPS, default=f.default, help=f"{texts[f.name]} (default {f.default})"
            )
        elif f.name == "refine":
            parser.add_argument("--no-refine", dest="refine", action="store_false", help=texts[f.name])
        elif f.name in SETTING_OPTIONS:
            parser.add_argument(
                "--" + f.name.replace("_", "-"),
                type=float if f.name in FLOAT_OPTIONS else int,
                default=f.default,
                help=f"{texts[f.name]} (default {f.default})",
            )
    parser.add_argument("--no-plots", action="store_true", help=plots_help)
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def build_config(config_type: Callable[..., ConfigT], args: argparse.Namespace, **extra: Any) -> ConfigT:
    """The configuration of parsed :func:`add_study_arguments` options (``extra``: the study's own fields)."""
    return config_type(
        **{f.name: getattr(args, f.name) for f in fields(config_type) if f.name in SETTING_OPTIONS}, **extra
    )  # type: ignore[arg-type]


@dataclass(frozen=True)
class StudyOutput:
    """What a study hands to :meth:`StudyCommand.run` once it has learned.

    Attributes
    ----------
    doc : dict
        The ``<name>.json`` document.
    write_plots : callable
        ``write_plots(out)`` writes the PNG plots into the folder ``out``.
    summary : str
        The console line's account of the study (what ran, in how long).
    """

    doc: dict
    write_plots: Callable[[Path], object]
    summary: str


@dataclass(frozen=True)
class StudyCommand(Generic[ConfigT]):
    """The command line of a study: ``symlearn experiment <name>`` and ``python -m symlearn_ros.experiments.<name>``.

    Attributes
    ----------
    name : str
        The study (``table1``, ``table2``): output file names and messages.
    description : str
        One line for ``--help``.
    add_arguments : callable
        ``add_arguments(parser)`` adds the study's options.
    make_config : callable
        ``make_config(args)``, the configuration of parsed options; raises ``ValueError`` on bad ones.
    learn : callable
        ``learn(config, workers, progress, ray)`` runs the study (``ray``: the
        ``--ray`` address or None, see :func:`job_pool`).
    build_markdown : callable
        ``build_markdown(doc, total_seconds)``, the text of ``<name>.md``.
    """

    name: str
    description: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
    make_config: Callable[[argparse.Namespace], ConfigT]
    learn: Callable[[ConfigT, int, bool, str | None], StudyOutput]
    build_markdown: Callable[[dict, float], str]

    def run(self, args: argparse.Namespace) -> int:
        """Run the study of parsed arguments and write ``<name>.json``, the plots and ``<name>.md`` into ``--out``.

        Returns
        -------
        int
            0 on success, 2 on bad options or an unusable ``--ray`` (Ray
            missing, no cluster at the address; the message goes to stderr).
        """
        try:
            config = self.make_config(args)
            positive_int(args.workers, "workers")
        except ValueError as exc:
            print(f"symlearn experiment {self.name}: {exc}", file=sys.stderr)
            return 2
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        tic = time.perf_counter()
        try:
            result = self.learn(config, args.workers, not args.quiet, args.ray)
        except WorkersUnavailable as exc:
            print(f"symlearn experiment {self.name}: {exc}", file=sys.stderr)
            return 2
        (out / f"{self.name}.json").write_text(json.dumps(result.doc, indent=1), encoding="utf-8")
        if not args.no_plots:
            result.write_plots(out)
        total = time.perf_counter() - tic
        (out / f"{self.name}.md").write_text(self.build_markdown(result.doc, total), encoding="utf-8")
        print(f"{self.name}: {result.summary} (with outputs {total:.1f} s); results in {out}")
        return 0

    def main(self, argv: list[str] | None = None) -> int:
        """``python -m symlearn_ros.experiments.<name>``: parse ``argv`` (default ``sys.argv[1:]``) and :meth:`run`."""
        parser = argparse.ArgumentParser(
            prog=f"python -m symlearn_ros.experiments.{self.name}", description=self.description
        )
        self.add_arguments(parser)
        return self.run(parser.parse_args(argv))

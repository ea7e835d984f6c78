"""Episodic Relative Entropy Policy Search (REPS), eq. (9) of the paper.

REPS maximizes the expected reward within ``KL(pi || pi_old) <= epsilon`` of
the current Gaussian. The Lagrangian solution reweights the samples,
``p_i ∝ exp(R_i / eta)``, with the temperature ``eta`` minimizing the dual
``g(eta) = eta epsilon + eta log(1/N sum_i exp(R_i / eta))``; as
``g'(eta) = epsilon - KL(p || uniform)``, :func:`solve_temperature` finds the
``eta`` with ``KL(p || uniform) = epsilon`` (safeguarded Newton on
``log(1/eta)``, log-sum-exp weights). The new Gaussian is fitted to the
weighted samples by one of :data:`M_STEPS`:

- ``"weighted_ml"``: the standard episodic REPS (Deisenroth, Neumann and
  Peters, "A Survey on Policy Search for Robotics", 2013): weighted mean and
  bias-corrected weighted covariance plus a variance floor on the diagonal
  (singular otherwise with fewer samples than parameters). The sample
  weights are KL-bounded; the new Gaussian is not.
- ``"kl_split"`` (default, DESIGN's contract ``KL(new || old) <= epsilon``):
  ``mean + a (mu_w - mean)`` and ``(1 - c) cov + c S`` (``S`` the weighted
  second moment about the old mean), with the largest ``a, c`` in [0, 1]
  whose mean and covariance KL terms stay within ``(1 - cov_share) epsilon``
  and ``cov_share epsilon``.

``docs/learning.md`` compares them. With ``reuse = k`` the last ``k``
samples of the previous update enter the next weighting. The core
(:func:`solve_temperature`, :func:`reps_step`, :func:`weighted_ml_step`,
:class:`BatchREPS`) works on a leading batch of ``B`` independent runs;
:class:`REPS` is the single-run interface on top of it;
:func:`update_validated` updates many :class:`BatchREPS` in one M-step call
per alike group, each with the bits of its own update.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields
from functools import cache
from types import ModuleType

import numpy as np
from scipy.linalg.lapack import dtrtrs

from symlearn_ros.validation import covariance, finite_array, finite_rewards, positive_float, positive_int

#: Bracket of ``log(range(R) / eta)`` searched for the temperature. At the
#: lower end the weights are uniform to ~1e-27 nats, at the upper end they are
#: greedy (all weight on the best sample(s)).
LOG_BETA_BOUNDS = (-30.0, 20.0)
#: Absolute tolerance on ``KL(p || uniform) - epsilon`` of the dual solution.
DUAL_TOLERANCE = 1e-9
#: Share of ``epsilon`` given to the covariance term of the KL (the mean gets the rest).
DEFAULT_COV_SHARE = 0.05
#: The M-steps (see the module docstring); the default keeps ``KL(new || old) <= epsilon``.
M_STEPS = ("kl_split", "weighted_ml")
DEFAULT_M_STEP = "kl_split"
#: Grid points and levels of the search for the covariance step ``c``
#: (precision ``31 ** -4`` ≈ 1.1e-6 of the step; the result is always feasible).
ALPHA_GRID = 32
ALPHA_LEVELS = 4
#: What :func:`solve_temperature` returns: ``eta`` (B,), the sample weights (B, N), ``KL(p || uniform)`` (B,).
Weights = tuple[np.ndarray, np.ndarray, np.ndarray]


@dataclass(frozen=True)
class BatchREPSUpdate:
    """Result of one REPS update of ``B`` independent runs.

    Attributes
    ----------
    mean : numpy.ndarray, shape (B, d)
    cov : numpy.ndarray, shape (B, d, d)
        The new search distributions.
    kl : numpy.ndarray, shape (B,)
        Achieved ``KL(new || old)`` [nats], ``<= epsilon``.
    kl_mean, kl_cov : numpy.ndarray, shape (B,)
        Its mean and covariance terms (``kl = kl_mean + kl_cov``).
    eta : numpy.ndarray, shape (B,)
        Temperature of the dual (reward units; ``inf`` when all rewards are equal).
    sample_kl : numpy.ndarray, shape (B,)
        ``KL(p || uniform)`` of the sample weights (``epsilon`` unless ``eta``
        sits at its lower bound because ``epsilon`` exceeds the KL of the
        greedy weights, e.g. ``epsilon >= log N``).
    mean_step, cov_step : numpy.ndarray, shape (B,)
        The steps ``a`` and ``c`` of the M-step (1 = plain weighted estimate).
    n_eff : numpy.ndarray, shape (B,)
        Effective sample size ``1 / sum p_i^2``.
    """

    mean: np.ndarray
    cov: np.ndarray
    kl: np.ndarray
    kl_mean: np.ndarray
    kl_cov: np.ndarray
    eta: np.ndarray
    sample_kl: np.ndarray
    mean_step: np.ndarray
    cov_step: np.ndarray
    n_eff: np.ndarray

    def rows(self, runs: slice) -> BatchREPSUpdate:
        """The result of the runs ``runs`` (views of every field)."""
        return BatchREPSUpdate(**{f.name: getattr(self, f.name)[runs] for f in fields(self)})

    def run(self, b: int) -> REPSUpdate:
        """The result of run ``b`` as a single-run :class:`REPSUpdate`."""
        scalars = {
            f: float(getattr(self, f)[b])
            for f in ("kl", "kl_mean", "kl_cov", "eta", "sample_kl", "mean_step", "cov_step", "n_eff")
        }
        return REPSUpdate(mean=self.mean[b], cov=self.cov[b], **scalars)


@dataclass(frozen=True)
class REPSUpdate:
    """Result of one single-run REPS update (fields as :class:`BatchREPSUpdate`, floats).

    Unpacks as ``mean, cov = reps.update(samples, rewards)``.
    """

    mean: np.ndarray
    cov: np.ndarray
    kl: float
    kl_mean: float
    kl_cov: float
    eta: float
    sample_kl: float
    mean_step: float
    cov_step: float
    n_eff: float

    def __iter__(self):
        return iter((self.mean, self.cov))


def check_epsilon(epsilon: object) -> float:
    """Validate a KL bound: a finite float ``> 0``."""
    eps = positive_float(epsilon, "epsilon")
    if eps < 1e-12:
        raise ValueError(f"epsilon must be >= 1e-12 nats, got {epsilon!r}")
    return eps


def check_cov_share(cov_share: object) -> float:
    """Validate the covariance share of the KL bound: a float in (0, 1)."""
    share = positive_float(cov_share, "cov_share")
    if share >= 1.0:
        raise ValueError(f"cov_share must be in (0, 1), got {cov_share!r}")
    return share


def check_m_step(m_step: object) -> str:
    """Validate an M-step name: one of :data:`M_STEPS`."""
    if m_step not in M_STEPS:
        raise ValueError(f"m_step must be one of {', '.join(M_STEPS)}, got {m_step!r}")
    return str(m_step)


@cache
def load_kernels() -> ModuleType:
    """:mod:`symlearn_ros.reps_kernels`, loaded once per process: imported and each kernel called on tiny inputs.

    The first call imports numba and reads the compiled kernels from numba's
    on-disk cache (``make setup`` writes it; without it they are compiled,
    which takes longer but gives the same results); later calls return the
    module at once. A process that will learn calls it when it starts, before
    it says it is ready (the learner node, a :class:`~symlearn_ros.run.LearningRun`,
    the Table I workers), so that its first update does not pay for it; an
    M-step that runs first loads them itself. Importing this module does not
    import numba.
    """
    from symlearn_ros import reps_kernels as kernels

    kernels.warm_up()
    return kernels


def _solve_lower(chol: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """``L_b^-1 rhs_b`` for every run: ``chol`` (B, d, d) lower triangular, ``rhs`` (B, d) or (B, d, k).

    One LAPACK ``trtrs`` per run, called exactly as
    ``scipy.linalg.solve_triangular(L, rhs, lower=True)`` calls it (a
    C-ordered factor is passed as its transpose, upper triangular, with
    ``trans``), hence the same bits, without its per-call checks.
    """
    out = np.empty(rhs.shape)
    for i in range(chol.shape[0]):
        factor = chol[i]
        if factor.flags.f_contiguous:
            x, info = dtrtrs(factor, rhs[i], lower=1, trans=0)
        else:
            x, info = dtrtrs(factor.T, rhs[i], lower=0, trans=1)
        if info > 0:
            raise np.linalg.LinAlgError(f"singular Cholesky factor of run {i}: zero at diagonal {info - 1}")
        out[i] = x
    return out


def _weights(scaled: np.ndarray, log_beta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weights ``p ∝ exp(beta * scaled)`` (log-sum-exp), their KL to uniform and its log-beta derivative."""
    beta = np.exp(log_beta)[:, None]
    z = beta * scaled  # <= 0, max 0
    logp = z - np.log(np.sum(np.exp(z), axis=1, keepdims=True))
    p = np.exp(logp)
    n = scaled.shape[1]
    kl = np.log(n) + np.sum(p * logp, axis=1)
    mean = np.sum(p * scaled, axis=1, keepdims=True)
    var = np.sum(p * (scaled - mean) ** 2, axis=1)
    # d KL / d beta = beta Var_p(scaled)  =>  d KL / d log beta = beta^2 Var_p(scaled)
    return p, np.maximum(kl, 0.0), beta[:, 0] ** 2 * var


def solve_temperature(rewards: object, epsilon: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimize the REPS dual for a batch of reward vectors.

    Parameters
    ----------
    rewards : array_like, shape (B, N)
        Rewards of ``N >= 2`` samples for each of ``B`` runs (any sign, finite).
    epsilon : float
        KL bound [nats].

    Returns
    -------
    eta : numpy.ndarray, shape (B,)
        Temperature in reward units (``inf`` for a run whose rewards are all equal).
    weights : numpy.ndarray, shape (B, N)
        Normalized sample weights ``p_i ∝ exp((R_i - max R) / eta)``.
    sample_kl : numpy.ndarray, shape (B,)
        ``KL(p || uniform)``: equal to ``epsilon`` (within ``DUAL_TOLERANCE``),
        or smaller when ``eta`` sits at its lower bound (``epsilon`` at least
        the KL of the greedy weights, e.g. ``epsilon >= log N``).

    Raises
    ------
    ValueError
        On NaN/inf rewards, fewer than 2 samples, or a bad ``epsilon``.
    RuntimeError
        If the safeguarded Newton iteration does not converge (never observed;
        raised rather than returning an inaccurate temperature).
    """
    eps = check_epsilon(epsilon)
    r = np.asarray(rewards, dtype=float)
    if r.ndim != 2:
        raise ValueError(f"rewards must have shape (B, N), got {r.shape}")
    r = finite_rewards(r, r.shape)
    if r.shape[1] < 2:
        raise ValueError(f"REPS needs at least 2 samples per update, got {r.shape[1]}")
    span = r.max(axis=1) - r.min(axis=1)
    flat = span <= 1e-300
    scaled = (r - r.max(axis=1, keepdims=True)) / np.where(flat, 1.0, span)[:, None]
    lo = np.full(r.shape[0], LOG_BETA_BOUNDS[0])
    hi = np.full(r.shape[0], LOG_BETA_BOUNDS[1])
    _, kl_lo, _ = _weights(scaled, lo)
    if np.any(kl_lo[~flat] > eps):
        raise ValueError(f"epsilon={eps:g} is too small for this reward scale")
    _, kl_hi, _ = _weights(scaled, hi)
    at_bound = kl_hi <= eps + DUAL_TOLERANCE  # constraint inactive even for greedy weights
    # Initial guess from the small-beta expansion KL ≈ beta^2 Var_uniform / 2.
    var_u = np.var(scaled, axis=1)
    x = np.clip(0.5 * np.log(2.0 * eps / np.maximum(var_u, 1e-300)), lo + 1e-3, hi - 1e-3)
    done = flat | at_bound
    for _ in range(200):
        p, kl, dkl = _weights(scaled, x)
        f = kl - eps
        # Converged: KL within tolerance, or the bracket has collapsed to rounding.
        done = done | (np.abs(f) <= DUAL_TOLERANCE) | (hi - lo <= 1e-13 * np.maximum(1.0, np.abs(x)))
        if np.all(done):
            break
        lo = np.where(f < 0, x, lo)
        hi = np.where(f > 0, x, hi)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            newton = x - f / dkl
        inside = (dkl > 0) & (newton > lo) & (newton < hi)
        x = np.where(done, x, np.where(inside, newton, 0.5 * (lo + hi)))
    else:
        raise RuntimeError(f"REPS dual did not converge: |KL - epsilon| = {np.max(np.abs(f)[~done]):.3g}")
    x = np.where(at_bound, LOG_BETA_BOUNDS[1], x)
    p, kl, _ = _weights(scaled, x)
    p = np.where(flat[:, None], 1.0 / r.shape[1], p)
    kl = np.where(flat, 0.0, kl)
    with np.errstate(divide="ignore"):
        eta = np.where(flat, np.inf, span / np.exp(x))
    return eta, p, kl


def _cov_kl(step: np.ndarray, lam: np.ndarray, dim: int) -> np.ndarray:
    """Covariance term of ``KL(N(., (1-c) C + c S) || N(., C))`` for steps ``c`` (B,).

    ``lam`` (B, r) are the non-zero eigenvalues of ``L^-1 S L^-T`` (zero
    columns allowed); the other ``dim - r`` are zero.
    """
    c = step[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        logdet = np.sum(np.log((1.0 - c) + c * lam), axis=1) + (dim - lam.shape[1]) * np.log(1.0 - step)
        kl = 0.5 * (step * (lam.sum(axis=1) - dim) - logdet)
    return np.where(np.isnan(kl), np.inf, np.maximum(kl, 0.0))


def _largest_cov_step(lam: np.ndarray, dim: int, bound: float) -> np.ndarray:
    """Largest ``c`` in [0, 1] with covariance KL ``<= bound`` on the whole segment [0, c].

    Nested grid search: every level splits the current bracket into
    ``ALPHA_GRID`` points and keeps the interval between the last feasible
    point before the first infeasible one and that one; the returned value is
    always feasible. The covariance KL is convex in ``c`` and 0 at ``c = 0``,
    so along a grid the feasible points come first: the first infeasible one
    is found by bisection over the grid indices (5 evaluations per level
    instead of 32), at the same grid points, evaluated the same way. The
    logarithms of every evaluation are numpy's (:func:`_cov_kl`'s
    expressions); the rest of the KL, its test and the bisection's
    bookkeeping are :func:`~symlearn_ros.reps_kernels.cov_step_bisection`,
    the same IEEE operations in one compiled call.
    """
    n_runs = lam.shape[0]
    lo, hi = np.zeros(n_runs), np.ones(n_runs)
    frac = np.linspace(0.0, 1.0, ALPHA_GRID)
    excess = lam.sum(axis=1) - dim  # tr(L^-1 S L^-T) - d
    bisection = load_kernels().cov_step_bisection
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(ALPHA_LEVELS):
            span = hi - lo  # grid point i: lo + span * frac[i]; point 0 (lo) is feasible
            first, last = np.ones(n_runs, dtype=np.int64), np.full(n_runs, ALPHA_GRID, dtype=np.int64)
            mid = (first + last) // 2  # first infeasible index in [first, last]; the next one read: mid
            step = lo + span * frac[np.minimum(mid, ALPHA_GRID - 1)]
            active = True
            while active:
                c = step[:, None]
                logs = np.sum(np.log((1.0 - c) + c * lam), axis=1)
                active = bisection(
                    step, logs, np.log(1.0 - step), excess, dim - lam.shape[1], bound, lo, span, frac, first, last, mid
                )
            lo_new = lo + span * frac[first - 1]
            hi_new = lo + span * frac[np.minimum(first, ALPHA_GRID - 1)]
            lo, hi = lo_new, np.where(first < ALPHA_GRID, hi_new, lo_new)
    return lo


def reps_step(
    mean: np.ndarray,
    cov: np.ndarray,
    chol: np.ndarray,
    samples: np.ndarray,
    rewards: np.ndarray,
    epsilon: float,
    cov_share: float = DEFAULT_COV_SHARE,
    weights: Weights | None = None,
) -> BatchREPSUpdate:
    """One episodic REPS update of ``B`` independent runs (validated inputs).

    Parameters
    ----------
    mean : numpy.ndarray, shape (B, d)
    cov : numpy.ndarray, shape (B, d, d)
        Current (old) search distributions, positive definite.
    chol : numpy.ndarray, shape (B, d, d)
        Lower Cholesky factors of ``cov``.
    samples : numpy.ndarray, shape (B, N, d)
        Evaluated parameter vectors (drawn from the current, or for reused
        samples an earlier, distribution).
    rewards : numpy.ndarray, shape (B, N)
    epsilon : float
        KL bound [nats] of the sample weights and of ``KL(new || old)``.
    cov_share : float
        Part of ``epsilon`` given to the covariance term, in (0, 1).
    weights : Weights, optional
        :func:`solve_temperature` of ``rewards`` and ``epsilon`` if already
        solved (with other runs: every run's weights are its own bits).

    Returns
    -------
    BatchREPSUpdate
    """
    eta, p, sample_kl = solve_temperature(rewards, epsilon) if weights is None else weights
    n, d = samples.shape[1:]
    eps_cov = cov_share * epsilon
    eps_mean = epsilon - eps_cov
    centred = samples - mean[:, None, :]
    delta = np.matmul(p[:, None, :], centred)[:, 0]  # mu_w - mean
    weighted = centred * np.sqrt(p)[:, :, None]  # rows sqrt(p_i) (theta_i - mean)
    # Whitened by the old covariance: Y = L^-1 weighted^T (B, d, N) and b = L^-1 delta (B, d).
    rhs = np.concatenate([weighted.transpose(0, 2, 1), delta[:, :, None]], axis=2)
    white = _solve_lower(chol, rhs)
    y, b = white[:, :, :n], white[:, :, n]
    b2 = np.sum(b * b, axis=1)
    with np.errstate(divide="ignore"):
        mean_step = np.minimum(1.0, np.sqrt(2.0 * eps_mean / b2))
    # Y^T Y (N x N) has the non-zero spectrum of the whitened second moment Y Y^T (d x d).
    lam = np.linalg.eigvalsh(np.matmul(y.transpose(0, 2, 1), y))[:, ::-1][:, : min(n, d)]
    lam = np.where(lam > 1e-12 * np.maximum(lam[:, :1], 1e-300), lam, 0.0)
    cov_step = _largest_cov_step(lam, d, eps_cov)
    kl_cov = _cov_kl(cov_step, lam, d)
    kl_mean = 0.5 * mean_step**2 * b2
    # 0.5 (A + A^T), A = (1 - c) cov + c W^T W: one compiled pass, the numpy expression's bits.
    new_cov = load_kernels().blend_symmetric(cov, np.matmul(weighted.transpose(0, 2, 1), weighted), cov_step)
    return BatchREPSUpdate(
        mean=mean + mean_step[:, None] * delta,
        cov=new_cov,
        kl=kl_mean + kl_cov,
        kl_mean=kl_mean,
        kl_cov=kl_cov,
        eta=eta,
        sample_kl=sample_kl,
        mean_step=mean_step,
        cov_step=cov_step,
        n_eff=1.0 / np.sum(p * p, axis=1),
    )


def _variance_floor(min_variance: object, dim: int, m_step: str) -> np.ndarray:
    """The floor as a (dim,) array; ValueError unless finite, >= 0, and > 0 for ``"weighted_ml"``."""
    given = finite_array(min_variance, "min_variance", ndim=(0, 1))
    if given.ndim == 1 and given.size != dim:
        raise ValueError(f"min_variance must be a scalar or have {dim} entries, got {given.size}")
    floor = np.broadcast_to(given, (dim,)).astype(float)
    if np.any(floor < 0):
        raise ValueError("min_variance must be >= 0")
    if m_step == "weighted_ml" and not np.all(floor > 0):
        raise ValueError(
            "the weighted_ml M-step needs min_variance > 0 for every parameter: "
            "with fewer samples than parameters its covariance is singular otherwise"
        )
    return floor


def _kl_terms(
    new_mean: np.ndarray, new_cov: np.ndarray, mean: np.ndarray, chol: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Mean and covariance terms of ``KL(N(new_mean, new_cov) || N(mean, L L^T))``, each (B,) [nats]."""
    d = mean.shape[1]
    diff = _solve_lower(chol, new_mean - mean)
    kl_mean = 0.5 * np.sum(diff * diff, axis=1)
    # W = L^-1 C_new L^-T: tr(W) and log det(W) = log det(C_new) - 2 sum log diag(L).
    half = _solve_lower(chol, np.linalg.cholesky(new_cov))
    trace = np.sum(half * half, axis=(1, 2))
    logdet = 2.0 * np.sum(np.log(np.abs(np.diagonal(half, axis1=1, axis2=2))), axis=1)
    return kl_mean, np.maximum(0.5 * (trace - d - logdet), 0.0)


def weighted_ml_step(
    mean: np.ndarray,
    cov: np.ndarray,
    chol: np.ndarray,
    samples: np.ndarray,
    rewards: np.ndarray,
    epsilon: float,
    min_variance: np.ndarray,
    weights: Weights | None = None,
    kl: bool = True,
) -> BatchREPSUpdate:
    """One episodic REPS update with the weighted maximum-likelihood M-step (validated inputs).

    Parameters
    ----------
    mean : numpy.ndarray, shape (B, d)
    cov : numpy.ndarray, shape (B, d, d)
        Current (old) search distributions (only for the reported KL).
    chol : numpy.ndarray, shape (B, d, d)
        Lower Cholesky factors of ``cov``.
    samples : numpy.ndarray, shape (B, N, d)
    rewards : numpy.ndarray, shape (B, N)
    epsilon : float
        KL bound of the sample weights [nats].
    min_variance : numpy.ndarray, shape (d,) or (B, d), all > 0
        Variance floor added to the diagonal of the new covariance (per run if 2-D).
    weights : Weights, optional
        As :func:`reps_step`.
    kl : bool
        Compute ``KL(new || old)`` (a Cholesky factorization and a triangular
        solve per run, for the diagnostics only); NaN if not.

    Returns
    -------
    BatchREPSUpdate
        ``mean_step = cov_step = 1``; ``kl`` the achieved ``KL(new || old)``
        (not bounded by ``epsilon``), ``sample_kl`` the bounded one.
    """
    eta, p, sample_kl = solve_temperature(rewards, epsilon) if weights is None else weights
    new_mean = np.einsum("bn,bnd->bd", p, samples)
    centred = samples - new_mean[:, None, :]
    # Bias correction of the weighted covariance: 1 - sum p_i^2 (0 when one sample takes all the weight).
    unbiased = 1.0 - np.sum(p * p, axis=1)
    scale = np.where(unbiased > 1e-12, 1.0 / np.maximum(unbiased, 1e-12), 0.0)
    # 0.5 (S + S^T) + diag(min_variance), S = scale sum_n (p_n c_n) c_n^T summed over n in order (einsum's bits).
    floor = np.array(np.broadcast_to(min_variance, mean.shape), order="C")  # per run; writable: the type warmed up
    new_cov = load_kernels().weighted_scatter(p[:, :, None] * centred, centred, scale, floor)
    kl_mean, kl_cov = _kl_terms(new_mean, new_cov, mean, chol) if kl else (np.full(mean.shape[0], np.nan),) * 2
    ones = np.ones(mean.shape[0])
    return BatchREPSUpdate(
        mean=new_mean,
        cov=new_cov,
        kl=kl_mean + kl_cov,
        kl_mean=kl_mean,
        kl_cov=kl_cov,
        eta=eta,
        sample_kl=sample_kl,
        mean_step=ones,
        cov_step=ones,
        n_eff=1.0 / np.sum(p * p, axis=1),
    )


class BatchREPS:
    """Episodic REPS for ``B`` independent runs of the same dimension.

    Parameters
    ----------
    epsilon : float
        KL bound per update [nats], ``> 0``.
    mean : array_like, shape (B, d)
    cov : array_like, shape (B, d, d)
        Initial search distributions (positive definite).
    reuse : int
        Number of the most recent samples (and their rewards) of the previous
        update that are reused in the next one (0: none).
    cov_share : float
        Part of ``epsilon`` given to the covariance (``"kl_split"``), in (0, 1).
    m_step : {"kl_split", "weighted_ml"}
        The M-step (module docstring).
    min_variance : float or array_like, shape (d,)
        Variance floor of the ``"weighted_ml"`` covariance (> 0 there; unused by ``"kl_split"``).

    Attributes
    ----------
    mean, cov : numpy.ndarray
        Current search distributions, shapes (B, d) and (B, d, d).
    buffer_samples : numpy.ndarray, shape (B, k, d)
    buffer_rewards : numpy.ndarray, shape (B, k)
        Samples kept for reuse (``k <= reuse``).
    """

    def __init__(
        self,
        epsilon: float,
        mean: object,
        cov: object,
        *,
        reuse: int = 0,
        cov_share: float = DEFAULT_COV_SHARE,
        m_step: str = DEFAULT_M_STEP,
        min_variance: object = 0.0,
    ) -> None:
        self.epsilon = check_epsilon(epsilon)
        self.reuse = positive_int(reuse, "reuse", minimum=0)
        self.cov_share = check_cov_share(cov_share)
        self.m_step = check_m_step(m_step)
        m = finite_array(mean, "mean", ndim=2)
        if m.shape[1] < 1:
            raise ValueError("mean must have at least one parameter")
        self.min_variance = _variance_floor(min_variance, m.shape[1], self.m_step)
        c = finite_array(cov, "cov", shape=(m.shape[0], m.shape[1], m.shape[1]))
        for i in range(c.shape[0]):
            covariance(c[i], f"cov[{i}]")
            if np.linalg.eigvalsh(0.5 * (c[i] + c[i].T))[0] <= 0:
                raise ValueError(f"cov[{i}] must be positive definite")
        self.mean = m.copy()
        self.cov = 0.5 * (c + c.transpose(0, 2, 1))
        self.buffer_samples = np.zeros((m.shape[0], 0, m.shape[1]))
        self.buffer_rewards = np.zeros((m.shape[0], 0))
        self._chol: np.ndarray | None = None

    @property
    def n_runs(self) -> int:
        """Number of independent runs ``B``."""
        return self.mean.shape[0]

    @property
    def dim(self) -> int:
        """Dimension ``d`` of the searched parameter vector."""
        return self.mean.shape[1]

    def cholesky(self) -> np.ndarray:
        """Lower Cholesky factors of the current covariances, shape (B, d, d) (cached)."""
        if self._chol is None:
            try:
                self._chol = np.linalg.cholesky(self.cov)
            except np.linalg.LinAlgError as exc:
                raise ValueError("a search covariance is not positive definite") from exc
        return self._chol

    def update(self, samples: object, rewards: object) -> BatchREPSUpdate:
        """Update every run from its new samples (and the reused ones).

        Parameters
        ----------
        samples : array_like, shape (B, N, d)
            ``N >= 1`` evaluated parameter vectors per run; with the reused
            ones there must be at least 2.
        rewards : array_like, shape (B, N)
            Their rewards (finite).

        Returns
        -------
        BatchREPSUpdate
            The new distributions are also stored in ``mean`` and ``cov``.

        Raises
        ------
        ValueError
            Empty batch, wrong shapes, NaN/inf samples or rewards, or fewer
            than 2 samples in total.
        """
        x = np.asarray(samples, dtype=float) if not isinstance(samples, np.ndarray) else samples
        if x.ndim != 3 or x.shape[0] != self.n_runs or x.shape[2] != self.dim:
            raise ValueError(f"samples must have shape ({self.n_runs}, N, {self.dim}), got {np.shape(samples)}")
        if x.shape[1] == 0:
            raise ValueError("samples is an empty batch: REPS needs evaluated rollouts")
        x = finite_array(x, "samples")
        return update_validated([self], [x], [finite_rewards(rewards, x.shape[:2])])[0]

    def _accept(
        self, result: BatchREPSUpdate, samples: np.ndarray, rewards: np.ndarray, chol: np.ndarray | None = None
    ) -> None:
        """Take the new distributions of ``result`` and keep the last ``reuse`` new samples for the next update.

        ``chol``: the Cholesky factors of ``result.cov`` if already computed
        (:func:`update_validated`); None: :meth:`cholesky` computes them when asked.
        """
        self.mean, self.cov, self._chol = result.mean, result.cov, chol
        keep = min(self.reuse, samples.shape[1])
        self.buffer_samples = samples[:, samples.shape[1] - keep :].copy()
        self.buffer_rewards = rewards[:, rewards.shape[1] - keep :].copy()

    def state_arrays(self, prefix: str) -> dict[str, np.ndarray]:
        """The state as named arrays (for checkpoints), keys prefixed by ``prefix``."""
        return {
            f"{prefix}mean": self.mean,
            f"{prefix}cov": self.cov,
            f"{prefix}buffer_samples": self.buffer_samples,
            f"{prefix}buffer_rewards": self.buffer_rewards,
            f"{prefix}min_variance": self.min_variance,
        }

    @classmethod
    def from_state_arrays(
        cls,
        epsilon: float,
        reuse: int,
        cov_share: float,
        arrays: dict[str, np.ndarray],
        prefix: str,
        m_step: str = DEFAULT_M_STEP,
    ) -> BatchREPS:
        """Rebuild the exact state written by :meth:`state_arrays` (files without a floor: floor 0)."""
        try:
            new = cls(
                epsilon,
                arrays[f"{prefix}mean"],
                arrays[f"{prefix}cov"],
                reuse=reuse,
                cov_share=cov_share,
                m_step=m_step,
                min_variance=arrays.get(f"{prefix}min_variance", 0.0),
            )
            new.cov = np.array(arrays[f"{prefix}cov"], dtype=float)  # bit-exact, not re-symmetrized
            new._chol = None
            bx = np.array(arrays[f"{prefix}buffer_samples"], dtype=float)
            br = np.array(arrays[f"{prefix}buffer_rewards"], dtype=float)
        except KeyError as exc:
            raise ValueError(f"checkpoint lacks the REPS array {exc}") from exc
        if bx.shape[0] != new.n_runs or bx.shape[2] != new.dim or br.shape != bx.shape[:2]:
            raise ValueError("checkpoint REPS buffers have inconsistent shapes")
        new.buffer_samples, new.buffer_rewards = bx, br
        return new


def _cholesky_or_none(cov: np.ndarray) -> np.ndarray | None:
    """Lower Cholesky factors of covariances (B, d, d) in one numpy call, or None if one is not positive definite.

    ``numpy.linalg.cholesky`` factors a stack matrix by matrix, so a run's
    factor is the bits of :meth:`BatchREPS.cholesky` of its own covariance.
    None leaves the factorization (and its error) to :meth:`BatchREPS.cholesky`.
    """
    try:
        return np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        return None


def _stacked(arrays: list[np.ndarray]) -> np.ndarray:
    """The arrays concatenated along the run axis (the array itself if there is one)."""
    return arrays[0] if len(arrays) == 1 else np.concatenate(arrays)


def _pool(
    instances: Sequence[BatchREPS], samples: Sequence[np.ndarray], rewards: Sequence[np.ndarray]
) -> tuple[list[tuple[np.ndarray, np.ndarray]], dict[tuple, list[int]]]:
    """Every instance's reused and new samples (B_i, N_i, d_i) and rewards (B_i, N_i), and the alike groups.

    A group's key: M-step, ``epsilon``, ``cov_share`` and the samples' shape ``(N, d)``.
    """
    pooled = []
    groups: dict[tuple, list[int]] = {}
    for i, (reps, x, r) in enumerate(zip(instances, samples, rewards, strict=True)):
        all_x = np.concatenate([reps.buffer_samples, x], axis=1)
        if all_x.shape[1] < 2:
            raise ValueError("REPS needs at least 2 samples per update (new plus reused)")
        pooled.append((all_x, np.concatenate([reps.buffer_rewards, r], axis=1)))
        groups.setdefault((reps.m_step, reps.epsilon, reps.cov_share, all_x.shape[1:]), []).append(i)
    return pooled, groups


def _shared_weights(
    instances: Sequence[BatchREPS], rewards: list[np.ndarray], groups: dict[tuple, list[int]]
) -> dict[tuple, Weights]:
    """:func:`solve_temperature` of every group, one call for the groups with the same ``epsilon`` and ``N``.

    Each run's weights are those of its own solve, bit for bit (the dual is solved run by run).
    """
    same: dict[tuple, list[tuple]] = {}
    for key in groups:
        same.setdefault((key[1], key[3][0]), []).append(key)
    out: dict[tuple, Weights] = {}
    for (epsilon, _), keys in same.items():
        solved = solve_temperature(_stacked([rewards[i] for key in keys for i in groups[key]]), epsilon)
        start = 0
        for key in keys:
            n = sum(instances[i].n_runs for i in groups[key])
            out[key] = tuple(w[start : start + n] for w in solved)  # type: ignore[assignment]
            start += n
    return out


def update_validated(
    instances: Sequence[BatchREPS],
    samples: Sequence[np.ndarray],
    rewards: Sequence[np.ndarray],
    *,
    kl: bool = True,
) -> list[BatchREPSUpdate]:
    """Update several :class:`BatchREPS` from their new samples, those alike in one M-step call.

    What :meth:`BatchREPS.update` does after checking its arguments, for
    every instance: its reused samples join the new ones, the M-step gives
    the new distributions, the last ``reuse`` new samples are kept. The
    instances with the same M-step, ``epsilon``, ``cov_share``, dimension
    and number of samples are updated by one call of :func:`reps_step` or
    :func:`weighted_ml_step` on their runs stacked, the sample weights of
    all groups with the same ``epsilon`` and number of samples by one
    :func:`solve_temperature`, and the Cholesky factors of a group's new
    covariances (what the next proposal samples with) by one
    ``numpy.linalg.cholesky``; every step works run by run, so each instance
    gets the result its own update gives, bit for bit, at a fraction of the
    cost of many small calls.

    Parameters
    ----------
    instances : sequence of BatchREPS
    samples : sequence of numpy.ndarray, shapes (B_i, N_i, d_i)
        Finite new samples of each instance (checked by the caller).
    rewards : sequence of numpy.ndarray, shapes (B_i, N_i)
        Their finite rewards.
    kl : bool
        Compute the ``"weighted_ml"`` diagnostics ``KL(new || old)`` (NaN if
        not; ``"kl_split"`` always has them).

    Returns
    -------
    list of BatchREPSUpdate
        One per instance, in order (views of the stacked results).

    Raises
    ------
    ValueError
        Fewer than 2 samples (new plus reused) for an instance.
    """
    pooled, groups = _pool(instances, samples, rewards)
    weights = _shared_weights(instances, [r for _, r in pooled], groups)
    results: list[BatchREPSUpdate] = [None] * len(pooled)  # type: ignore[list-item]
    factors: list[np.ndarray | None] = [None] * len(pooled)
    for key, members in groups.items():
        m_step, epsilon, cov_share, _ = key
        group = [instances[i] for i in members]
        mean, cov = _stacked([g.mean for g in group]), _stacked([g.cov for g in group])
        chol = _stacked([g.cholesky() for g in group])
        all_x, all_r = _stacked([pooled[i][0] for i in members]), _stacked([pooled[i][1] for i in members])
        if m_step == "weighted_ml":
            floor = _stacked([np.broadcast_to(g.min_variance, g.mean.shape) for g in group])
            result = weighted_ml_step(mean, cov, chol, all_x, all_r, epsilon, floor, weights[key], kl)
        else:
            result = reps_step(mean, cov, chol, all_x, all_r, epsilon, cov_share, weights[key])
        new_chol = _cholesky_or_none(result.cov)
        start = 0
        for i, g in zip(members, group):
            rows = slice(start, start + g.n_runs)
            results[i], factors[i] = result.rows(rows), None if new_chol is None else new_chol[rows]
            start += g.n_runs
    for reps, x, r, result, chol in zip(instances, samples, rewards, results, factors):
        reps._accept(result, x, r, chol)
    return results


class REPS:
    """Episodic REPS for one run (paper eq. 9), a thin layer over :class:`BatchREPS`.

    Parameters
    ----------
    epsilon : float
        KL bound per update [nats], ``> 0``.
    mean : array_like, shape (d,), optional
    cov : array_like, shape (d, d), optional
        Initial search distribution; may instead be given to the first
        :meth:`update`.
    reuse : int
        Number of samples of the previous update reused in the next one.
    cov_share : float
        Part of ``epsilon`` given to the covariance (``"kl_split"``), in (0, 1).
    m_step : {"kl_split", "weighted_ml"}
        The M-step (module docstring).
    min_variance : float or array_like, shape (d,)
        Variance floor of the ``"weighted_ml"`` covariance.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> reps = REPS(0.5, mean=np.zeros(2), cov=np.eye(2))
    >>> theta = rng.multivariate_normal(reps.mean, reps.cov, size=10)
    >>> mean, cov = reps.update(theta, -np.sum(theta**2, axis=1))
    """

    def __init__(
        self,
        epsilon: float,
        *,
        mean: object | None = None,
        cov: object | None = None,
        reuse: int = 0,
        cov_share: float = DEFAULT_COV_SHARE,
        m_step: str = DEFAULT_M_STEP,
        min_variance: object = 0.0,
    ) -> None:
        self.epsilon = check_epsilon(epsilon)
        self.reuse = positive_int(reuse, "reuse", minimum=0)
        self.cov_share = check_cov_share(cov_share)
        self.m_step = check_m_step(m_step)
        self.min_variance = min_variance
        self._batch: BatchREPS | None = None
        if (mean is None) != (cov is None):
            raise ValueError("give both mean and cov, or neither")
        if mean is not None:
            self._reset(mean, cov)

    def _reset(self, mean: object, cov: object) -> None:
        m = finite_array(mean, "mean", ndim=1)
        c = finite_array(cov, "cov", shape=(m.size, m.size))
        self._batch = BatchREPS(
            self.epsilon,
            m[None],
            c[None],
            reuse=self.reuse,
            cov_share=self.cov_share,
            m_step=self.m_step,
            min_variance=self.min_variance,
        )

    @property
    def mean(self) -> np.ndarray:
        """Current mean, shape (d,)."""
        return self._state().mean[0]

    @property
    def cov(self) -> np.ndarray:
        """Current covariance, shape (d, d)."""
        return self._state().cov[0]

    def _state(self) -> BatchREPS:
        if self._batch is None:
            raise ValueError("REPS has no search distribution yet: pass mean and cov")
        return self._batch

    def update(
        self, samples: object, rewards: object, mean: object | None = None, cov: object | None = None
    ) -> REPSUpdate:
        """One REPS update.

        Parameters
        ----------
        samples : array_like, shape (N, d)
            Evaluated parameter vectors.
        rewards : array_like, shape (N,)
            Their (finite) rewards; higher is better.
        mean, cov : array_like, optional
            The distribution the samples came from; if given it replaces the
            current one (and clears the reuse buffer).

        Returns
        -------
        REPSUpdate
            New ``mean`` (d,), ``cov`` (d, d), achieved ``kl <= epsilon``,
            ``eta`` and diagnostics; unpacks as ``(mean, cov)``.
        """
        if (mean is None) != (cov is None):
            raise ValueError("give both mean and cov, or neither")
        if mean is not None:
            self._reset(mean, cov)
        state = self._state()
        x = finite_array(samples, "samples", ndim=2)
        if x.shape[0] == 0:
            raise ValueError("samples is an empty batch: REPS needs evaluated rollouts")
        r = np.asarray(rewards, dtype=float) if not np.isscalar(rewards) else np.array([rewards], dtype=float)
        if r.shape != (x.shape[0],):
            raise ValueError(f"rewards must have shape ({x.shape[0]},) (one per sample), got {r.shape}")
        return state.update(x[None], r[None]).run(0)

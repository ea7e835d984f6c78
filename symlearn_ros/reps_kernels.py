"""Compiled (numba) covariance kernels of the REPS M-steps, bit for bit the numpy expressions they replace.

:func:`weighted_scatter` is the weighted-ML covariance of
:func:`~symlearn_ros.reps.weighted_ml_step` (``np.einsum("bnd,bne->bde")``
sums over the samples one at a time, in order, from 0, and so does the
kernel); :func:`blend_symmetric` the new covariance of
:func:`~symlearn_ros.reps.reps_step`. Both do the same IEEE operations in the
same order as the numpy code (no fused multiply-add, no reassociation), so
the results are the same bits; ``tests/test_reps.py`` compares them with the
numpy expressions. They replace many passes over ``(B, d, d)`` temporaries
by one. :func:`cov_step_bisection` is the bookkeeping of the covariance
step search (its logarithms stay numpy's). Compiled code is cached on disk (``cache=True``, in ``__pycache__``
beside this file); ``python -m symlearn_ros.reps_kernels`` (``make setup``) warms the cache,
:func:`symlearn_ros.reps.load_kernels` loads them in a process that learns.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def weighted_scatter(weighted: np.ndarray, centred: np.ndarray, scale: np.ndarray, floor: np.ndarray) -> np.ndarray:
    """``0.5 (S + S^T) + diag(floor)`` with ``S_b = scale_b sum_n weighted_bn centred_bn^T`` (n in order).

    Parameters
    ----------
    weighted, centred : numpy.ndarray, shape (B, N, d)
        ``p_n (theta_n - mu)`` and ``theta_n - mu`` of every run.
    scale : numpy.ndarray, shape (B,)
        The bias correction ``1 / (1 - sum p_n^2)`` (or 0).
    floor : numpy.ndarray, shape (B, d)
        Variance floor of every run.

    Returns
    -------
    numpy.ndarray, shape (B, d, d)
    """
    n_runs, n_samples, d = weighted.shape
    out = np.empty((n_runs, d, d))
    acc = np.empty((d, d))
    for b in range(n_runs):
        acc[:] = 0.0
        for n in range(n_samples):
            for i in range(d):
                w = weighted[b, n, i]
                for j in range(d):
                    acc[i, j] += w * centred[b, n, j]
        s = scale[b]
        for i in range(d):
            for j in range(d):
                out[b, i, j] = 0.5 * (acc[i, j] * s + acc[j, i] * s) + (floor[b, i] if i == j else 0.0)
    return out


@njit(cache=True)
def blend_symmetric(cov: np.ndarray, second: np.ndarray, step: np.ndarray) -> np.ndarray:
    """``0.5 (A + A^T)`` with ``A_b = (1 - c_b) cov_b + c_b second_b``.

    Parameters
    ----------
    cov, second : numpy.ndarray, shape (B, d, d)
        The old covariances and the weighted second moments.
    step : numpy.ndarray, shape (B,)
        The covariance steps ``c``.

    Returns
    -------
    numpy.ndarray, shape (B, d, d)
    """
    n_runs, d, _ = cov.shape
    out = np.empty((n_runs, d, d))
    for b in range(n_runs):
        c = step[b]
        keep = 1.0 - c
        for i in range(d):
            for j in range(d):
                out[b, i, j] = 0.5 * (
                    (keep * cov[b, i, j] + c * second[b, i, j]) + (keep * cov[b, j, i] + c * second[b, j, i])
                )
    return out


@njit(cache=True)
def cov_step_bisection(
    step: np.ndarray,
    logs: np.ndarray,
    tail: np.ndarray,
    excess: np.ndarray,
    extra_dims: int,
    bound: float,
    lo: np.ndarray,
    span: np.ndarray,
    frac: np.ndarray,
    first: np.ndarray,
    last: np.ndarray,
    mid: np.ndarray,
) -> bool:
    """One bisection step of the covariance step search of :func:`~symlearn_ros.reps._largest_cov_step`, in place.

    For every run still searching (``first < last``): the covariance KL at
    ``step`` is ``0.5 (step excess - (logs + extra_dims tail))`` (the
    expression of :func:`~symlearn_ros.reps._cov_kl`; NaN counts as
    infeasible), the bracket ``[first, last]`` of the first infeasible grid
    index moves to ``[first, mid]`` (infeasible) or ``[mid + 1, last]``, and
    ``mid`` and ``step = lo + span frac[min(mid, G - 1)]`` become the next
    point to read.

    Parameters
    ----------
    step, logs, tail : numpy.ndarray, shape (B,)
        The steps read, ``sum_i log((1 - c) + c lam_i)`` and ``log(1 - c)`` there (numpy's logarithms).
    excess : numpy.ndarray, shape (B,)
        ``sum_i lam_i - d``.
    extra_dims : int
        ``d - r``: the zero eigenvalues not in ``lam``.
    bound : float
        The covariance KL bound (> 0).
    lo, span : numpy.ndarray, shape (B,)
        The level's grid: point i is ``lo + span frac[i]``.
    frac : numpy.ndarray, shape (G,)
    first, last, mid : numpy.ndarray of int64, shape (B,)
        The bisection state, updated.

    Returns
    -------
    bool
        Whether a run is still searching (read ``step`` again).
    """
    grid = frac.shape[0]
    searching = False
    for b in range(step.shape[0]):
        if first[b] >= last[b]:
            continue
        kl = 0.5 * (step[b] * excess[b] - (logs[b] + extra_dims * tail[b]))
        if np.isnan(kl) or kl > bound:
            last[b] = mid[b]
        else:
            first[b] = mid[b] + 1
        if first[b] < last[b]:
            searching = True
            mid[b] = (first[b] + last[b]) // 2
            step[b] = lo[b] + span[b] * frac[min(mid[b], grid - 1)]
    return searching


def warm_up() -> None:
    """Compile (or load from the on-disk cache) every kernel, for the argument types the M-steps pass.

    C-contiguous writable float64 arrays and int64 indices: an M-step that
    passed another type (a read-only view, another layout) would compile it
    at that call; ``tests/test_reps.py`` learns with both M-steps after this
    and checks that nothing more was compiled. Call it through
    :func:`symlearn_ros.reps.load_kernels` (once per process).
    """
    x = np.ones((1, 2, 2))
    weighted_scatter(x, x, np.ones(1), np.ones((1, 2)))
    blend_symmetric(x, x, np.ones(1))
    one, index = np.ones(1), np.ones(1, dtype=np.int64)
    cov_step_bisection(one, one, one, one, 0, 1.0, one, one, np.ones(2), index, 2 * index, index)


if __name__ == "__main__":  # `python -m symlearn_ros.reps_kernels`: the set-up warms the cache once
    warm_up()

"""Compiled (numba) covariance kernels of the REPS M-steps, bit for bit the numpy expressions they replace.

:func:`weighted_scatter` is the weighted-ML covariance of
:func:`~symlearn_ros.reps.weighted_ml_step` (``np.einsum("bnd,bne->bde")``
sums over the samples one at a time, in order, from 0, and so does the
kernel); :func:`blend_symmetric` the new covariance of
:func:`~symlearn_ros.reps.reps_step`. Both do the same IEEE operations in the
same order as the numpy code (no fused multiply-add, no reassociation), so
the results are the same bits; ``tests/test_reps.py`` compares them with the
numpy expressions. They replace many passes over ``(B, d, d)`` temporaries
by one. Compiled code is cached on disk (``cache=True``, in ``__pycache__``
beside this file); ``python -m symlearn_ros.reps_kernels`` warms the cache.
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


def warm_up() -> None:
    """Compile (or load from the on-disk cache) both kernels."""
    x = np.ones((1, 2, 2))
    weighted_scatter(x, x, np.ones(1), np.ones((1, 2)))
    blend_symmetric(x, x, np.ones(1))


if __name__ == "__main__":  # `python -m symlearn_ros.reps_kernels`: the set-up warms the cache once
    warm_up()

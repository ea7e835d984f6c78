"""Gaussian helpers: the KL divergence of eq. (8) and covariance hygiene."""

from __future__ import annotations

import numpy as np

from symlearn_ros.validation import finite_array


def kl_gaussian(mu_p: object, S_p: object, mu_q: object, S_q: object) -> float:
    """KL(p || q) between two multivariate Gaussians, eq. (8).

    ``KL = 1/2 [tr(S_q^-1 S_p) + (mu_q - mu_p)^T S_q^-1 (mu_q - mu_p) - n + ln det S_q / det S_p]``

    Parameters
    ----------
    mu_p, mu_q : array_like, shape (n,)
    S_p, S_q : array_like, shape (n, n)
        Symmetric positive definite covariances.

    Returns
    -------
    float
        The divergence in nats (>= 0).

    Raises
    ------
    ValueError
        On shape mismatch, NaN/inf, or a covariance that is not positive definite.
    """
    mp = finite_array(mu_p, "mu_p", ndim=1)
    n = mp.size
    mq = finite_array(mu_q, "mu_q", shape=(n,))
    sp = finite_array(S_p, "S_p", shape=(n, n))
    sq = finite_array(S_q, "S_q", shape=(n, n))
    lp = _cholesky(sp, "S_p")
    lq = _cholesky(sq, "S_q")
    # tr(S_q^-1 S_p) = ||L_q^-1 L_p||_F^2 ; Mahalanobis term via one triangular solve.
    a = np.linalg.solve(lq, lp)
    b = np.linalg.solve(lq, mq - mp)
    logdet_p = 2.0 * np.sum(np.log(np.diag(lp)))
    logdet_q = 2.0 * np.sum(np.log(np.diag(lq)))
    kl = 0.5 * (np.sum(a * a) + b @ b - n + logdet_q - logdet_p)
    return float(max(kl, 0.0))


def _cholesky(s: np.ndarray, name: str) -> np.ndarray:
    sym = 0.5 * (s + s.T)
    try:
        return np.linalg.cholesky(sym)
    except np.linalg.LinAlgError as exc:
        smallest = float(np.linalg.eigvalsh(sym)[0])
        raise ValueError(f"{name} is not positive definite (smallest eigenvalue {smallest:.3g})") from exc


def is_spd(S: object, tol: float = 0.0) -> bool:
    """Whether ``S`` (n, n) is symmetric with all eigenvalues > ``tol``."""
    arr = np.asarray(S, dtype=float)
    if arr.ndim != 2 or arr.shape[0] != arr.shape[1] or not np.all(np.isfinite(arr)):
        return False
    if not np.allclose(arr, arr.T, rtol=1e-10, atol=1e-14):
        return False
    return bool(np.linalg.eigvalsh(arr)[0] > tol)


def nearest_spd(S: object, min_eig: float = 1e-10) -> np.ndarray:
    """Symmetric part of ``S`` with eigenvalues clipped below at ``min_eig``.

    This is the Frobenius-nearest symmetric matrix with spectrum >= min_eig
    (Higham 1988 for the symmetric case).
    """
    arr = finite_array(S, "S", ndim=2)
    sym = 0.5 * (arr + arr.T)
    vals, vecs = np.linalg.eigh(sym)
    out = (vecs * np.maximum(vals, min_eig)) @ vecs.T
    return 0.5 * (out + out.T)

"""Episodic REPS (eq. 9): the dual, the KL bound, convergence, reuse and input checks."""

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from symlearn_ros import reps as reps_module
from symlearn_ros import reps_kernels
from symlearn_ros.gaussian import kl_gaussian
from symlearn_ros.reps import REPS, BatchREPS, reps_step, solve_temperature, update_validated

ROOT = Path(__file__).resolve().parents[1]


def _random_problem(rng: np.random.Generator, d: int, n: int):
    a = rng.normal(size=(d, d))
    cov = a @ a.T / d + 10 ** rng.uniform(-4, 0) * np.eye(d)
    mean = rng.normal(size=d)
    # Samples from the distribution, shifted so the reweighted mean moves.
    samples = rng.multivariate_normal(mean, cov, size=n) + rng.uniform(0, 2) * rng.normal(size=d)
    rewards = -np.sum((samples - rng.normal(size=d)) ** 2, axis=1) * 10 ** rng.uniform(-3, 3)
    return mean, cov, samples, rewards


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    d=st.integers(1, 64),
    n=st.integers(2, 25),
    log_eps=st.floats(-3.0, 1.0),
)
def test_update_respects_the_kl_bound_and_reports_the_exact_kl(seed, d, n, log_eps):
    rng = np.random.default_rng(seed)
    mean, cov, samples, rewards = _random_problem(rng, d, n)
    eps = 10.0**log_eps
    res = REPS(eps, mean=mean, cov=cov).update(samples, rewards)
    kl = kl_gaussian(res.mean, res.cov, mean, cov)
    assert kl <= eps * (1 + 1e-9) + 1e-12
    assert res.kl == pytest.approx(kl, rel=1e-6, abs=1e-9)
    assert res.kl == pytest.approx(res.kl_mean + res.kl_cov, rel=1e-12, abs=1e-15)
    assert np.linalg.eigvalsh(res.cov)[0] > 0


def test_temperature_minimizes_the_dual_and_matches_the_sample_kl():
    rng = np.random.default_rng(3)
    rewards = rng.normal(size=(4, 12)) * [[1.0], [100.0], [1e-4], [3.0]] - 50.0
    for eps in (0.05, 0.5, 1.5):
        eta, p, sample_kl = solve_temperature(rewards, eps)
        np.testing.assert_allclose(sample_kl, eps, atol=1e-8)
        np.testing.assert_allclose(p.sum(axis=1), 1.0)
        for b in range(rewards.shape[0]):
            shifted = rewards[b] - rewards[b].max()

            def dual(e: float, s=shifted) -> float:
                return e * eps + e * np.log(np.mean(np.exp(s / e)))

            best = dual(eta[b])
            for factor in (0.99, 1.01, 0.9, 1.1):
                assert best <= dual(eta[b] * factor) + 1e-12 * abs(best)
            expected = np.exp(shifted / eta[b])
            np.testing.assert_allclose(p[b], expected / expected.sum(), rtol=1e-10)


def test_temperature_scales_with_rewards_and_ignores_their_offset():
    rng = np.random.default_rng(4)
    rewards = rng.normal(size=(1, 10))
    eta, p, _ = solve_temperature(rewards, 0.7)
    eta2, p2, _ = solve_temperature(1e3 * rewards - 1e6, 0.7)
    np.testing.assert_allclose(eta2, 1e3 * eta, rtol=1e-8)
    np.testing.assert_allclose(p2, p, rtol=1e-6, atol=1e-12)


def test_greedy_and_flat_reward_edge_cases():
    rewards = np.array([[0.0, -1.0, -2.0, -3.0], [5.0, 5.0, 5.0, 5.0]])
    eta, p, sample_kl = solve_temperature(rewards, 10.0)  # epsilon > log N: constraint inactive
    assert p[0, 0] == pytest.approx(1.0)
    assert sample_kl[0] == pytest.approx(np.log(4))
    assert eta[1] == np.inf
    np.testing.assert_allclose(p[1], 0.25)
    assert sample_kl[1] == 0.0


def test_converges_on_a_quadratic():
    rng = np.random.default_rng(5)
    d, optimum = 5, np.array([1.0, -2.0, 0.5, 3.0, -1.0])
    reps = REPS(1.0, mean=np.zeros(d), cov=4.0 * np.eye(d), reuse=10)
    for _ in range(300):
        theta = rng.multivariate_normal(reps.mean, reps.cov, size=10)
        reps.update(theta, -np.sum((theta - optimum) ** 2, axis=1))
    assert np.linalg.norm(reps.mean - optimum) < 0.05
    assert np.trace(reps.cov) < 0.01


def test_reuse_buffers_the_last_samples_and_uses_them_in_the_next_update():
    rng = np.random.default_rng(6)
    d = 4
    mean, cov = np.zeros(d), np.eye(d)
    reps = BatchREPS(0.5, mean[None], cov[None], reuse=3)
    x1, r1 = rng.normal(size=(1, 8, d)), rng.normal(size=(1, 8))
    reps.update(x1, r1)
    np.testing.assert_array_equal(reps.buffer_samples, x1[:, -3:])
    np.testing.assert_array_equal(reps.buffer_rewards, r1[:, -3:])
    x2, r2 = rng.normal(size=(1, 5, d)), rng.normal(size=(1, 5))
    old_mean, old_cov = reps.mean.copy(), reps.cov.copy()
    res = reps.update(x2, r2)
    manual = reps_step(
        old_mean,
        old_cov,
        np.linalg.cholesky(old_cov),
        np.concatenate([x1[:, -3:], x2], 1),
        np.concatenate([r1[:, -3:], r2], 1),
        0.5,
    )
    np.testing.assert_allclose(res.mean, manual.mean, rtol=1e-12)
    np.testing.assert_allclose(res.cov, manual.cov, rtol=1e-12)


def test_batch_equals_independent_single_runs():
    rng = np.random.default_rng(7)
    d, n, b = 6, 10, 3
    problems = [_random_problem(rng, d, n) for _ in range(b)]
    batch = BatchREPS(0.3, np.stack([p[0] for p in problems]), np.stack([p[1] for p in problems]))
    res = batch.update(np.stack([p[2] for p in problems]), np.stack([p[3] for p in problems]))
    for i, (mean, cov, x, r) in enumerate(problems):
        single = REPS(0.3, mean=mean, cov=cov).update(x, r)
        np.testing.assert_allclose(res.mean[i], single.mean, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(res.cov[i], single.cov, rtol=1e-10, atol=1e-12)


def test_update_unpacks_as_mean_and_cov():
    rng = np.random.default_rng(8)
    mean, cov, x, r = _random_problem(rng, 3, 10)
    new_mean, new_cov = REPS(0.5).update(x, r, mean, cov)
    assert new_mean.shape == (3,) and new_cov.shape == (3, 3)


@pytest.mark.parametrize("eps", [0.0, -1.0, float("nan"), float("inf"), "a"])
def test_bad_epsilon_raises(eps):
    with pytest.raises(ValueError, match="epsilon"):
        REPS(eps)


def test_bad_inputs_raise_clear_errors():
    rng = np.random.default_rng(9)
    mean, cov, x, r = _random_problem(rng, 3, 6)
    reps = REPS(0.5, mean=mean, cov=cov)
    bad = r.copy()
    bad[2] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        reps.update(x, bad)
    with pytest.raises(ValueError, match="one per sample"):
        reps.update(x, r[:-1])
    with pytest.raises(ValueError, match="empty batch"):
        reps.update(np.zeros((0, 3)), np.zeros(0))
    with pytest.raises(ValueError, match="at least 2 samples"):
        reps.update(x[:1], r[:1])
    with pytest.raises(ValueError, match="no search distribution"):
        REPS(0.5).update(x, r)
    with pytest.raises(ValueError, match="positive definite"):
        REPS(0.5, mean=np.zeros(2), cov=np.diag([1.0, 0.0]))
    with pytest.raises(ValueError, match="cov_share"):
        REPS(0.5, cov_share=1.0)
    # A failed update leaves the distribution untouched.
    np.testing.assert_array_equal(reps.mean, mean)


# ------------------------------------------------------------ weighted ML M-step
def test_weighted_ml_converges_on_a_quadratic_and_contracts_its_covariance():
    rng = np.random.default_rng(11)
    d, optimum = 4, np.array([0.8, -0.5, 0.3, 1.2])
    reps = REPS(1.0, mean=np.zeros(d), cov=np.eye(d), reuse=20, m_step="weighted_ml", min_variance=1e-8)
    traces = []
    for _ in range(60):
        theta = rng.multivariate_normal(reps.mean, reps.cov, size=20)
        res = reps.update(theta, -np.sum((theta - optimum) ** 2, axis=1))
        assert res.sample_kl == pytest.approx(1.0, abs=1e-8)  # the bound REPS puts on the sample weights
        traces.append(np.trace(reps.cov))
    assert np.linalg.norm(reps.mean - optimum) < 0.02
    assert traces[-1] < 1e-3 * d  # from 4
    assert np.all(np.diff(traces[:10]) < 0)  # contracts update after update while it closes in


def test_weighted_ml_is_the_weighted_mean_and_unbiased_weighted_covariance_plus_the_floor():
    rng = np.random.default_rng(12)
    mean, cov, x, r = _random_problem(rng, 5, 9)
    floor = np.linspace(1e-6, 5e-6, 5)
    res = REPS(0.8, mean=mean, cov=cov, m_step="weighted_ml", min_variance=floor).update(x, r)
    _, p, _ = solve_temperature(r[None], 0.8)
    p = p[0]
    mu = p @ x
    scatter = (p[:, None] * (x - mu)).T @ (x - mu) / (1.0 - p @ p)
    np.testing.assert_allclose(res.mean, mu, rtol=1e-12)
    np.testing.assert_allclose(res.cov, scatter + np.diag(floor), rtol=1e-10, atol=1e-15)
    assert res.kl == pytest.approx(kl_gaussian(res.mean, res.cov, mean, cov), rel=1e-8)
    assert res.kl == pytest.approx(res.kl_mean + res.kl_cov, rel=1e-12)
    assert (res.mean_step, res.cov_step) == (1.0, 1.0)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), d=st.integers(10, 60), n=st.integers(2, 9), log_floor=st.floats(-9.0, -3.0))
def test_weighted_ml_stays_positive_definite_with_fewer_samples_than_dimensions(seed, d, n, log_floor):
    rng = np.random.default_rng(seed)
    mean, cov, x, r = _random_problem(rng, d, n)
    floor = 10.0**log_floor
    res = REPS(1.0, mean=mean, cov=cov, m_step="weighted_ml", min_variance=floor).update(x, r)
    np.testing.assert_allclose(res.cov, res.cov.T, rtol=0, atol=1e-15 * np.abs(res.cov).max())
    # rank <= n - 1 < d: the floor alone keeps it positive definite, and no eigenvalue falls below it.
    assert np.linalg.eigvalsh(res.cov)[0] >= floor - 1e-12 * np.abs(res.cov).max()  # up to eigvalsh rounding
    assert np.isfinite(res.kl) and res.kl >= 0


def test_weighted_ml_needs_a_positive_floor_and_m_step_names_are_checked():
    with pytest.raises(ValueError, match="min_variance > 0"):
        REPS(1.0, mean=np.zeros(3), cov=np.eye(3), m_step="weighted_ml")
    with pytest.raises(ValueError, match="3 entries"):
        REPS(1.0, mean=np.zeros(3), cov=np.eye(3), m_step="weighted_ml", min_variance=[1e-6, 1e-6])
    with pytest.raises(ValueError, match="m_step must be one of kl_split, weighted_ml"):
        REPS(1.0, m_step="cma")


def test_weighted_ml_state_round_trips_with_its_floor():
    rng = np.random.default_rng(13)
    mean, cov, x, r = _random_problem(rng, 4, 8)
    reps = BatchREPS(1.0, mean[None], cov[None], reuse=4, m_step="weighted_ml", min_variance=2e-6)
    reps.update(x[None], r[None])
    back = BatchREPS.from_state_arrays(1.0, 4, 0.05, reps.state_arrays("b_"), "b_", "weighted_ml")
    np.testing.assert_array_equal(back.min_variance, reps.min_variance)
    a, b = reps.update(x[None, :3], r[None, :3]), back.update(x[None, :3], r[None, :3])
    np.testing.assert_array_equal(a.cov, b.cov)


@pytest.mark.parametrize("b, n, d", [(1, 2, 1), (5, 20, 30), (3, 7, 38)])
def test_compiled_covariance_kernels_are_the_numpy_expressions_bit_for_bit(b, n, d):
    rng = np.random.default_rng(b * 100 + n + d)
    centred = rng.normal(size=(b, n, d))
    p = rng.dirichlet(np.ones(n), size=b)
    scale, floor = 1.0 / (1.0 - np.sum(p * p, axis=1)), rng.uniform(1e-4, 1e-2, size=(b, d))
    weighted = p[:, :, None] * centred
    scatter = np.einsum("bnd,bne->bde", weighted, centred) * scale[:, None, None]  # the numpy reference
    reference = 0.5 * (scatter + scatter.transpose(0, 2, 1)) + np.eye(d) * floor[:, None, :]
    np.testing.assert_array_equal(reps_kernels.weighted_scatter(weighted, centred, scale, floor), reference)
    a = rng.normal(size=(b, d, d))
    cov, second, step = a @ a.transpose(0, 2, 1), np.matmul(weighted.transpose(0, 2, 1), weighted), rng.random(b)
    c = step[:, None, None]
    blend = (1.0 - c) * cov + c * second
    np.testing.assert_array_equal(
        reps_kernels.blend_symmetric(cov, second, step), 0.5 * (blend + blend.transpose(0, 2, 1))
    )


#: (M-step, runs, dim) of instances in several groups, as the Table I study's lockstep has them.
GROUPED = [("kl_split", 3, 6), ("weighted_ml", 2, 6), ("kl_split", 2, 9), ("weighted_ml", 1, 4), ("kl_split", 2, 6)]


def test_grouped_updates_with_shared_weights_are_each_instance_alone_bit_for_bit():
    rng = np.random.default_rng(11)
    problems = []
    for m_step, runs, d in GROUPED:
        draws = [_random_problem(rng, d, 12) for _ in range(runs)]
        problems.append((m_step, *(np.stack([q[k] for q in draws]) for k in range(4))))

    def make(m_step, mean, cov):
        return BatchREPS(0.7, mean, cov, reuse=4, m_step=m_step, min_variance=1e-3)

    together = [make(m, mean, cov) for m, mean, cov, _, _ in problems]
    alone = [make(m, mean, cov) for m, mean, cov, _, _ in problems]
    for step in range(3):  # the second and third updates reuse samples
        x = [q[3] + 0.1 * step for q in problems]
        r = [q[4] * (1 + step) for q in problems]
        grouped = update_validated(together, x, r, kl=False)
        for reps, xi, ri, res, (m_step, *_) in zip(alone, x, r, grouped, problems):
            own = reps.update(xi, ri)
            np.testing.assert_array_equal(res.mean, own.mean)
            np.testing.assert_array_equal(res.cov, own.cov)
            np.testing.assert_array_equal(res.eta, own.eta)
            assert np.all(np.isnan(res.kl)) if m_step == "weighted_ml" else np.array_equal(res.kl, own.kl)


def test_grouped_updates_leave_each_instance_the_cholesky_factors_of_its_own_covariance_bit_for_bit():
    rng = np.random.default_rng(12)
    instances, x, r = [], [], []
    for m_step, runs, d in GROUPED:
        draws = [_random_problem(rng, d, 12) for _ in range(runs)]
        mean, cov, samples, rewards = (np.stack([q[k] for q in draws]) for k in range(4))
        instances.append(BatchREPS(0.7, mean, cov, reuse=4, m_step=m_step, min_variance=1e-3))
        x.append(samples)
        r.append(rewards)
    update_validated(instances, x, r)
    for reps in instances:
        cached = reps.cholesky()  # computed for the whole group in update_validated
        reps._chol = None
        np.testing.assert_array_equal(cached, reps.cholesky())
    not_positive_definite = np.stack([np.eye(3), -np.eye(3)])
    assert reps_module._cholesky_or_none(not_positive_definite) is None  # left to BatchREPS.cholesky's error


def _numpy_cov_step(lam: np.ndarray, dim: int, bound: float) -> np.ndarray:
    """The covariance step search as plain numpy (the reference of the compiled bisection)."""
    grid, n_runs = reps_module.ALPHA_GRID, lam.shape[0]
    lo, hi = np.zeros(n_runs), np.ones(n_runs)
    frac = np.linspace(0.0, 1.0, grid)
    for _ in range(reps_module.ALPHA_LEVELS):
        span = hi - lo
        first, last = np.ones(n_runs, dtype=int), np.full(n_runs, grid)
        while np.any(first < last):
            mid = (first + last) // 2
            bad = reps_module._cov_kl(lo + span * frac[np.minimum(mid, grid - 1)], lam, dim) > bound
            active = first < last
            last = np.where(active & bad, mid, last)
            first = np.where(active & ~bad, mid + 1, first)
        lo_new, hi_new = lo + span * frac[first - 1], lo + span * frac[np.minimum(first, grid - 1)]
        lo, hi = lo_new, np.where(first < grid, hi_new, lo_new)
    return lo


def test_compiled_covariance_step_search_is_the_numpy_search_bit_for_bit():
    rng = np.random.default_rng(21)
    for _ in range(200):
        runs, rank = rng.integers(1, 120), rng.integers(1, 25)
        dim = rank + rng.integers(0, 15)
        lam = rng.exponential(rng.uniform(0.01, 20), size=(runs, rank)) * (rng.random((runs, rank)) > 0.1)
        bound = rng.uniform(1e-3, 0.5)
        np.testing.assert_array_equal(reps_module._largest_cov_step(lam, dim, bound), _numpy_cov_step(lam, dim, bound))


#: A process that loads the kernels, then learns with both M-steps (single runs, batches, DL/SL/RSL, a checkpoint
#: round trip); prints how each kernel was loaded and whether learning needed a type the warm-up had not loaded.
LOADER = textwrap.dedent(
    """
    import sys
    import numpy as np
    from symlearn_ros.experiments.path_tasks import make_path_task
    from symlearn_ros.learning import Strategy, make_strategy
    from symlearn_ros.promp import ProMP
    from symlearn_ros.reps import REPS, BatchREPS, load_kernels
    from symlearn_ros.surfaces import Plane

    kernels = load_kernels()
    dispatchers = [kernels.weighted_scatter, kernels.blend_symmetric, kernels.cov_step_bisection]
    loaded = [list(f.signatures) for f in dispatchers]
    hits = all(f.stats.cache_hits for f in dispatchers)
    misses = any(f.stats.cache_misses for f in dispatchers)
    print("hits", hits, "misses", misses)
    rng = np.random.default_rng(0)
    for m_step in ("kl_split", "weighted_ml"):
        single = REPS(0.5, mean=np.zeros(5), cov=np.eye(5), reuse=3, m_step=m_step, min_variance=1e-3)
        batch = BatchREPS(0.5, np.zeros((3, 5)), np.tile(np.eye(5), (3, 1, 1)), m_step=m_step, min_variance=[1e-3] * 5)
        for _ in range(2):
            x = rng.normal(size=(3, 8, 5))
            single.update(x[0], -np.sum(x[0] ** 2, axis=1))
            batch.update(x, -np.sum(x**2, axis=2))
        task = make_path_task("path_plane", n_steps=40)
        left, right = (ProMP(10, 0.02, min_variance=4e-4).fit(d) for d in task.demos(5, rng))
        plane = Plane([0.0, 1.0, 0.05], -0.01)
        for name, extra in (("DL", (right,)), ("SL", (None, plane)), ("RSL", (None, plane, 1e-4 * np.eye(4)))):
            strategy = make_strategy(name, left, *extra, m_step=m_step, n_steps=40, n_runs=2)
            for _ in range(2):
                proposal = strategy.propose_batch(6, [np.random.default_rng(s) for s in (1, 2)])
                strategy.update_batch(proposal, task.reward(proposal.left, proposal.right))
            strategy = Strategy.load(strategy.save(f"{sys.argv[1]}/{name}_{m_step}.npz"))
            proposal = strategy.propose_batch(6, [np.random.default_rng(s) for s in (1, 2)])
            strategy.update_batch(proposal, task.reward(proposal.left, proposal.right))
    print("new types", [list(f.signatures) for f in dispatchers] != loaded)
    """
)


def test_kernels_load_from_the_disk_cache_the_setup_writes_and_compile_without_it(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba"), "PYTHONPATH": str(ROOT)}

    def python(*args: str) -> str:
        done = subprocess.run([sys.executable, *args], env=env, capture_output=True, text=True, timeout=240)
        assert done.returncode == 0, done.stderr
        return done.stdout

    script = tmp_path / "loader.py"
    script.write_text(LOADER)
    # No cache (a fresh clone before `make setup`): compiled, and it learns.
    assert python(str(script), str(tmp_path)).splitlines() == ["hits False misses True", "new types False"]
    shutil.rmtree(tmp_path / "numba")
    python("-m", "symlearn_ros.reps_kernels")  # what `make setup` runs
    assert python(str(script), str(tmp_path)).splitlines() == ["hits True misses False", "new types False"]

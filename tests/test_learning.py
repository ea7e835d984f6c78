"""DL, SL and RSL (Section IV-B): parameters, rollouts, learning, checkpoints and input checks."""

import numpy as np
import pytest

from symlearn_ros.experiments.path_tasks import make_path_task, project_onto
from symlearn_ros.gaussian import kl_gaussian
from symlearn_ros.learning import DL, RSL, SL, Proposal, Strategy, demonstrated_start, make_strategy, pin_start
from symlearn_ros.promp import ProMP
from symlearn_ros.surfaces import ComposedSymmetry, Cylinder, Plane, Sphere, surface_from_params


def _promps(n_basis: int = 10, seed: int = 0) -> tuple[ProMP, ProMP]:
    task = make_path_task("path_plane", n_steps=40)
    left, right = task.demos(5, np.random.default_rng(seed))
    return ProMP(n_basis, 0.02, min_variance=4e-4).fit(left), ProMP(n_basis, 0.02, min_variance=4e-4).fit(right)


PLANE = Plane([0.0, 1.0, 0.05], -0.01)
COMPOSED = ComposedSymmetry([Plane([0.0, 1.0, 0.0], 0.0), Plane([1.0, 0.0, 0.2], -0.7)])


def _strategies(**kw):
    left, right = _promps()
    cov4 = 1e-4 * np.eye(4)
    return {
        "DL": DL(left, right, **kw),
        "SL": SL(left, PLANE, **kw),
        "RSL": RSL(left, PLANE, cov4, **kw),
        "SL-composed": SL(left, COMPOSED, **kw),
        "RSL-composed": RSL(left, COMPOSED, 1e-4 * np.eye(8), **kw),
    }


def test_sl_halves_the_parameter_count_and_rsl_adds_the_surface():
    s = _strategies()
    assert s["DL"].n_params == 60
    assert s["SL"].n_params == s["DL"].n_params // 2 == 30
    assert s["RSL"].n_params == 30 + 4
    assert s["RSL-composed"].n_params == 30 + 8
    sphere = RSL(_promps()[0], Sphere([0.6, -0.6, 0.0], 0.6), 1e-4 * np.eye(4))
    cylinder = RSL(_promps()[0], Cylinder([0.6, -0.6, 0.0], [0, 0, 1], 0.6), 1e-4 * np.eye(7))
    assert (sphere.n_params, cylinder.n_params) == (34, 37)


def test_rollouts_are_the_promp_trajectories_and_their_mirror_images():
    rng = np.random.default_rng(1)
    left_promp, _ = _promps()
    for name, strategy in _strategies(n_steps=40).items():
        prop = strategy.propose(6, rng)
        assert prop.left.shape == prop.right.shape == (6, 40, 3)
        assert prop.params.shape == (6, strategy.n_params)
        n = left_promp.n_weights
        np.testing.assert_allclose(prop.left, left_promp.trajectory(prop.params[:, :n], 40), atol=1e-12)
        if name == "DL":
            np.testing.assert_allclose(prop.right, left_promp.trajectory(prop.params[:, n:], 40), atol=1e-12)
            assert prop.surfaces is None
        elif name.startswith("SL"):
            np.testing.assert_allclose(prop.right, strategy.surface().reflect(prop.left), atol=1e-12)
        else:  # every rollout mirrored through its own sampled surface
            kind = strategy.surface0.kind
            assert not np.allclose(prop.surfaces[0], prop.surfaces[1])
            for r in range(6):
                mirror = surface_from_params(kind, prop.params[r, n:]).reflect(prop.left[r])
                np.testing.assert_allclose(prop.right[r], mirror, atol=1e-12)


def test_sl_mean_policy_is_the_mean_trajectory_and_its_reflection():
    left, right = _promps()
    sl = SL(left, COMPOSED, n_steps=40)
    lt, rt = sl.mean_trajectories()
    np.testing.assert_allclose(lt, left.mean_trajectory(40), atol=1e-12)
    np.testing.assert_allclose(rt, COMPOSED.reflect(left.mean_trajectory(40)), atol=1e-12)
    dl = DL(left, right, n_steps=40)
    np.testing.assert_allclose(dl.mean_trajectories()[1], right.mean_trajectory(40), atol=1e-12)


def test_every_update_respects_the_kl_bound_per_reps():
    rng = np.random.default_rng(2)
    task = make_path_task("path_plane", n_steps=40)
    for strategy in _strategies(n_steps=40, epsilon=0.3).values():
        for _ in range(3):
            before = [(r.mean[0].copy(), r.cov[0].copy()) for r in strategy._reps]
            prop = strategy.propose(8, rng)
            info = strategy.update(prop, task.reward(prop.left, prop.right))
            assert info.kl <= 0.3 * (1 + 1e-9)
            for (m0, c0), reps, kl in zip(before, strategy._reps, info.kl_blocks):
                assert kl_gaussian(reps.mean[0], reps.cov[0], m0, c0) == pytest.approx(kl, rel=1e-6, abs=1e-9)
            assert np.isfinite(info.eta)
        assert strategy.n_updates == 3


def test_rsl_surface_moves_toward_the_true_plane():
    """Small unknown-plane problem: the reference lies on a plane shifted 4 cm and tilted 5°."""
    task = make_path_task("path_plane", n_steps=30)
    left, right = task.demos(5, np.random.default_rng(3))
    promp = ProMP(10, 0.02, min_variance=4e-4).fit(left)
    rho0 = task.surface
    tilt = np.deg2rad(5.0)
    n = rho0.normal
    axis = np.cross(n, [0.0, 0.0, 1.0])
    axis /= np.linalg.norm(axis)
    n_true = n * np.cos(tilt) + np.cross(axis, n) * np.sin(tilt)
    true = Plane(n_true, -(n_true @ (task.anchor + 0.04 * n)))
    unknown = task.with_surface(true)
    runs = 4
    rsl = RSL(promp, rho0, 1e-4 * np.eye(4), n_steps=30, n_runs=runs)
    rngs = [np.random.default_rng(10 + i) for i in range(runs)]

    def surface_error(s: Plane) -> float:  # rms distance of the true reference from the learned plane
        return float(np.sqrt(np.mean(np.sum((project_onto(s, unknown.reference) - unknown.reference) ** 2, axis=1))))

    start = np.mean([surface_error(rsl.surface(i)) for i in range(runs)])
    for _ in range(80):
        prop = rsl.propose_batch(10, rngs)
        rsl.update_batch(prop, unknown.reward(prop.left, prop.right))
    end = np.mean([surface_error(rsl.surface(i)) for i in range(runs)])
    assert start > 0.03
    assert end < 0.3 * start


def test_weighted_ml_floors_weights_at_the_promp_floor_and_surfaces_at_the_surface_floor():
    left, right = _promps()
    rsl = RSL(left, PLANE, 1e-4 * np.eye(4), surface_min_variance=3e-6, m_step="weighted_ml", reuse=0)
    dl = DL(left, right, m_step="weighted_ml")
    np.testing.assert_array_equal(rsl._reps[0].min_variance, np.r_[np.full(30, 4e-4), np.full(4, 3e-6)])
    assert all(np.all(r.min_variance == 4e-4) for r in dl._reps)
    task = make_path_task("path_plane", n_steps=100)
    rng = np.random.default_rng(5)
    for strategy in (rsl, dl):
        prop = strategy.propose(6, rng)  # 6 samples for 34 or 2 x 30 parameters
        info = strategy.update(prop, task.reward(prop.left, prop.right))
        assert info.sample_kl == pytest.approx(strategy.epsilon, abs=1e-8)
        for reps in strategy._reps:
            assert np.all(np.linalg.eigvalsh(reps.cov[0]) >= 0.999 * reps.min_variance.min())
    assert rsl.m_step == "weighted_ml" and "weighted_ml" in repr(rsl)


@pytest.mark.parametrize("m_step", ["kl_split", "weighted_ml"])
@pytest.mark.parametrize("name", ["DL", "SL", "RSL", "RSL-composed"])
def test_checkpoint_restore_continues_bit_for_bit(name, m_step, tmp_path):
    task = make_path_task("path_plane", n_steps=40)
    strategy = _strategies(n_steps=40, reuse=4, m_step=m_step)[name]
    rng = np.random.default_rng(4)
    for _ in range(3):
        prop = strategy.propose(6, rng)
        strategy.update(prop, task.reward(prop.left, prop.right))
    path = strategy.save(tmp_path / "ckpt", rng=rng)
    assert path.suffix == ".npz"
    restored = Strategy.load(path)
    restored_rng = Strategy.load_rng(path)
    assert type(restored) is type(strategy) and restored.n_updates == 3
    for _ in range(3):
        a, b = strategy.propose(6, rng), restored.propose(6, restored_rng)
        np.testing.assert_array_equal(a.params, b.params)
        np.testing.assert_array_equal(a.right, b.right)
        ia = strategy.update(a, task.reward(a.left, a.right))
        ib = restored.update(b, task.reward(b.left, b.right))
        assert ia.kl == ib.kl and ia.eta == ib.eta
    assert restored.m_step == m_step
    for ra, rb in zip(strategy._reps, restored._reps):
        np.testing.assert_array_equal(ra.min_variance, rb.min_variance)
        np.testing.assert_array_equal(ra.mean, rb.mean)
        np.testing.assert_array_equal(ra.cov, rb.cov)
        np.testing.assert_array_equal(ra.buffer_samples, rb.buffer_samples)


START = np.array([[0.6, 0.15, 0.0], [0.6, -0.15, 0.0]])


def test_pin_start_is_the_minimum_norm_weight_change_that_moves_the_first_point():
    promp, _ = _promps()
    w = np.random.default_rng(8).normal(size=(5, promp.n_weights))
    paths = promp.trajectory(w, 40)
    pinned = pin_start(promp, paths, START[0])
    np.testing.assert_allclose(pinned[:, 0], np.broadcast_to(START[0], (5, 3)), atol=1e-12)
    # The same as conditioning each axis' weights on the first point with an isotropic prior.
    phi0 = promp.basis(0.0)[0]
    blocks = w.reshape(5, 3, promp.n_basis)
    moved = blocks + phi0 * ((START[0][None, :] - blocks @ phi0) / (phi0 @ phi0))[..., None]
    np.testing.assert_allclose(pinned, promp.trajectory(moved.reshape(5, -1), 40), atol=1e-12)
    # The change fades with the basis overlap: the end of the motion is where it was.
    np.testing.assert_allclose(pinned[:, -1], paths[:, -1], atol=1e-3 * np.abs(START[0] - paths[:, 0]).max())


@pytest.mark.parametrize("name", ["DL", "SL", "RSL"])
def test_a_strategy_with_a_start_starts_every_rollout_and_its_mean_there_and_keeps_it(name, tmp_path):
    rng = np.random.default_rng(9)
    free, pinned = _strategies(n_steps=40)[name], _strategies(n_steps=40, start=START)[name]
    a, b = free.propose(6, np.random.default_rng(9)), pinned.propose(6, rng)
    np.testing.assert_array_equal(a.params, b.params)  # the same samples, moved
    np.testing.assert_allclose(b.left[:, 0], np.broadcast_to(START[0], (6, 3)), atol=1e-12)
    np.testing.assert_allclose(b.right[:, 0], np.broadcast_to(START[1], (6, 3)), atol=1e-12)
    assert np.abs(a.right[:, 0] - START[1]).max() > 1e-3  # they did not start there on their own
    mean_left, mean_right = pinned.mean_trajectories()
    np.testing.assert_allclose([mean_left[0], mean_right[0]], START, atol=1e-12)
    restored = Strategy.load(pinned.save(tmp_path / "ckpt"))
    np.testing.assert_array_equal(restored.start, START)
    np.testing.assert_array_equal(restored.trajectories(b.params)[1], b.right)
    with pytest.raises(ValueError, match="start"):
        _strategies(start=START[0])


def test_demonstrated_start_is_the_mean_first_point_of_each_arm():
    task = make_path_task("path_plane", n_steps=40)
    left, right = task.demos(5, np.random.default_rng(0))
    np.testing.assert_allclose(demonstrated_start(left, right), [left[:, 0].mean(0), right[:, 0].mean(0)])


def test_checkpoint_without_rng_and_wrong_files(tmp_path):
    sl = _strategies()["SL"]
    path = sl.save(tmp_path / "sl.npz")
    assert Strategy.load_rng(path) is None
    assert isinstance(SL.load(path), SL)
    with pytest.raises(ValueError, match="holds a SL"):
        DL.load(path)
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(ValueError, match="not a symlearn_ros.Strategy"):
        Strategy.load(tmp_path / "other.npz")
    (tmp_path / "junk.npz").write_text("not a zip")
    with pytest.raises(ValueError, match="cannot read"):
        Strategy.load(tmp_path / "junk.npz")


def test_batched_runs_equal_single_runs():
    left, right = _promps()
    task = make_path_task("path_plane", n_steps=40)
    batch = DL(left, right, n_steps=40, n_runs=2)
    single = DL(left, right, n_steps=40)
    rngs = [np.random.default_rng(5), np.random.default_rng(6)]
    rng = np.random.default_rng(5)
    for _ in range(4):
        pb, ps = batch.propose_batch(7, rngs), single.propose(7, rng)
        np.testing.assert_allclose(pb.params[0], ps.params, rtol=1e-12, atol=1e-14)
        batch.update_batch(pb, task.reward(pb.left, pb.right))
        single.update(ps, task.reward(ps.left, ps.right))
    np.testing.assert_allclose(batch.mean_params()[0], single.mean_params()[0], rtol=1e-10, atol=1e-12)


def test_policy_promps_of_sl_are_the_left_promp_and_its_exact_mirror():
    left, _ = _promps()
    sl = SL(left, PLANE, n_steps=40)
    p1, p2 = sl.policy_promps()
    np.testing.assert_allclose(p1.mean_w, left.mean_w)
    np.testing.assert_allclose(p2.mean_trajectory(40), PLANE.reflect(left.mean_trajectory(40)), atol=1e-9)


def test_bad_inputs_raise_clear_errors():
    left, right = _promps()
    task = make_path_task("path_plane", n_steps=40)
    sl = SL(left, PLANE, n_steps=40)
    rng = np.random.default_rng(7)
    prop = sl.propose(5, rng)
    rewards = task.reward(prop.left, prop.right)
    bad = rewards.copy()
    bad[1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        sl.update(prop, bad)
    with pytest.raises(ValueError, match="one per rollout"):
        sl.update(prop, rewards[:3])
    with pytest.raises(ValueError, match="Proposal"):
        sl.update("rollouts", rewards)
    assert sl.n_updates == 0  # nothing changed
    sl.update(prop, rewards)
    with pytest.raises(ValueError, match="made at update 0"):
        sl.update(prop, rewards)  # stale proposal
    with pytest.raises(ValueError, match="epsilon"):
        SL(left, PLANE, epsilon=0.0)
    with pytest.raises(ValueError, match="n_rollouts"):
        sl.propose(0, rng)
    with pytest.raises(ValueError, match="Generator"):
        sl.propose(5, 42)
    with pytest.raises(ValueError, match="positive definite"):
        DL(left.with_distribution(left.mean_w, np.zeros((30, 30))), right)
    with pytest.raises(ValueError, match="needs a surface"):
        make_strategy("SL", left)
    with pytest.raises(ValueError, match="must be one of"):
        make_strategy("XL", left)
    batch = SL(left, PLANE, n_runs=2)
    with pytest.raises(ValueError, match="_batch"):
        batch.propose(5, rng)
    with pytest.raises(ValueError, match="2 generators"):
        batch.propose_batch(5, [rng])
    assert isinstance(prop, Proposal)


@pytest.mark.parametrize("name", ["DL", "SL", "RSL-composed"])
def test_normals_drawn_for_several_updates_at_once_propose_the_same_rollouts_bit_for_bit(name):
    task = make_path_task("path_plane", n_steps=40)
    one, chunked = (_strategies(n_steps=40, n_runs=2)[name] for _ in range(2))
    rngs, chunk_rngs = ([np.random.default_rng(s) for s in (3, 4)] for _ in range(2))
    ahead = np.stack([g.standard_normal((4, 6, chunked.n_params)) for g in chunk_rngs], axis=1)  # 4 updates
    for k in range(4):
        a, b = one.propose_batch(6, rngs), chunked.propose_normals(ahead[k])
        for field in ("left", "right", "params"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
        one.update_batch(a, task.reward(a.left, a.right))
        chunked.update_batch(b, task.reward(b.left, b.right))
    assert all(g.bit_generator.state == h.bit_generator.state for g, h in zip(rngs, chunk_rngs))
    with pytest.raises(ValueError, match="z must have shape"):
        chunked.propose_normals(ahead[0, :1])

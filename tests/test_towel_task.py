"""Towel task without ROS: demonstrations, scored rollouts, failed rollouts, determinism."""

import numpy as np
import pytest

from sim_bridge.cloth import TowelConfig
from sim_bridge.towel_scene import demonstration_fold_paths, reference_fold_path
from symlearn_ros.experiments import towel_task
from symlearn_ros.experiments.towel_task import FAILURE_REWARD, N_STEPS, TowelTask
from symlearn_ros.robot.model import ARMS

CFG = TowelConfig()
MIRROR = np.array([1.0, -1.0, 1.0])  # reflection in the plane y = 0 (the towel's centre plane)


@pytest.fixture(scope="module")
def task() -> TowelTask:
    return TowelTask()


@pytest.fixture(scope="module")
def reference(task):
    left, right = reference_fold_path(N_STEPS, CFG)
    return left, right, task.evaluate(left, right, 0)


def min_jerk_ramp() -> np.ndarray:
    s = np.linspace(0.0, 1.0, N_STEPS)[:, None]
    return s**3 * (10.0 - 15.0 * s + 6.0 * s**2)


# ------------------------------------------------------------- demonstrations
def test_demos_start_on_the_corners_stay_over_the_towel_and_are_roughly_mirror_symmetric(task):
    left, right = towel_task.demos(8, np.random.default_rng(4))
    assert left.shape == right.shape == (8, N_STEPS, 3)
    corners = np.array(reference_fold_path(2, CFG))[:, 0]  # left, right grasp points
    assert np.allclose(left[:, 0], corners[0]) and np.allclose(right[:, 0], corners[1])
    both = np.concatenate([left, right])
    # In the towel's workspace: over the table near the towel, where the grippers point down (x <= 0.80 m).
    assert np.all(both[..., 0] > CFG.near_edge_x - 0.05) and np.all(both[..., 0] < 0.80)
    assert np.all(np.abs(both[..., 1] - CFG.center_y) < 0.5 * CFG.size_y + 0.06)
    assert np.all(both[..., 2] > CFG.table.height - 0.01) and np.all(both[..., 2] < CFG.rest_height + 0.30)
    # The right hand is roughly the mirror image of the left, not exactly.
    gap = np.linalg.norm(left - right * MIRROR, axis=-1)  # (K, N_t)
    assert gap.mean() < 0.03 and gap.max() < 0.10
    assert np.all(gap.max(axis=1) > 0.005)
    # Not one motion repeated: the lay-down points differ between demonstrations.
    assert np.ptp(left[:, -1, 0]) > 0.01
    # The robot can execute every one of them (IK, joint limits).
    for lk, rk in zip(left, right):
        for arm, path in zip(ARMS, (lk, rk)):
            task.plan(arm, path)


def test_demos_are_deterministic_for_a_seed_and_zero_spread_is_the_reference_fold():
    a = towel_task.demos(3, np.random.default_rng(9))
    b = towel_task.demos(3, np.random.default_rng(9))
    c = towel_task.demos(3, np.random.default_rng(10))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])
    exact = demonstration_fold_paths(np.random.default_rng(0), N_STEPS, spread=0.0)
    assert np.allclose(exact, reference_fold_path(N_STEPS, CFG))
    with pytest.raises(ValueError, match="rng"):
        demonstration_fold_paths(5, N_STEPS)
    with pytest.raises(ValueError, match="spread"):
        demonstration_fold_paths(np.random.default_rng(0), N_STEPS, spread=-1.0)
    with pytest.raises(ValueError, match="k"):
        towel_task.demos(1, np.random.default_rng(0))


# ------------------------------------------------------------------ rollouts
def test_the_towel_follows_the_robots_forward_kinematics(task):
    left, right = reference_fold_path(N_STEPS, CFG)
    references = {arm: task.plan(arm, p) for arm, p in zip(ARMS, (left, right))}
    grip_left, grip_right = task.gripper_paths(references)
    assert grip_left.shape == (task.cloth_times.size, 3)
    # Through the rollout's samples, the FK of the joint references retraces the commanded path.
    sample_times = np.arange(N_STEPS) * task.dt
    for grip, path in ((grip_left, left), (grip_right, right)):
        assert np.allclose(grip[[0, -1]], path[[0, -1]], atol=1e-5)
        between = np.stack([np.interp(sample_times, task.cloth_times, grip[:, a]) for a in range(3)], axis=-1)
        assert np.abs(between - path).max() < 5e-4
    acc = task.joint_accelerations(references)
    assert acc.shape == (N_STEPS, 14)
    assert np.abs(acc[[0, -1]]).max() < 1e-2  # rest to rest: the clamped spline's knot accelerations are tiny


def test_reference_fold_scores_in_the_papers_converged_range_and_better_than_a_bad_fold(task, reference):
    _, _, good = reference
    assert good.ok and good.failure == "" and good.grasped.all()
    assert set(good.terms) == {"acc", "shape", "wrinkle"}
    assert good.reward == pytest.approx(sum(good.terms.values()))
    assert -1.8 < good.reward < -1.0  # Table II, converged: -1.2 to -1.5
    assert good.terms["acc"] == pytest.approx(-0.317, rel=0.05)  # the arms' IK of the fold
    # A bad fold: the hands come together while folding and crumple the towel.
    left, right = reference_fold_path(N_STEPS, CFG)
    inward = min_jerk_ramp() * [0.05, 0.5 * CFG.size_y - 0.02, 0.0]
    bad = task.evaluate(left - inward, right - inward * MIRROR, 0)
    assert bad.ok
    assert bad.reward < good.reward - 2.0


def test_an_unreachable_path_is_a_failed_rollout_with_the_penalty_and_a_reason(task):
    left, right = reference_fold_path(N_STEPS, CFG)
    far = left + min_jerk_ramp() * [0.6, 0.0, 0.0]  # lays the left corner down at x ≈ 1.3 m
    out = task.evaluate(far, right, 0)
    assert out.reward == FAILURE_REWARD and not out.ok
    assert out.failure.startswith("left arm: IK failed at trajectory point")
    assert out.terms == {} and out.fold is None and not out.grasped.any()
    # Too fast for the joints: the whole fold in a third of the time, then a stop.
    hurried = [p[np.minimum(3 * np.arange(N_STEPS), N_STEPS - 1)] for p in (left, right)]
    out = task.evaluate(*hurried, 0)
    assert out.reward == FAILURE_REWARD
    assert "velocity" in out.failure and "above its limit" in out.failure


def test_evaluate_is_deterministic_for_a_seed(task, reference):
    left, right, first = reference
    again = task.evaluate(left, right, 0)
    assert again.reward == first.reward and again.terms == first.terms
    assert np.array_equal(again.fold.positions, first.fold.positions)
    assert np.array_equal(again.fold.depth, first.fold.depth, equal_nan=True)
    # A Generator seeded alike gives the same.
    assert task.evaluate(left, right, np.random.default_rng(0)).reward == first.reward


def test_validation_names_the_bad_argument(task):
    left, right = reference_fold_path(N_STEPS, CFG)
    with pytest.raises(ValueError, match="left"):
        task.evaluate(left[:-1], right, 0)
    with pytest.raises(ValueError, match="right"):
        task.evaluate(left, right + np.nan, 0)
    with pytest.raises(ValueError, match="rng"):
        task.evaluate(left, right, "seed")
    with pytest.raises(ValueError, match="arm"):
        task.plan("middle", left)
    with pytest.raises(ValueError, match="towel"):
        TowelTask(task.model, towel="big")

"""Trajectory IK: round trips, orientation holding, failures, joint limits, symmetry."""

import numpy as np
import pinocchio as pin
import pytest

from symlearn_ros.robot.ik import ArmIK, IKError
from symlearn_ros.robot.model import ARMS, JOINT_MIRROR_SIGNS, DualArmModel

MIRROR = np.diag([1.0, -1.0, 1.0])


@pytest.fixture(scope="module")
def model() -> DualArmModel:
    return DualArmModel()


def _angle(r_a: np.ndarray, r_b: np.ndarray) -> float:
    return float(np.linalg.norm(pin.log3(r_a @ r_b.T)))


def _random_joint_path(model: DualArmModel, arm: str, rng: np.random.Generator, n: int = 200) -> np.ndarray:
    """A smooth joint path around the home pose (inside the IK's soft joint range)."""
    t = np.linspace(0.0, 1.0, n)[:, None]
    amplitude = rng.uniform(0.1, 0.3, 7)
    phase = rng.uniform(0.0, 2.0 * np.pi, 7)
    return model.config(arm).home + amplitude * np.sin(2.0 * np.pi * t + phase)


def _line(start: np.ndarray, end, n: int = 100) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n)[:, None]
    return start + s * (np.asarray(end) - start)


@pytest.mark.parametrize("arm", ARMS)
def test_round_trip_of_a_random_reachable_path_with_its_orientations(model, arm):
    rng = np.random.default_rng(10 if arm == "left" else 11)
    for _ in range(3):
        q_true = _random_joint_path(model, arm, rng)
        positions, rotations = model.fk_path(arm, q_true)
        result = ArmIK(model, arm).solve(positions, model.config(arm).home, rotations)
        assert result.q.shape == (200, 7)
        achieved, achieved_rot = model.fk_path(arm, result.q)
        np.testing.assert_allclose(np.linalg.norm(achieved - positions, axis=1), result.position_error, atol=1e-12)
        assert result.position_error.max() < 1e-5  # far inside the 1 mm tolerance
        assert max(_angle(a, b) for a, b in zip(achieved_rot, rotations)) < 1e-3


@pytest.mark.parametrize("arm", ARMS)
def test_orientation_is_held_pointing_down_inside_the_exact_region(model, arm):
    home = model.config(arm).home
    p_home, r_home = model.fk(arm, home)
    sign = 1.0 if arm == "left" else -1.0
    for end in ([0.50, 0.16, -0.19], [0.75, 0.40, -0.17], [0.45, 0.05, 0.25], [0.70, 0.16, 0.20]):
        target = np.array(end) * [1.0, sign, 1.0]
        result = ArmIK(model, arm).solve(_line(p_home, target), home)  # default: hold the seed's rotation
        assert result.position_error.max() < 1e-5
        assert result.orientation_error.max() < 1e-4
        _, r_end = model.fk(arm, result.q[-1])
        assert _angle(r_end, r_home) < 1e-4


def test_towel_fold_end_beyond_the_pointing_down_region_keeps_position_and_tilts_a_little(model):
    """(0.86, ±0.16, -0.18) cannot be reached pointing straight down; position wins, the gripper tilts."""
    for arm, y in (("left", 0.16), ("right", -0.16)):
        home = model.config(arm).home
        s = np.linspace(0.0, 1.0, 300)
        s = 3 * s**2 - 2 * s**3
        path = np.stack([0.50 + 0.36 * s, np.full_like(s, y), -0.19 + 0.01 * s + 0.15 * np.sin(np.pi * s)], axis=1)
        result = ArmIK(model, arm).solve(np.vstack([_line(model.fk(arm, home)[0], path[0]), path]), home)
        assert result.position_error.max() < 1e-5
        assert np.degrees(result.orientation_error[-1]) < 15.0
        assert np.degrees(result.orientation_error[:150]).max() < 0.1  # exact over the near part of the fold


def test_unreachable_point_raises_naming_its_index_and_residual(model):
    home = model.config("left").home
    path = _line(model.fk("left", home)[0], [0.6, 0.3, 0.0], 10)
    path[6] = [3.0, 0.0, 0.0]
    with pytest.raises(IKError, match="point 6") as info:
        ArmIK(model, "left").solve(path, home)
    assert info.value.index == 6
    assert info.value.residual > 1.5
    np.testing.assert_array_equal(info.value.target, [3.0, 0.0, 0.0])
    assert isinstance(info.value, ValueError)


def test_joint_limits_are_never_exceeded(model):
    rng = np.random.default_rng(12)
    for arm in ARMS:
        ik = ArmIK(model, arm)
        c = model.config(arm)
        home = c.home
        p_home, r_home = model.fk(arm, home)
        # Targets all over (and beyond) the reach, and a yaw ramp over 2 turns that drives w2 into its limits.
        yaw = np.linspace(0.0, 4.0 * np.pi, 100)
        spin = np.array([pin.exp3(np.array([0.0, 0.0, a])) @ r_home for a in yaw])
        runs = [(np.tile(p_home, (100, 1)), spin)]
        runs += [(_line(p_home, rng.uniform([0.2, -0.8, -0.4], [1.2, 0.8, 0.8])), None) for _ in range(30)]
        for positions, rotation in runs:
            try:
                q = ik.solve(positions, home, rotation).q
            except IKError:
                continue
            assert np.all(q >= c.position_lower) and np.all(q <= c.position_upper)
            assert np.all(q >= ik.lower) and np.all(q <= ik.upper)
        # The yaw ramp is position-feasible: position holds while the wrist sits on its limit.
        result = ik.solve(runs[0][0], home, spin)
        assert result.position_error.max() < 1e-5
        assert np.isclose(np.abs(result.q[:, 6]).max(), ik.upper[6])


def test_right_arm_solution_is_the_mirror_of_the_left_one(model):
    home_l = model.config("left").home
    p_home = model.fk("left", home_l)[0]
    path = _line(p_home, [0.55, 0.12, -0.15], 80)
    rotation = model.fk("left", home_l)[1]
    left = ArmIK(model, "left").solve(path, home_l, rotation)
    right = ArmIK(model, "right").solve(path @ MIRROR, model.config("right").home, MIRROR @ rotation @ MIRROR)
    np.testing.assert_allclose(right.q, JOINT_MIRROR_SIGNS * left.q, atol=1e-8)


def test_solve_is_deterministic(model):
    home = model.config("right").home
    path = _line(model.fk("right", home)[0], [0.8, -0.3, 0.1], 50)
    a = ArmIK(model, "right").solve(path, home)
    b = ArmIK(model, "right").solve(path, home)
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.iterations, b.iterations)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"positions": [[np.nan, 0.0, 0.0]]}, "positions"),
        ({"positions": np.zeros((4, 2))}, "positions"),
        ({"positions": np.zeros((0, 3))}, "positions"),
        ({"q_seed": np.zeros(6)}, "q_seed"),
        ({"q_seed": [0, 0, 0, np.inf, 0, 0, 0]}, "q_seed"),
        ({"rotation": 2.0 * np.eye(3)}, "rotation"),
        ({"rotation": np.diag([1.0, 1.0, -1.0])}, "rotation"),
        ({"rotation": np.tile(np.eye(3), (3, 1, 1))}, "rotation"),
    ],
)
def test_bad_solve_arguments_raise_value_error_naming_them(model, kwargs, name):
    args = {"positions": np.array([[0.6, 0.2, 0.0], [0.6, 0.2, 0.01]]), "q_seed": model.config("left").home}
    args.update(kwargs)
    with pytest.raises(ValueError, match=name):
        ArmIK(model, "left").solve(**args)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"arm": "both"}, "arm"),
        ({"tolerance": 0.0}, "tolerance"),
        ({"max_iterations": 0}, "max_iterations"),
        ({"iterations_per_point": 100}, "iterations_per_point"),
        ({"damping": np.nan}, "damping"),
        ({"limit_margin": -0.1}, "limit_margin"),
    ],
)
def test_bad_constructor_arguments_raise_value_error_naming_them(model, kwargs, name):
    args = {"arm": "left"}
    args.update(kwargs)
    arm = args.pop("arm")
    with pytest.raises(ValueError, match=name):
        ArmIK(model, arm, **args)

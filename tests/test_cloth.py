"""Towel cloth model: conservation, table contact, determinism, grip slip, folding."""

from dataclasses import replace

import numpy as np
import pytest
from scipy.ndimage import binary_dilation

from sim_bridge.cloth import LEFT, RIGHT, Table, Towel, TowelConfig, grid_triangles
from sim_bridge.towel_scene import TowelScene, reference_fold_path

CFG = TowelConfig()
DT = 0.01


def corners(towel: Towel) -> np.ndarray:
    """Current positions of the left and right grasp corners, shape (2, 3)."""
    return towel.positions[towel.corner_indices]


def lift(towel: Towel, height: float, steps: int = 100) -> np.ndarray:
    """Raise both held corners straight up by ``height`` over ``steps``; return their final targets."""
    start = corners(towel)
    for k in range(1, steps + 1):
        target = start + [0.0, 0.0, height * k / steps]
        towel.step(DT, target[LEFT], target[RIGHT])
    return target


@pytest.fixture(scope="module")
def reference_fold():
    scene = TowelScene(np.random.default_rng(0))
    left, right = reference_fold_path(200, scene.towel.config)
    return scene.run_fold(left, right, duration=4.0, settle_time=1.0)


def test_initial_state_is_the_flat_towel_with_both_corners_held():
    towel = Towel(CFG, np.random.default_rng(0))
    p = towel.positions
    assert p.shape == (CFG.n_x * CFG.n_y, 3)
    assert np.allclose(p[:, 2], CFG.table.height + CFG.thickness / 2)
    near, half = CFG.near_edge_x, 0.5 * CFG.size_y
    assert np.allclose([p[:, 0].min(), p[:, 0].max()], [near, near + CFG.size_x])
    assert np.allclose([p[:, 1].min(), p[:, 1].max()], [CFG.center_y - half, CFG.center_y + half])
    assert np.allclose(corners(towel), [[near, CFG.center_y + half, p[0, 2]], [near, CFG.center_y - half, p[0, 2]]])
    assert towel.grasped.tolist() == [True, True]


def test_particle_count_is_conserved_and_state_stays_finite(reference_fold):
    assert reference_fold.positions.shape == (CFG.n_x * CFG.n_y, 3)
    assert np.all(np.isfinite(reference_fold.positions))


def test_nothing_goes_below_the_table_even_when_the_grippers_push_down():
    towel = Towel(CFG, np.random.default_rng(0))
    floor = CFG.table.height + CFG.thickness / 2
    lowest = np.inf
    target = lift(towel, 0.15)
    # Swing down hard into the table top, past it, and drop the towel from the air.
    for k in range(1, 80):
        down = target - [0.0, 0.0, 0.5 * k / 80]
        towel.step(DT, down[LEFT], down[RIGHT])
        lowest = min(lowest, towel.positions[:, 2].min())
    towel.step(DT, None, None)
    for _ in range(100):
        towel.step(DT, None, None)
        lowest = min(lowest, towel.positions[:, 2].min())
    assert lowest >= floor - 1e-12
    assert lowest >= CFG.table.height


def test_same_seed_same_inputs_give_identical_runs():
    left, right = reference_fold_path(150, CFG)

    def run(seed: int) -> tuple[np.ndarray, np.ndarray]:
        towel = Towel(CFG, np.random.default_rng(seed))
        for k in range(1, 150):
            towel.step(DT, left[k], right[k])
        return towel.positions, towel.hold_limits

    p1, h1 = run(7)
    p2, h2 = run(7)
    assert np.array_equal(p1, p2) and np.array_equal(h1, h2)
    assert not np.array_equal(run(8)[1], h1)  # the seed sets the grips' strength


def test_reset_restores_the_flat_towel():
    towel = Towel(CFG, np.random.default_rng(0))
    lift(towel, 0.1, steps=20)
    towel.step(DT, None, None)
    towel.reset()
    assert np.array_equal(towel.positions, towel.rest_positions)
    assert towel.grasped.all()


def test_pulling_the_corners_apart_releases_the_weaker_grip_and_its_corner_falls():
    towel = Towel(CFG, np.random.default_rng(3))
    target = lift(towel, 0.12)
    weaker = int(np.argmin(towel.hold_limits))
    stronger = 1 - weaker
    # Spread the grippers symmetrically along y until 20 % past the edge length.
    for k in range(1, 101):
        spread = target.copy()
        spread[LEFT, 1] += 0.1 * CFG.size_y * k / 100
        spread[RIGHT, 1] -= 0.1 * CFG.size_y * k / 100
        towel.step(DT, spread[LEFT], spread[RIGHT])
        if not towel.grasped.all():
            break
    assert towel.grasped[weaker] == False  # noqa: E712 (numpy bool)
    assert towel.grasped[stronger] == True  # noqa: E712
    # It slipped on passing its hold limit, not earlier.
    gap = np.linalg.norm(spread[LEFT] - spread[RIGHT])
    assert towel.hold_limits[weaker] < gap / CFG.size_y - 1 < towel.hold_limits[weaker] + 0.005
    # The released corner falls to the table; the other stays in the gripper.
    for _ in range(150):
        towel.step(DT, spread[LEFT], spread[RIGHT])  # a released grip does not catch it again
    c = corners(towel)
    assert c[weaker, 2] < CFG.table.height + 0.03
    assert np.allclose(c[stronger], spread[stronger])
    assert towel.grasped[weaker] == False  # noqa: E712


def test_bringing_the_grippers_together_never_releases():
    towel = Towel(CFG, np.random.default_rng(0))
    target = lift(towel, 0.12)
    for k in range(1, 101):
        close = target.copy()
        close[LEFT, 1] -= 0.375 * CFG.size_y * k / 100
        close[RIGHT, 1] += 0.375 * CFG.size_y * k / 100
        towel.step(DT, close[LEFT], close[RIGHT])
    assert towel.grasped.all()
    assert towel.grip_strain < 0


def test_opening_a_gripper_drops_that_corner():
    towel = Towel(CFG, np.random.default_rng(0))
    target = lift(towel, 0.12)
    for _ in range(100):
        towel.step(DT, target[LEFT], None)
    assert towel.grasped.tolist() == [True, False]
    assert corners(towel)[RIGHT, 2] < CFG.table.height + 0.03
    assert np.allclose(corners(towel)[LEFT], target[LEFT])


def test_reference_fold_ends_as_a_flat_rectangle_of_the_reference_size(reference_fold):
    p = reference_fold.positions
    assert reference_fold.grasped.all()
    extent_x = p[:, 0].max() - p[:, 0].min()
    extent_y = p[:, 1].max() - p[:, 1].min()
    assert extent_x == pytest.approx(CFG.size_x / 2, rel=0.10)
    assert extent_y == pytest.approx(CFG.size_y, rel=0.10)
    # Flat: two layers and a rounded crease, nothing standing up.
    assert p[:, 2].max() - CFG.table.height < 0.03
    # Rectangular footprint: the top view covers its bounding box almost fully.
    cell = 0.005
    ij = np.floor((p[:, :2] - p[:, :2].min(axis=0)) / cell).astype(int)
    covered = np.zeros(ij.max(axis=0) + 1, dtype=bool)
    covered[ij[:, 0], ij[:, 1]] = True
    # Particles are 15 mm apart: dilate them to the grid spacing before measuring coverage.
    covered = binary_dilation(covered, iterations=2)
    assert covered.mean() > 0.9
    # Folded, not slid: the near half lies on top of the far half.
    grid = p.reshape(CFG.n_x, CFG.n_y, 3)
    assert grid[:10, :, 2].mean() > grid[-10:, :, 2].mean() + 0.004


def test_grid_triangles_cover_every_cell_with_positive_orientation():
    tri = grid_triangles(4, 3)
    assert tri.shape == (2 * 3 * 2, 3)
    xy = np.stack(np.meshgrid(np.arange(4.0), np.arange(3.0), indexing="ij"), axis=-1).reshape(-1, 2)
    e1, e2 = xy[tri[:, 1]] - xy[tri[:, 0]], xy[tri[:, 2]] - xy[tri[:, 0]]
    area = 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    assert np.all(area > 0) and area.sum() == pytest.approx(3 * 2)


@pytest.mark.parametrize(
    ("change", "name"),
    [({"n_x": 2}, "n_x"), ({"mass": 0.0}, "mass"), ({"contact_distance": 0.005}, "contact_distance"),
     ({"grip_spread": 1.0}, "grip_spread"), ({"color": (0, 0, 300)}, "color"), ({"table": "oak"}, "table")],
)
def test_config_validation_names_the_bad_argument(change, name):
    with pytest.raises(ValueError, match=name):
        replace(CFG, **change)


def test_table_validation():
    with pytest.raises(ValueError, match="x_range"):
        Table(x_range=(1.0, 0.5))


def test_step_validation_names_the_bad_argument():
    towel = Towel(CFG, np.random.default_rng(0))
    with pytest.raises(ValueError, match="grip_left"):
        towel.step(DT, [0.5, 0.16], None)
    with pytest.raises(ValueError, match="grip_right"):
        towel.step(DT, None, [0.5, np.nan, 0.0])
    with pytest.raises(ValueError, match="dt"):
        towel.step(0.0, None, None)
    with pytest.raises(ValueError, match="rng"):
        Towel(CFG, 0)

"""The towel-folding scene: towel + table + roof camera, and scripted folds.

Folding in half (the paper's Section V-B): both grippers hold the near
corners, lift the near edge, carry it over and lay it onto the far edge,
leaving a flat two-layer rectangle of half the towel's length
(``size_x / 2`` by ``size_y``, the reward's reference ``B_r`` by ``A_r``).
The motion is mirror-symmetric about the towel's centre plane
``y = center_y``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from sim_bridge.camera import VirtualKinect
from sim_bridge.cloth import Table, Towel, TowelConfig
from symlearn_ros.validation import finite_array, positive_float, positive_int, rng_or_error


def reference_fold_path(
    n_steps: int,
    config: TowelConfig | None = None,
    *,
    lift_height: float = 0.14,
    lay_offset: float = -0.02,
    lay_height: float = 0.012,
) -> tuple[np.ndarray, np.ndarray]:
    """Gripper paths of a good fold: lift, carry over, lay down.

    Each corner moves on a half ellipse in its x-z plane from its grasp point
    to the far edge (shifted by ``lay_offset``), with semi-axes half the
    distance along x and ``lift_height`` up, under a minimum-jerk time law
    (zero velocity and acceleration at both ends). The two paths are mirror
    images about ``y = config.center_y``.

    Parameters
    ----------
    n_steps : int
        Samples per path (>= 2), uniform in time, first at the grasp.
    config : TowelConfig, optional
        The towel (default ``TowelConfig()``).
    lift_height : float
        Height of the ellipse above the start [m]. Below half the towel
        length the lifted half hangs slack and its crease stays put.
    lay_offset : float
        Lay-down point relative to the far edge along x [m]; slightly
        negative, since the crease takes up a little length (tuned so that the
        edges meet).
    lay_height : float
        Final gripper height above the resting particles [m] (about one layer).

    Returns
    -------
    left, right : numpy.ndarray, shape (n_steps, 3)
        Paths of the left (y > 0) and right gripper [m], base frame.
    """
    n = positive_int(n_steps, "n_steps", minimum=2)
    cfg = TowelConfig() if config is None else config
    lift = positive_float(lift_height, "lift_height")
    offset = float(finite_array(lay_offset, "lay_offset", ndim=0))
    lay = positive_float(lay_height, "lay_height", allow_zero=True)
    s = np.linspace(0.0, 1.0, n)
    sigma = s**3 * (10.0 - 15.0 * s + 6.0 * s**2)
    x0 = cfg.near_edge_x
    x1 = cfg.near_edge_x + cfg.size_x + offset
    theta = math.pi * sigma
    x = 0.5 * (x0 + x1) - 0.5 * (x1 - x0) * np.cos(theta)
    z = cfg.rest_height + lift * np.sin(theta) + lay * sigma
    left = np.stack([x, np.full(n, cfg.center_y + 0.5 * cfg.size_y), z], axis=-1)
    right = left.copy()
    right[:, 1] = cfg.center_y - 0.5 * cfg.size_y
    return left, right


@dataclass
class FoldResult:
    """Outcome of an open-loop fold.

    Attributes
    ----------
    positions : numpy.ndarray, shape (N, 3)
        Towel particles after the grippers opened and the towel settled [m].
    grasped : numpy.ndarray, shape (2,), bool
        Whether the left and right corners were still held at the end of the
        motion (False: the grip slipped because the arms pulled too far apart).
    rgb : numpy.ndarray, shape (H, W, 3), uint8
        Final colour image.
    depth : numpy.ndarray, shape (H, W), float32
        Final depth image [m], NaN where invalid.
    snapshots : dict of float to (rgb, depth)
        Images at the requested times [s] from the start of the motion.
    """

    positions: np.ndarray
    grasped: np.ndarray
    rgb: np.ndarray
    depth: np.ndarray
    snapshots: dict[float, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)


class TowelScene:
    """Towel, table and roof camera, stepped at a fixed control rate.

    Parameters
    ----------
    rng : numpy.random.Generator
        Seeds the towel (grip strengths); camera noise uses the camera's own.
    config : TowelConfig, optional
        The towel and its table (default ``TowelConfig()``).
    camera : VirtualKinect, optional
        Default: a noiseless 640x480 Kinect looking down at the towel.
    control_dt : float
        Duration of one :meth:`step` [s] (the cloth substeps inside).

    Attributes
    ----------
    towel : Towel
    table : Table
    camera : VirtualKinect
    control_dt : float
    """

    def __init__(self, rng: np.random.Generator, config: TowelConfig | None = None,
                 camera: VirtualKinect | None = None, control_dt: float = 0.01) -> None:
        cfg = TowelConfig() if config is None else config
        self.towel = Towel(cfg, rng_or_error(rng))
        self.table: Table = cfg.table
        self.camera = VirtualKinect() if camera is None else camera
        self.control_dt = positive_float(control_dt, "control_dt")

    def reset(self) -> None:
        """Lay the towel flat again with both corners held."""
        self.towel.reset()

    def step(self, grip_left: object, grip_right: object) -> None:
        """Advance by one control period; see :meth:`Towel.step` for the grips."""
        self.towel.step(self.control_dt, grip_left, grip_right)

    def render(self) -> tuple[np.ndarray, np.ndarray]:
        """Colour (H, W, 3) uint8 and depth (H, W) float32 [m] images of the scene."""
        return self.camera.render(self.towel, self.table)

    def run_fold(self, left_path: object, right_path: object, duration: float = 4.0,
                 settle_time: float = 1.0, snapshot_times: Sequence[float] = ()) -> FoldResult:
        """Run a fold open-loop from the flat towel and return the outcome.

        The scene is reset; the grippers follow the paths (linearly
        interpolated in time, sampled uniformly over ``duration``), then both
        open and the towel settles for ``settle_time`` before the final images.

        Parameters
        ----------
        left_path, right_path : array_like, shape (n, 3)
            Gripper positions [m], base frame, ``n >= 2``, uniform in time from
            0 to ``duration``.
        duration : float
            Duration of the motion [s].
        settle_time : float
            Time after opening the grippers [s] (>= 0).
        snapshot_times : sequence of float
            Times [s] from the start (within ``duration + settle_time``) at
            which to also render the scene, at the nearest control step.

        Returns
        -------
        FoldResult
        """
        left = finite_array(left_path, "left_path", shape=(None, 3), min_len=2)
        right = finite_array(right_path, "right_path", shape=(left.shape[0], 3))
        duration = positive_float(duration, "duration")
        settle_time = positive_float(settle_time, "settle_time", allow_zero=True)
        n_move = max(1, round(duration / self.control_dt))
        n_total = n_move + round(settle_time / self.control_dt)
        shots = {}
        for t in snapshot_times:
            t = positive_float(t, "snapshot_times", allow_zero=True)
            if t > n_total * self.control_dt + 1e-9:
                raise ValueError(f"snapshot_times must lie within duration + settle_time, got {t!r}")
            shots.setdefault(round(t / self.control_dt), []).append(t)
        phase = np.linspace(0.0, 1.0, left.shape[0])
        self.reset()
        snapshots: dict[float, tuple[np.ndarray, np.ndarray]] = {}
        grasped = self.towel.grasped
        for k in range(n_total + 1):
            if 0 < k <= n_move:
                s = k / n_move
                self.step([np.interp(s, phase, left[:, a]) for a in range(3)],
                          [np.interp(s, phase, right[:, a]) for a in range(3)])
                grasped = self.towel.grasped
            elif k > n_move:
                self.step(None, None)
            for t in shots.get(k, ()):
                snapshots[t] = self.render()
        rgb, depth = self.render()
        return FoldResult(self.towel.positions, grasped, rgb, depth, snapshots)

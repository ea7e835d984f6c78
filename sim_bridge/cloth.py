"""A towel on a table: a particle grid simulated with XPBD, fully vectorized.

The towel is a regular ``n_x`` by ``n_y`` grid of equal-mass particles in the
robot base frame (x forward, y left, z up, metres). Grid index ``i`` runs along
x from the near edge (the edge the grippers hold), ``j`` along y from the right
side (y < 0) to the left side (y > 0). The two grasped corners are ``(0, n_y-1)``
(left gripper) and ``(0, 0)`` (right gripper).

Time integration is XPBD with "small steps" (Macklin et al. 2019): every call
of :meth:`Towel.step` is split into substeps of at most
:attr:`TowelConfig.substep` seconds, each with one constraint iteration.
Per substep, in this order:

1. gravity and velocity damping, position prediction;
2. grasped corners follow their gripper (linearly interpolated over the step);
3. distance constraints, Gauss-Seidel over independent sets of constraints
   (graph colouring by grid parity, so each set is one vectorized update):
   stretch (structural edges along x and y); then shear (both cell
   diagonals) and bending (distance constraints between particles two apart
   along x and along y), each set as a Jacobi update with relaxation 1/2, as
   its constraints overlap;
4. long range attachments (Kim et al. 2012) to each grasped corner: a particle
   may not be farther from a held corner than their distance in the flat
   towel, which makes the hanging towel inextensible at the cost of a few
   array operations;
5. self-contact: particles that are not structural neighbours keep a minimum
   distance :attr:`TowelConfig.contact_distance` (about one layer, so a
   folded towel lies as two layers), with Coulomb friction between touching
   layers (Jacobi, averaged per particle), over a Verlet list of candidate
   pairs from a :class:`scipy.spatial.cKDTree`, rebuilt only when some
   particle has moved more than half the list's skin;
6. table contact (particle centres stay ``thickness / 2`` above the table top)
   with Coulomb friction (Müller et al. 2007 position-based friction).

A grasp is lost when the grippers pull the corners further apart than the
cloth allows: after each step, if both corners are held and their distance
exceeds the length of the edge joining them by more than a gripper's hold
limit (a strain), that corner is released and falls. (The polyline length of
the edge itself is no good measure: when the grippers come closer, the slack
edge bunches up and the self-contact stretches it locally.) The two hold limits
are drawn at every reset from the towel's random generator around
:attr:`TowelConfig.release_strain` (grip strength varies from trial to trial),
so the weaker grip slips first and runs are deterministic for a seed. A
release is final until :meth:`Towel.reset`.

The table is treated as an infinite plane for contact: the folding motions
never bring the towel near the table's edges (the table's extent matters for
the camera only).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from symlearn_ros.validation import finite_array, positive_float, positive_int, rng_or_error

#: Index of the left gripper (y > 0) in :attr:`Towel.grasped` and the grip arguments.
LEFT = 0
#: Index of the right gripper (y < 0).
RIGHT = 1


@dataclass(frozen=True)
class Table:
    """The table: a horizontal rectangle, top surface at ``z = height``.

    Parameters
    ----------
    height : float
        z of the top surface in the base frame [m].
    x_range, y_range : tuple of float
        Extent of the top surface along x and y [m] (min, max).
    color : tuple of int
        RGB colour of the top surface (light wood), 0..255.
    """

    height: float = -0.20
    x_range: tuple[float, float] = (0.35, 1.15)
    y_range: tuple[float, float] = (-0.60, 0.60)
    color: tuple[int, int, int] = (205, 175, 135)

    def __post_init__(self) -> None:
        finite_array(self.height, "height", ndim=0)
        for name in ("x_range", "y_range"):
            lo, hi = finite_array(getattr(self, name), name, shape=(2,))
            if not lo < hi:
                raise ValueError(f"{name} must be (min, max) with min < max, got {getattr(self, name)}")
        check_color(self.color, "color")


def check_color(color: object, name: str) -> None:
    """Raise ValueError (naming ``name``) unless ``color`` is an RGB triple of integers in 0..255."""
    rgb = finite_array(color, name, shape=(3,))
    if np.any(rgb < 0) or np.any(rgb > 255) or np.any(rgb != np.round(rgb)):
        raise ValueError(f"{name} must be three integers in 0..255, got {color!r}")


@dataclass(frozen=True)
class TowelConfig:
    """Geometry and material of the towel (defaults: the folding scene).

    Placement. The default towel (0.32 x 0.30 m, near edge at x = 0.40 m,
    centred on y = 0) keeps the whole fold where Baxter can point the
    grippers straight down without straining its shoulders: the grasped
    corners start at (0.40, ±0.15) and are laid onto the far edge at
    x ≈ 0.70 m. Measured gravity torque at s1 with the gripper pointing down
    at z = -0.19 m: 31 N·m at x = 0.40, 34.5 at 0.50, 43.5 at 0.70, 46.8 at
    0.76, 48.5 at 0.80 (limit 50 N·m); beyond x ≈ 0.80 the gripper cannot
    point down at all. The folded towel is 0.16 x 0.30 m.

    Parameters
    ----------
    size_x, size_y : float
        Side lengths along x and y [m].
    n_x, n_y : int
        Particles along x and y (>= 3 each).
    near_edge_x : float
        x of the near (grasped) edge [m].
    center_y : float
        y of the towel's centre line [m].
    mass : float
        Total mass [kg].
    thickness : float
        Cloth thickness [m]; particle centres rest ``thickness / 2`` above the
        table.
    contact_distance : float
        Minimum distance between any two particles that are not structural
        neighbours [m] (self-contact). It must exceed half the grid cell
        diagonal so that a layer cannot fall through another (checked).
    stretch_compliance, shear_compliance, bend_compliance : float
        XPBD compliances [m/N] of the structural, diagonal and skip-one
        distance constraints (0 is rigid).
    damping : float
        Linear velocity damping rate [1/s].
    friction_static, friction_kinetic : float
        Coulomb friction coefficients of towel on table.
    friction_cloth : float
        Coulomb friction coefficient of towel on towel (self-contact).
    substep : float
        Longest substep [s]; each :meth:`Towel.step` uses
        ``ceil(dt / substep)`` equal substeps.
    release_strain : float
        Strain of the held edge at which a grip slips (0.08: the grippers are
        8 % further apart than the edge between the corners is long).
    grip_spread : float
        Relative spread of the two grips' hold limits: each is
        ``release_strain * U(1 - grip_spread, 1 + grip_spread)``.
    gravity : float
        Gravitational acceleration along -z [m/s²].
    color : tuple of int
        RGB colour of the towel (saturated blue, both sides), 0..255.
    table : Table
        The supporting table.
    """

    size_x: float = 0.32
    size_y: float = 0.30
    n_x: int = 25
    n_y: int = 23
    near_edge_x: float = 0.40
    center_y: float = 0.0
    mass: float = 0.15
    thickness: float = 0.004
    contact_distance: float = 0.012
    stretch_compliance: float = 1e-8
    shear_compliance: float = 1e-5
    bend_compliance: float = 10.0
    damping: float = 1.0
    friction_static: float = 0.8
    friction_kinetic: float = 0.6
    friction_cloth: float = 0.6
    substep: float = 1.0 / 400.0
    release_strain: float = 0.08
    grip_spread: float = 0.2
    gravity: float = 9.81
    color: tuple[int, int, int] = (40, 90, 210)
    table: Table = field(default_factory=Table)

    def __post_init__(self) -> None:
        for name in ("size_x", "size_y", "mass", "thickness", "contact_distance", "substep", "release_strain"):
            positive_float(getattr(self, name), name)
        for name in ("n_x", "n_y"):
            positive_int(getattr(self, name), name, minimum=3)
        for name in ("stretch_compliance", "shear_compliance", "bend_compliance", "damping",
                     "friction_static", "friction_kinetic", "friction_cloth", "gravity"):
            positive_float(getattr(self, name), name, allow_zero=True)
        check_color(self.color, "color")
        if not isinstance(self.table, Table):
            raise ValueError(f"table must be a Table, got {type(self.table).__name__}")
        finite_array(self.near_edge_x, "near_edge_x", ndim=0)
        finite_array(self.center_y, "center_y", ndim=0)
        if not 0.0 <= self.grip_spread < 1.0:
            raise ValueError(f"grip_spread must be in [0, 1), got {self.grip_spread!r}")
        if self.friction_kinetic > self.friction_static:
            raise ValueError("friction_kinetic must not exceed friction_static")
        half_diagonal = 0.5 * math.hypot(self.spacing[0], self.spacing[1])
        if not half_diagonal < self.contact_distance < min(self.spacing):
            raise ValueError(
                f"contact_distance must lie between half the cell diagonal ({half_diagonal:.4f} m) "
                f"and the grid spacing ({min(self.spacing):.4f} m), got {self.contact_distance!r}")

    @property
    def spacing(self) -> tuple[float, float]:
        """Rest distance between grid neighbours along x and y [m]."""
        return self.size_x / (self.n_x - 1), self.size_y / (self.n_y - 1)

    @property
    def rest_height(self) -> float:
        """z of the particle centres of a towel lying flat on the table [m]."""
        return self.table.height + 0.5 * self.thickness

    @property
    def center(self) -> np.ndarray:
        """Centre of the flat towel's footprint on the table top, shape (3,) [m]."""
        return np.array([self.near_edge_x + 0.5 * self.size_x, self.center_y, self.table.height])


@dataclass(frozen=True)
class _Family:
    """A set of distance constraints between two grid slices, solved at once.

    ``relaxation`` is 1 when no particle is in two constraints of the set
    (an exact Gauss-Seidel block) and 1/2 for the overlapping Jacobi sets.
    """

    a: tuple[slice, slice, slice]
    b: tuple[slice, slice, slice]
    rest: float
    compliance: float
    relaxation: float


def _constraint_families(config: TowelConfig) -> list[_Family]:
    """The towel's distance constraints as slices of the (3, n_x, n_y) grid."""
    dx, dy = config.spacing
    diag = math.hypot(dx, dy)
    nx, ny = config.n_x, config.n_y
    xyz, full = slice(None), slice(None)
    families = []
    # Stretch: structural edges coloured by parity, Gauss-Seidel.
    for c in (0, 1):
        families.append(_Family((xyz, slice(c, nx - 1, 2), full), (xyz, slice(c + 1, nx, 2), full),
                                dx, config.stretch_compliance, 1.0))
        families.append(_Family((xyz, full, slice(c, ny - 1, 2)), (xyz, full, slice(c + 1, ny, 2)),
                                dy, config.stretch_compliance, 1.0))
    # Shear (both cell diagonals) and bending (skip-one along x and y): every
    # interior particle is in two constraints of a set, Jacobi with relaxation 1/2.
    families.append(_Family((xyz, slice(0, nx - 1), slice(0, ny - 1)), (xyz, slice(1, nx), slice(1, ny)),
                            diag, config.shear_compliance, 0.5))
    families.append(_Family((xyz, slice(0, nx - 1), slice(1, ny)), (xyz, slice(1, nx), slice(0, ny - 1)),
                            diag, config.shear_compliance, 0.5))
    families.append(_Family((xyz, slice(0, nx - 2), full), (xyz, slice(2, nx), full),
                            2 * dx, config.bend_compliance, 0.5))
    families.append(_Family((xyz, full, slice(0, ny - 2)), (xyz, full, slice(2, ny)),
                            2 * dy, config.bend_compliance, 0.5))
    return families


def grid_triangles(n_x: int, n_y: int) -> np.ndarray:
    """Triangles of a particle grid, two per cell, consistently oriented.

    Parameters
    ----------
    n_x, n_y : int
        Grid size; particle ``(i, j)`` has flat index ``i * n_y + j``.

    Returns
    -------
    numpy.ndarray, shape (2 * (n_x - 1) * (n_y - 1), 3), int
        Vertex indices; counter-clockwise seen from +z for the flat grid.
    """
    n_x = positive_int(n_x, "n_x", minimum=2)
    n_y = positive_int(n_y, "n_y", minimum=2)
    idx = np.arange(n_x * n_y).reshape(n_x, n_y)
    v00, v10, v01, v11 = idx[:-1, :-1], idx[1:, :-1], idx[:-1, 1:], idx[1:, 1:]
    first = np.stack([v00, v10, v11], axis=-1).reshape(-1, 3)
    second = np.stack([v00, v11, v01], axis=-1).reshape(-1, 3)
    return np.concatenate([first, second])


class Towel:
    """A towel lying on a table, held at its two near corners.

    Parameters
    ----------
    config : TowelConfig
        Geometry and material.
    rng : numpy.random.Generator
        Draws the two grips' hold limits at construction and at every
        :meth:`reset` (the only randomness; identical seeds and inputs give
        identical runs).

    Attributes
    ----------
    config : TowelConfig
    triangles : numpy.ndarray, shape (T, 3), int
        Mesh triangles over the flat particle indices.
    corner_indices : numpy.ndarray, shape (2,), int
        Flat indices of the left and right grasped corners.
    """

    def __init__(self, config: TowelConfig, rng: np.random.Generator) -> None:
        if not isinstance(config, TowelConfig):
            raise ValueError(f"config must be a TowelConfig, got {type(config).__name__}")
        self.config = config
        self._rng = rng_or_error(rng)
        nx, ny = config.n_x, config.n_y
        dx, dy = config.spacing
        gx, gy = np.meshgrid(np.arange(nx) * dx + config.near_edge_x,
                             np.arange(ny) * dy + config.center_y - 0.5 * config.size_y, indexing="ij")
        # Positions are stored component-major, shape (3, n_x, n_y): the
        # constraint updates then work on contiguous planes (about 30 % faster).
        self._rest = np.stack([gx, gy, np.full_like(gx, config.rest_height)])
        self.triangles = grid_triangles(nx, ny)
        self._corners = ((0, ny - 1), (0, 0))
        self.corner_indices = np.array([i * ny + j for i, j in self._corners])
        self._families = _constraint_families(config)
        self._w_free = nx * ny / config.mass
        # Flat-towel distances to each corner: the long range attachment limits.
        self._tether = [np.linalg.norm(self._rest - self._rest[:, i, j, None, None], axis=0)
                        for i, j in self._corners]
        self._skin = 0.5 * config.contact_distance
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Lay the towel flat at rest, both corners held, draw new grip hold limits."""
        cfg = self.config
        self._p = self._rest.copy()
        self._v = np.zeros_like(self._p)
        self._grasped = np.array([True, True])
        self._grip = [self._p[:, i, j].copy() for i, j in self._corners]
        self._hold_limit = cfg.release_strain * self._rng.uniform(1 - cfg.grip_spread, 1 + cfg.grip_spread, size=2)
        self._update_weights()
        self._build_pairs()

    @property
    def positions(self) -> np.ndarray:
        """Particle positions, shape (N, 3) [m], flat index ``i * n_y + j`` (a copy)."""
        return self._p.reshape(3, -1).T.copy()

    @property
    def velocities(self) -> np.ndarray:
        """Particle velocities, shape (N, 3) [m/s] (a copy)."""
        return self._v.reshape(3, -1).T.copy()

    @property
    def rest_positions(self) -> np.ndarray:
        """Positions of the flat towel at rest, shape (N, 3) [m]."""
        return self._rest.reshape(3, -1).T.copy()

    @property
    def grasped(self) -> np.ndarray:
        """Whether the left and right corners are held, shape (2,) bool (a copy)."""
        return self._grasped.copy()

    @property
    def hold_limits(self) -> np.ndarray:
        """:attr:`grip_strain` at which the left and right grips slip, shape (2,)."""
        return self._hold_limit.copy()

    @property
    def grip_strain(self) -> float:
        """Distance between the two grasp corners over its rest value, minus one.

        The corners are joined by the near edge, so the cloth cannot let them
        part further than its length: a positive value is the strain that the
        grippers force on the held edge.
        """
        (i0, j0), (i1, j1) = self._corners
        gap = self._p[:, i0, j0] - self._p[:, i1, j1]
        return float(np.sqrt(gap @ gap)) / self.config.size_y - 1.0

    # ------------------------------------------------------------------- step
    def step(self, dt: float, grip_left: object, grip_right: object) -> None:
        """Advance the towel by ``dt`` with the grippers moving to new positions.

        Parameters
        ----------
        dt : float
            Duration of the step [s] (> 0).
        grip_left, grip_right : array_like, shape (3,), or None
            Gripper positions at the end of the step [m], base frame. A held
            corner moves linearly from the previous gripper position to this
            one over the step (clamped to stay on or above the table). ``None``
            opens that gripper: the corner is released. A released corner stays
            released (also after a slip) until :meth:`reset`.
        """
        dt = positive_float(dt, "dt")
        targets = [None if g is None else finite_array(g, name, shape=(3,))
                   for g, name in ((grip_left, "grip_left"), (grip_right, "grip_right"))]
        opened = [k for k in (LEFT, RIGHT) if self._grasped[k] and targets[k] is None]
        if opened:
            self._grasped[opened] = False
            self._update_weights()
        cfg = self.config
        n_sub = max(1, math.ceil(dt / cfg.substep - 1e-9))
        h = dt / n_sub
        held = [k for k in (LEFT, RIGHT) if self._grasped[k]]
        starts = {k: self._grip[k] for k in held}
        pairs = self._solver_coeffs(h)
        decay = math.exp(-cfg.damping * h)
        for s in range(1, n_sub + 1):
            self._v[2] -= cfg.gravity * h
            self._v *= decay
            prev = self._p.copy()
            self._p += self._v * h
            frac = s / n_sub
            for k in held:
                target = (1.0 - frac) * starts[k] + frac * targets[k]
                target[2] = max(target[2], cfg.rest_height)
                self._p[(slice(None),) + self._corners[k]] = target
            # Alternating the sweep direction (also of the two tethers below)
            # keeps the Gauss-Seidel order from biasing the towel to one side.
            for fam, (ka, kb) in (pairs if s % 2 else pairs[::-1]):
                self._project_family(fam, ka, kb)
            for k in (held if s % 2 else held[::-1]):
                self._project_tether(k)
            self._project_self_contact(prev)
            self._project_table(prev)
            np.subtract(self._p, prev, out=self._v)
            self._v /= h
            moved = self._p - self._pairs_at
            if np.max(np.einsum("k...,k...->...", moved, moved)) > (0.5 * self._skin) ** 2:
                self._build_pairs()
        for k in held:
            self._grip[k] = self._p[(slice(None),) + self._corners[k]].copy()
        self._check_release()

    # -------------------------------------------------------------- internals
    def _update_weights(self) -> None:
        """Inverse masses [1/kg]: held corners are kinematic (0)."""
        self._w = np.full(self._p.shape[1:], self._w_free)
        for k in (LEFT, RIGHT):
            if self._grasped[k]:
                self._w[self._corners[k]] = 0.0
        self._free = (self._w > 0.0).astype(float)
        self._coeffs: dict[float, list[tuple[_Family, tuple[np.ndarray, np.ndarray]]]] = {}

    def _solver_coeffs(self, h: float) -> list[tuple[_Family, tuple[np.ndarray, np.ndarray]]]:
        """Each family with the shares of the correction its constraints' ends take.

        XPBD with one iteration per substep: every multiplier starts at 0, so a
        constraint's update only needs ``alpha / h²``. Cached per substep
        length until the inverse masses change.
        """
        if h not in self._coeffs:
            self._coeffs[h] = []
            for fam in self._families:
                wa, wb = self._w[fam.a[1:]], self._w[fam.b[1:]]
                denom = wa + wb + fam.compliance / (h * h)
                safe = np.where(denom > 0, denom, 1.0)
                self._coeffs[h].append((fam, (fam.relaxation * wa / safe, fam.relaxation * wb / safe)))
        return self._coeffs[h]

    def _project_family(self, fam: _Family, ka: np.ndarray, kb: np.ndarray) -> None:
        a, b = self._p[fam.a], self._p[fam.b]  # views into the positions
        d = b - a
        length = d[0] * d[0]
        length += d[1] * d[1]
        length += d[2] * d[2]
        np.sqrt(length, out=length)
        np.maximum(length, 1e-12, out=length)
        d *= 1.0 - fam.rest / length
        a += ka * d
        b -= kb * d

    def _project_tether(self, k: int) -> None:
        """Long range attachment of every particle to held corner ``k``."""
        i, j = self._corners[k]
        d = self._p - self._p[:, i, j, None, None]
        length = np.sqrt(np.einsum("k...,k...->...", d, d))
        excess = np.maximum(length - self._tether[k], 0.0)
        excess *= self._free
        self._p -= d * (excess / np.maximum(length, 1e-12))

    def _build_pairs(self) -> None:
        """Verlet list: non-structural pairs closer than contact distance + skin."""
        pairs = cKDTree(self._p.reshape(3, -1).T).query_pairs(self.config.contact_distance + self._skin,
                                                              output_type="ndarray")
        lo, hi = pairs.min(axis=1), pairs.max(axis=1)
        ny = self.config.n_y
        structural = (hi - lo == ny) | ((hi - lo == 1) & (lo % ny != ny - 1))
        self._pair_i, self._pair_j = lo[~structural], hi[~structural]
        self._pairs_at = self._p.copy()

    def _project_self_contact(self, prev: np.ndarray) -> None:
        """Minimum particle distance, with Coulomb friction between touching layers."""
        if self._pair_i.size == 0:
            return
        flat = self._p.reshape(3, -1)
        w = self._w.reshape(-1)
        i, j = self._pair_i, self._pair_j
        d = flat[:, j] - flat[:, i]
        dist = np.sqrt(np.einsum("kn,kn->n", d, d))
        r = self.config.contact_distance
        hit = (dist < r) & (w[i] + w[j] > 0)
        if not np.any(hit):
            return
        i, j, d, dist = i[hit], j[hit], d[:, hit], dist[hit]
        wi, wj = w[i], w[j]
        wsum = wi + wj
        normal = d / np.maximum(dist, 1e-12)
        depth = r - dist
        # Position-based friction: cancel the pair's relative tangential motion
        # in this substep, up to mu times the penetration depth.
        old = prev.reshape(3, -1)
        rel = (flat[:, j] - old[:, j]) - (flat[:, i] - old[:, i])
        tang = rel - np.einsum("kn,kn->n", rel, normal) * normal
        slide = np.sqrt(np.einsum("kn,kn->n", tang, tang))
        share = np.minimum(self.config.friction_cloth * depth, slide) / np.maximum(slide, 1e-12)
        corr = (tang * share - normal * depth) / wsum  # applied to i with +wi, to j with -wj
        both = np.concatenate([i, j])
        scale = np.concatenate([wi, -wj])
        n = flat.shape[1]
        count = np.maximum(np.bincount(both, minlength=n), 1)
        for axis in range(3):
            flat[axis] += np.bincount(both, weights=np.concatenate([corr[axis], corr[axis]]) * scale,
                                      minlength=n) / count

    def _project_table(self, prev: np.ndarray) -> None:
        """Keep particles above the table; Coulomb friction on those in contact."""
        cfg = self.config
        z = self._p[2]
        depth = cfg.rest_height - z
        contact = depth > 0.0
        if not np.any(contact):
            return
        np.maximum(z, cfg.rest_height, out=z)
        slide = self._p[:2] - prev[:2]
        dist = np.sqrt(slide[0] * slide[0] + slide[1] * slide[1])
        kinetic = 1.0 - np.minimum(cfg.friction_kinetic * depth, dist) / np.maximum(dist, 1e-12)
        keep = np.where(contact, np.where(dist <= cfg.friction_static * depth, 0.0, kinetic), 1.0)
        self._p[:2] = prev[:2] + slide * keep

    def _check_release(self) -> None:
        """Release the weaker grip when both pull the held edge past its limit."""
        if not np.all(self._grasped):
            return
        if self.grip_strain > np.min(self._hold_limit):
            self._grasped[int(np.argmin(self._hold_limit))] = False
            self._update_weights()

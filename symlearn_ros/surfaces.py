"""Symmetry surfaces: planes, spheres, cylinders and compositions of planes.

Every surface maps a point of one arm's workspace to the symmetric point of the
other arm's, and the map is an involution (applying it twice is the identity)
on its domain:

* :class:`Plane` ``n·x + d = 0`` with ``|n| = 1``: the mirror
  ``x' = x - 2 (n·x + d) n``. Parameters ``[n_x, n_y, n_z, d]``.
* :class:`Sphere` (centre ``c``, radius ``r``): the *radial* reflection
  across the sphere, the one Section III-A.2 and Fig. 3 of the paper use: a
  point at distance ``d`` inside the sphere (radius ``r - d`` from ``c``) maps
  to the point at distance ``d`` outside on the same ray (radius ``r + d``):
  ``x' = c + (2 r - |x - c|) (x - c) / |x - c|``. Defined for
  ``0 < |x - c| <= 2 r``; the midpoint of ``x`` and ``x'`` lies on the sphere.
  Parameters ``[c_x, c_y, c_z, r]``.
* :class:`Cylinder` (a point ``p`` on the axis, unit axis ``a``, radius
  ``r``): the same radial reflection in the plane orthogonal to the axis; the
  axial coordinate is unchanged. Parameters ``[p_x, p_y, p_z, a_x, a_y, a_z, r]``.
* :class:`ComposedSymmetry` (Appendix): planes applied first to last; two
  planes through a point compose to a rotation about it (anti-symmetric tasks).

Parameter vectors are what Robust Symmetric Learning samples and learns, so
``from_params`` accepts any finite vector of the right length and normalizes
it (a non-unit plane normal ``n`` with offset ``d`` is the same plane as
``n/|n|, d/|n|``; the sign of ``n`` does not change the mirror).

Every surface class provides ``reflect_batch(params, points)`` with a batch of
parameter vectors, shape (B, P), and a batch of trajectories, shape
(B, N, 3): rollout ``b`` is reflected by surface ``b`` in one vectorized call.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from symlearn_ros.validation import finite_array

#: Distance [m] below which a point counts as lying on a sphere's centre or a
#: cylinder's axis, where the radial reflection is undefined.
CENTRE_TOLERANCE = 1e-9


def _points(points: object) -> np.ndarray:
    arr = finite_array(points, "points", ndim=tuple(range(1, 8)))
    if arr.shape[-1] != 3:
        raise ValueError(f"points must have shape (..., 3), got {arr.shape}")
    return arr


def _batch(params: object, points: object, n_params: int) -> tuple[np.ndarray, np.ndarray]:
    par = finite_array(params, "params", ndim=2)
    if par.shape[1] != n_params:
        raise ValueError(f"params must have shape (B, {n_params}), got {par.shape}")
    pts = finite_array(points, "points", ndim=3)
    if pts.shape[0] != par.shape[0] or pts.shape[2] != 3:
        raise ValueError(f"points must have shape ({par.shape[0]}, N, 3) to match params, got {pts.shape}")
    return par, pts


def _radial_reflect(offset: np.ndarray, radius: np.ndarray, what: str) -> np.ndarray:
    """Map radial vectors ``offset`` (..., 3) of length rho to length 2r - rho."""
    rho = np.linalg.norm(offset, axis=-1, keepdims=True)
    if np.any(rho < CENTRE_TOLERANCE):
        raise ValueError(f"points must not lie on the {what} (the radial reflection is undefined there)")
    return offset * ((2.0 * radius[..., None] - rho) / rho)


class Surface:
    """Common interface of the symmetry surfaces.

    Attributes
    ----------
    kind : str
        ``"plane"``, ``"sphere"``, ``"cylinder"`` or ``"composed"``.
    """

    kind: str = ""
    n_params: int = 0

    @property
    def params(self) -> np.ndarray:
        """Flat parameter vector, shape (n_params,)."""
        raise NotImplementedError

    @classmethod
    def from_params(cls, params: object) -> "Surface":
        """The surface of a (possibly unnormalized) parameter vector."""
        raise NotImplementedError

    @classmethod
    def _reflect(cls, params: np.ndarray, points: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def reflect(self, points: object) -> np.ndarray:
        """Symmetric points, same shape as ``points`` (..., 3) [m]."""
        return type(self)._reflect(self.params, _points(points))

    @classmethod
    def reflect_batch(cls, params: object, points: object) -> np.ndarray:
        """Reflect trajectory ``b`` by the surface with parameters ``params[b]``.

        Parameters
        ----------
        params : array_like, shape (B, n_params)
            Parameter vectors (normalized internally like :meth:`from_params`).
        points : array_like, shape (B, N, 3)

        Returns
        -------
        numpy.ndarray, shape (B, N, 3)
        """
        par, pts = _batch(params, points, cls.n_params)
        return cls._reflect(par[:, None, :], pts)

    def __eq__(self, other: object) -> bool:
        return type(self) is type(other) and np.array_equal(self.params, other.params)  # type: ignore[attr-defined]

    def __repr__(self) -> str:
        return f"{type(self).__name__}(params={np.array2string(self.params, precision=4)})"


class Plane(Surface):
    """The symmetry plane ``n·x + d = 0``.

    Parameters
    ----------
    normal : array_like, shape (3,)
        Plane normal; normalized to unit length (``offset`` is divided by the
        same norm).
    offset : float
        ``d`` in ``n·x + d = 0`` [m] for the given (unnormalized) normal.
    """

    kind = "plane"
    n_params = 4

    def __init__(self, normal: object, offset: float) -> None:
        n = finite_array(normal, "normal", shape=(3,))
        norm = float(np.linalg.norm(n))
        if norm < 1e-12:
            raise ValueError("normal must be a non-zero vector")
        d = finite_array(offset, "offset", shape=()).item()
        self.normal = n / norm
        self.offset = d / norm

    @property
    def params(self) -> np.ndarray:
        """``[n_x, n_y, n_z, d]`` with a unit normal."""
        return np.append(self.normal, self.offset)

    @classmethod
    def from_params(cls, params: object) -> "Plane":
        p = finite_array(params, "params", shape=(4,))
        return cls(p[:3], p[3])

    @classmethod
    def _reflect(cls, params: np.ndarray, points: np.ndarray) -> np.ndarray:
        n = params[..., :3]
        norm = np.linalg.norm(n, axis=-1, keepdims=True)
        if np.any(norm < 1e-12):
            raise ValueError("params holds a plane with a zero normal")
        n = n / norm
        d = params[..., 3:4] / norm
        dist = np.sum(points * n, axis=-1, keepdims=True) + d
        return points - 2.0 * dist * n

    def signed_distance(self, points: object) -> np.ndarray:
        """``n·x + d`` for points (..., 3) → (...) [m]."""
        pts = _points(points)
        return pts @ self.normal + self.offset

    def householder(self) -> tuple[np.ndarray, np.ndarray]:
        """The mirror as an affine map ``x' = H x + b``.

        Returns
        -------
        H : numpy.ndarray, shape (3, 3)
            ``I - 2 n n^T`` (orthogonal, symmetric, det -1).
        b : numpy.ndarray, shape (3,)
            ``-2 d n``.
        """
        n = self.normal
        return np.eye(3) - 2.0 * np.outer(n, n), -2.0 * self.offset * n


class Sphere(Surface):
    """A spherical symmetry (radial reflection across the sphere).

    Parameters
    ----------
    center : array_like, shape (3,)
        Centre ``c`` [m].
    radius : float
        Radius ``r`` > 0 [m].
    """

    kind = "sphere"
    n_params = 4

    def __init__(self, center: object, radius: float) -> None:
        self.center = finite_array(center, "center", shape=(3,)).copy()
        r = finite_array(radius, "radius", shape=()).item()
        if r <= 0:
            raise ValueError(f"radius must be > 0, got {r}")
        self.radius = r

    @property
    def params(self) -> np.ndarray:
        """``[c_x, c_y, c_z, r]``."""
        return np.append(self.center, self.radius)

    @classmethod
    def from_params(cls, params: object) -> "Sphere":
        p = finite_array(params, "params", shape=(4,))
        return cls(p[:3], abs(p[3]))

    @classmethod
    def _reflect(cls, params: np.ndarray, points: np.ndarray) -> np.ndarray:
        c = params[..., :3]
        r = np.abs(params[..., 3])
        return c + _radial_reflect(points - c, r, "sphere's centre")

    def closest_point(self, points: object) -> np.ndarray:
        """Projection of points (..., 3) onto the sphere (..., 3)."""
        pts = _points(points)
        off = pts - self.center
        rho = np.linalg.norm(off, axis=-1, keepdims=True)
        if np.any(rho < CENTRE_TOLERANCE):
            raise ValueError("points must not lie on the sphere's centre")
        return self.center + off * (self.radius / rho)


class Cylinder(Surface):
    """A cylindrical symmetry (radial reflection orthogonal to the axis).

    Parameters
    ----------
    point : array_like, shape (3,)
        A point ``p`` on the axis [m].
    axis : array_like, shape (3,)
        Axis direction; normalized to unit length.
    radius : float
        Radius ``r`` > 0 [m].
    """

    kind = "cylinder"
    n_params = 7

    def __init__(self, point: object, axis: object, radius: float) -> None:
        self.point = finite_array(point, "point", shape=(3,)).copy()
        a = finite_array(axis, "axis", shape=(3,))
        norm = float(np.linalg.norm(a))
        if norm < 1e-12:
            raise ValueError("axis must be a non-zero vector")
        self.axis = a / norm
        r = finite_array(radius, "radius", shape=()).item()
        if r <= 0:
            raise ValueError(f"radius must be > 0, got {r}")
        self.radius = r

    @property
    def params(self) -> np.ndarray:
        """``[p_x, p_y, p_z, a_x, a_y, a_z, r]`` with a unit axis."""
        return np.concatenate([self.point, self.axis, [self.radius]])

    @classmethod
    def from_params(cls, params: object) -> "Cylinder":
        p = finite_array(params, "params", shape=(7,))
        return cls(p[:3], p[3:6], abs(p[6]))

    @staticmethod
    def _split(params: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        p = params[..., :3]
        a = params[..., 3:6]
        norm = np.linalg.norm(a, axis=-1, keepdims=True)
        if np.any(norm < 1e-12):
            raise ValueError("params holds a cylinder with a zero axis")
        a = a / norm
        rel = points - p
        axial = np.sum(rel * a, axis=-1, keepdims=True) * a
        return p, axial, rel - axial, np.abs(params[..., 6])

    @classmethod
    def _reflect(cls, params: np.ndarray, points: np.ndarray) -> np.ndarray:
        p, axial, radial, r = cls._split(params, points)
        return p + axial + _radial_reflect(radial, r, "cylinder's axis")

    def closest_point(self, points: object) -> np.ndarray:
        """Projection of points (..., 3) onto the cylinder (..., 3)."""
        pts = _points(points)
        p, axial, radial, r = self._split(self.params, pts)
        rho = np.linalg.norm(radial, axis=-1, keepdims=True)
        if np.any(rho < CENTRE_TOLERANCE):
            raise ValueError("points must not lie on the cylinder's axis")
        return p + axial + radial * (r / rho)


class ComposedSymmetry(Surface):
    """A composition of symmetry planes, applied first to last (Appendix).

    Parameters
    ----------
    planes : sequence of Plane
        At least one plane. ``reflect(x) = planes[-1].reflect(... planes[0].reflect(x))``.
        The inverse applies them last to first (:meth:`inverse`); for two planes
        the composition is a rotation, so the map is *not* an involution
        unless the planes are orthogonal.
    """

    kind = "composed"

    def __init__(self, planes: Sequence[Plane]) -> None:
        planes = list(planes)
        if not planes or not all(isinstance(p, Plane) for p in planes):
            raise ValueError("planes must be a non-empty sequence of Plane")
        self.planes = planes

    @property
    def n_params(self) -> int:  # type: ignore[override]
        """4 per plane."""
        return 4 * len(self.planes)

    @property
    def params(self) -> np.ndarray:
        """The planes' parameters concatenated, shape (4 * n_planes,)."""
        return np.concatenate([p.params for p in self.planes])

    @classmethod
    def from_params(cls, params: object) -> "ComposedSymmetry":
        p = finite_array(params, "params", ndim=1)
        if p.size == 0 or p.size % 4:
            raise ValueError(f"params of a ComposedSymmetry must have a multiple of 4 entries, got {p.size}")
        return cls([Plane.from_params(chunk) for chunk in p.reshape(-1, 4)])

    @classmethod
    def _reflect(cls, params: np.ndarray, points: np.ndarray) -> np.ndarray:
        if params.shape[-1] % 4:
            raise ValueError(f"params of a ComposedSymmetry must have a multiple of 4 entries, got {params.shape[-1]}")
        out = points
        for i in range(params.shape[-1] // 4):
            out = Plane._reflect(params[..., 4 * i : 4 * i + 4], out)
        return out

    @classmethod
    def reflect_batch(cls, params: object, points: object) -> np.ndarray:
        par = finite_array(params, "params", ndim=2)
        if par.shape[1] == 0 or par.shape[1] % 4:
            raise ValueError(f"params must have shape (B, 4 * n_planes), got {par.shape}")
        par, pts = _batch(par, points, par.shape[1])
        return cls._reflect(par[:, None, :], pts)

    def inverse(self) -> "ComposedSymmetry":
        """The inverse map: the same planes in reverse order."""
        return ComposedSymmetry(self.planes[::-1])

    def affine(self) -> tuple[np.ndarray, np.ndarray]:
        """The composition as ``x' = A x + b``; ``A`` is orthogonal, det ``(-1)^n``."""
        a, b = np.eye(3), np.zeros(3)
        for plane in self.planes:
            h, c = plane.householder()
            a, b = h @ a, h @ b + c
        return a, b


#: Surface classes by kind name, for parameters coming from users or messages.
SURFACE_KINDS: dict[str, type[Surface]] = {
    "plane": Plane,
    "sphere": Sphere,
    "cylinder": Cylinder,
    "composed": ComposedSymmetry,
}


def surface_from_params(kind: str, params: object) -> Surface:
    """Build a surface from its kind name and parameter vector.

    Raises
    ------
    ValueError
        For an unknown kind or parameters of the wrong length.
    """
    if kind not in SURFACE_KINDS:
        raise ValueError(f"kind must be one of {sorted(SURFACE_KINDS)}, got {kind!r}")
    return SURFACE_KINDS[kind].from_params(params)

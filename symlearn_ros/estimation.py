"""Symmetry estimation from demonstrations (Section III-C).

Inputs are paired demonstrations of the two arms, ``left`` and ``right``, each
of shape (K, N_t, 3) [m] (demo ``k`` of the left arm was recorded together
with demo ``k`` of the right arm, both sampled at the same N_t phases). Every
estimator returns the surface and the maximum-likelihood covariance of its
parameter vector (``surface.params``) over the per-demo estimates, which is
what Robust Symmetric Learning explores with.

Conventions
-----------
* Plane normals point from the right arm to the left arm:
  ``n · (mean(left) - mean(right)) > 0``; per-demo normals are flipped to the
  same side before their covariance is taken.
* Cylinder axes are oriented so that their largest component is positive;
  per-demo axes are flipped to agree with it. Every cylinder's axis point
  ``p`` is the point of its axis closest to the centroid of all midpoints
  (the axial position of ``p`` is a gauge freedom that would otherwise
  inflate the parameter covariance).
* Midpoints are ``m = (left + right) / 2``; joining lines pass through
  ``left`` and ``right``.

Estimators
----------
* :func:`estimate_plane`: eq. (6), PCA of the midpoints of the mean
  trajectories; the normal is the third principal direction.
* :func:`estimate_sphere`: eq. (7), the least-squares point closest to the
  lines joining the hands. The lines join the *mean* trajectories (as eq. (6)
  uses for the plane), not every demo's samples: the least-squares
  intersection of noisy lines is pulled towards their anchors
  (errors-in-variables), by 23 mm at 5 mm white noise with the per-demo
  lines and 5 mm with the mean lines, whose noise is K times smaller
  (``benchmarks/bench_math.py``). The radius is the mean distance from the
  centre to the midpoints, not the paper's distance to their centroid, which
  is biased low on a spherical cap (-7.2 mm vs -0.3 mm with the true centre
  on the benchmark's sphere, r = 0.9 m).
* :func:`estimate_cylinder` (not in the paper): the axis is the direction
  most orthogonal to all joining vectors (smallest eigenvector of their
  scatter matrix: for a cylindrical symmetry every joining line meets the
  axis at a right angle; isotropic noise adds a multiple of the identity to
  the scatter and leaves that eigenvector unbiased), the axis point is the
  least-squares intersection of the joining lines projected on the plane
  orthogonal to the axis, and the radius is the mean distance of the
  midpoints to the axis. Mean trajectories as for the sphere.
* :func:`estimate_composed`: the Appendix's two planes between the mean
  trajectories, for anti-symmetric tasks (the right arm a rotation of the left).

Averaging the demos first makes the mean trajectories of a curved symmetry
slightly asymmetric (the mean of reflections is not the reflection of the
mean), a bias of ~0.5 mm on the benchmark's demos, far below the noise bias
it removes.

Optimization and selection
--------------------------
:func:`refine_surface` minimizes ``KL(ProMP_2 || ProMP_1^s)`` (eq. 8) over a
minimal local parameterization of the surface with L-BFGS-B;
:func:`select_surface` applies the paper's rule, the kind with the smallest
KL. The symmetrized ProMP inside the KL must be a valid Gaussian, so both use
:func:`~symlearn_ros.symmetrize.default_method` (``"exact"`` for planes and
composed planes, ``"second_order"`` for spheres and cylinders), which is also
deterministic and smooth in the surface parameters; the paper's eq. (5) is
not positive definite and cannot be used there.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from symlearn_ros.composition import principal_axes, compose_planes
from symlearn_ros.gaussian import kl_gaussian
from symlearn_ros.promp import ProMP
from symlearn_ros.surfaces import ComposedSymmetry, Cylinder, Plane, Sphere, Surface
from symlearn_ros.symmetrize import default_method, symmetrize_promp
from symlearn_ros.validation import finite_array, positive_float, positive_int

#: Below this ratio of smallest to largest eigenvalue a least-squares
#: intersection of lines is singular (all lines parallel).
PARALLEL_TOLERANCE = 1e-10

#: PCA cannot tell the plane normal from an in-plane direction when the
#: middle variance of the midpoints is below this multiple of the smallest.
COLLINEAR_RATIO = 10.0

#: Symmetrization methods whose result is a valid Gaussian and deterministic.
KL_METHODS = ("exact", "linearized", "second_order")

#: Free parameters of each kind (its chart in :func:`refine_surface`), the
#: complexity order used by ``select_surface(parsimony=...)``.
DEGREES_OF_FREEDOM = {"plane": 3, "sphere": 4, "cylinder": 5}

#: ``parsimony`` for :func:`select_surface` measured to be reliable: on 75
#: synthetic tasks (25 seeds × plane/sphere/cylinder, 8 demos, 5 mm smooth
#: hand deviations) the paper's rule (1.0) chose the true kind 54 times (a
#: nearly flat sphere or cylinder ties with the plane on planar demos), 1.5
#: chose it 72 times (75 with ``ProMP(min_variance=1e-4)``), 2.0 67 times.
RECOMMENDED_PARSIMONY = 1.5


# --------------------------------------------------------------- validation
def _demo_pair(left: object, right: object) -> tuple[np.ndarray, np.ndarray]:
    lft = finite_array(left, "left", ndim=3)
    if lft.shape[2] != 3:
        raise ValueError(f"left must have shape (K, N_t, 3), got {lft.shape}")
    if lft.shape[0] < 2:
        raise ValueError(f"left needs at least 2 demonstrations to estimate a parameter covariance, got {lft.shape[0]}")
    if lft.shape[1] < 3:
        raise ValueError(f"left needs at least 3 time steps, got {lft.shape[1]}")
    rgt = finite_array(right, "right", ndim=3)
    if rgt.shape != lft.shape:
        raise ValueError(f"right must have the same shape as left {lft.shape} (paired demos), got {rgt.shape}")
    return lft, rgt


def _ml_covariance(samples: np.ndarray) -> np.ndarray:
    """Maximum-likelihood covariance (divided by K) of rows (K, P) → (P, P)."""
    dev = samples - samples.mean(axis=0)
    return dev.T @ dev / samples.shape[0]


# ------------------------------------------------------------ geometry
def closest_point_to_lines(anchors: np.ndarray, directions: np.ndarray, what: str) -> np.ndarray:
    """Least-squares point closest to lines ``anchor + s direction``, eq. (7).

    Minimizes ``sum |(I - u u^T)(P - a)|^2`` with unit ``u``; works in any
    dimension (anchors, directions: (L, D)).
    """
    u = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    proj = np.eye(anchors.shape[1])[None] - u[:, :, None] * u[:, None, :]
    a = proj.sum(axis=0)
    b = np.einsum("lij,lj->i", proj, anchors)
    lam = np.linalg.eigvalsh(a)
    if lam[0] < PARALLEL_TOLERANCE * lam[-1]:
        raise ValueError(f"left, right: the lines joining the end-effectors are parallel, so they define no {what}")
    return np.linalg.solve(a, b)


def _plane_from(left: np.ndarray, right: np.ndarray) -> Plane:
    """PCA plane of the midpoints of (N, 3) mean (or single-demo) trajectories."""
    mid = 0.5 * (left + right)
    centroid, lam, vecs = principal_axes(mid)
    joining = (left - right).mean(axis=0)
    if lam[1] >= COLLINEAR_RATIO * lam[0]:
        normal = vecs[:, 0]
    else:
        # Collinear midpoints: the plane contains their line; take the normal
        # as the mean joining direction made orthogonal to that line.
        line = vecs[:, 2]
        normal = joining - (joining @ line) * line
        if np.linalg.norm(normal) < 1e-12:
            raise ValueError("left, right: the midpoints are collinear and the hands move along their line: no plane")
    normal = normal / np.linalg.norm(normal)
    if normal @ joining < 0:
        normal = -normal
    return Plane(normal, -normal @ centroid)


def _sphere_from(left: np.ndarray, right: np.ndarray) -> Sphere:
    """Sphere of lines through paired points (P, 3)."""
    mid = 0.5 * (left + right)
    centre = closest_point_to_lines(mid, left - right, "sphere centre")
    return Sphere(centre, np.linalg.norm(mid - centre, axis=1).mean())


def _orient_axis(axis: np.ndarray) -> np.ndarray:
    return axis if axis[np.argmax(np.abs(axis))] > 0 else -axis


def _cylinder_from(left: np.ndarray, right: np.ndarray, reference: np.ndarray, like: np.ndarray | None) -> Cylinder:
    """Cylinder of paired points (P, 3); the axis point is the one closest to ``reference``."""
    mid = 0.5 * (left + right)
    join = left - right
    lam, vecs = np.linalg.eigh(join.T @ join)
    if lam[1] < PARALLEL_TOLERANCE * lam[2]:
        raise ValueError("left, right: the lines joining the end-effectors are parallel, so they define no cylinder axis")
    axis = vecs[:, 0]
    axis = _orient_axis(axis) if like is None else (axis if axis @ like >= 0 else -axis)
    basis = vecs[:, 1:]  # orthonormal, orthogonal to the axis
    centre_2d = closest_point_to_lines(mid @ basis, join @ basis, "cylinder axis")
    point = basis @ centre_2d + (reference @ axis) * axis
    rel = mid - point
    radial = rel - np.outer(rel @ axis, axis)
    return Cylinder(point, axis, np.linalg.norm(radial, axis=1).mean())


# ------------------------------------------------------------ estimators
def estimate_plane(left: object, right: object) -> tuple[Plane, np.ndarray]:
    """Symmetry plane of paired demonstrations, eq. (6).

    Parameters
    ----------
    left, right : array_like, shape (K, N_t, 3)
        Paired demonstrations of the two arms [m], ``K >= 2``.

    Returns
    -------
    plane : Plane
        Normal = third principal direction of the midpoints of the mean
        trajectories, oriented towards ``left``; through their centroid.
        If the midpoints are (nearly) collinear (middle variance below
        :data:`COLLINEAR_RATIO` times the smallest), PCA cannot identify the
        normal: it is then the mean joining vector made orthogonal to the
        midpoints' line.
    param_cov : numpy.ndarray, shape (4, 4)
        ML covariance of ``[n_x, n_y, n_z, d]`` over the per-demo planes.

    Raises
    ------
    ValueError
        On bad shapes, NaN/inf, fewer than 2 demos, or left/right mismatch.
    """
    lft, rgt = _demo_pair(left, right)
    plane = _plane_from(lft.mean(axis=0), rgt.mean(axis=0))
    per_demo = []
    for lk, rk in zip(lft, rgt):
        p = _plane_from(lk, rk)
        per_demo.append(p.params if p.normal @ plane.normal >= 0 else -p.params)
    return plane, _ml_covariance(np.array(per_demo))


def estimate_sphere(left: object, right: object) -> tuple[Sphere, np.ndarray]:
    """Spherical symmetry of paired demonstrations, eq. (7).

    Parameters
    ----------
    left, right : array_like, shape (K, N_t, 3)
        Paired demonstrations [m], ``K >= 2``.

    Returns
    -------
    sphere : Sphere
        Centre = least-squares point closest to all K·N_t lines joining the
        end-effectors; radius = mean distance from the centre to the K·N_t
        midpoints.
    param_cov : numpy.ndarray, shape (4, 4)
        ML covariance of ``[c_x, c_y, c_z, r]`` over the per-demo spheres.

    Raises
    ------
    ValueError
        On bad input, or if the joining lines are parallel (a plane, not a sphere).
    """
    lft, rgt = _demo_pair(left, right)
    sphere = _sphere_from(lft.mean(axis=0), rgt.mean(axis=0))
    per_demo = np.array([_sphere_from(lk, rk).params for lk, rk in zip(lft, rgt)])
    return sphere, _ml_covariance(per_demo)


def estimate_cylinder(left: object, right: object) -> tuple[Cylinder, np.ndarray]:
    """Cylindrical symmetry of paired demonstrations (see the module docstring).

    Parameters
    ----------
    left, right : array_like, shape (K, N_t, 3)
        Paired demonstrations [m], ``K >= 2``.

    Returns
    -------
    cylinder : Cylinder
        Axis = smallest eigenvector of the scatter ``sum (l - r)(l - r)^T`` of
        the joining vectors; axis point = least-squares intersection of the
        joining lines in the plane orthogonal to the axis, placed at the
        axial position of the midpoints' centroid; radius = mean distance of
        the midpoints to the axis.
    param_cov : numpy.ndarray, shape (7, 7)
        ML covariance of ``[p, a, r]`` over the per-demo cylinders (axes
        flipped to agree, points at the same axial gauge).

    Raises
    ------
    ValueError
        On bad input, or if the joining lines are parallel.
    """
    lft, rgt = _demo_pair(left, right)
    mean_l, mean_r = lft.mean(axis=0), rgt.mean(axis=0)
    reference = 0.5 * (mean_l + mean_r).mean(axis=0)
    cylinder = _cylinder_from(mean_l, mean_r, reference, None)
    per_demo = np.array([_cylinder_from(lk, rk, reference, cylinder.axis).params for lk, rk in zip(lft, rgt)])
    return cylinder, _ml_covariance(per_demo)


def estimate_composed(left: object, right: object) -> tuple[ComposedSymmetry, np.ndarray]:
    """Two composed planes mapping the left arm onto the right (Appendix; anti-symmetric tasks).

    Parameters
    ----------
    left, right : array_like, shape (K, N_t, 3)
        Paired demonstrations [m], ``K >= 2``; ``right`` a rotation of ``left``
        (e.g. both hands turning a valve).

    Returns
    -------
    composed : ComposedSymmetry
        :func:`~symlearn_ros.composition.compose_planes` of the mean
        trajectories (best fit, no residual check).
    param_cov : numpy.ndarray, shape (8, 8)
        ML covariance of the two planes' parameters over the per-demo
        compositions (each normal flipped to agree with the mean's).

    Raises
    ------
    ValueError
        On bad input.
    """
    lft, rgt = _demo_pair(left, right)
    planes = compose_planes(lft.mean(axis=0), rgt.mean(axis=0), tol=None)
    per_demo = []
    for lk, rk in zip(lft, rgt):
        pairs = zip(compose_planes(lk, rk, tol=None), planes)
        per_demo.append(np.concatenate([p.params if p.normal @ q.normal >= 0 else -p.params for p, q in pairs]))
    return ComposedSymmetry(planes), _ml_covariance(np.array(per_demo))


def estimate_surface(kind: str, left: object, right: object) -> tuple[Surface, np.ndarray]:
    """Estimate a symmetry of the given kind from paired demonstrations.

    Parameters
    ----------
    kind : {"plane", "sphere", "cylinder", "composed"}
    left, right : array_like, shape (K, N_t, 3)

    Returns
    -------
    surface : Surface
    param_cov : numpy.ndarray, shape (P, P)
        ML covariance of the parameters over the per-demonstration estimates.

    Raises
    ------
    ValueError
        For an unknown kind or bad demonstrations.
    """
    if kind not in ESTIMATORS:
        raise ValueError(f"kind must be one of {sorted(ESTIMATORS)}, got {kind!r}")
    return ESTIMATORS[kind](left, right)


#: Estimators by surface kind.
ESTIMATORS: dict[str, Callable[[object, object], tuple[Surface, np.ndarray]]] = {
    "plane": estimate_plane,
    "sphere": estimate_sphere,
    "cylinder": estimate_cylinder,
    "composed": estimate_composed,
}


# ------------------------------------------------------------------- KL
def _promp_pair(promp_1: object, promp_2: object) -> None:
    for name, p in (("promp_1", promp_1), ("promp_2", promp_2)):
        if not isinstance(p, ProMP) or p.n_dims != 3:
            raise ValueError(f"{name} must be a 3-D ProMP, got {p!r}")
    if not promp_1.same_basis(promp_2):  # type: ignore[union-attr]
        raise ValueError("promp_2 must have the same basis as promp_1 (n_basis, width, n_dims)")


def _kl_method(surface: Surface, method: str | None) -> str:
    chosen = default_method(surface) if method is None else method
    if chosen not in KL_METHODS:
        raise ValueError(f"method must be None or one of {KL_METHODS} (a deterministic, valid Gaussian), got {method!r}")
    return chosen


def surface_kl(promp_1: ProMP, promp_2: ProMP, surface: Surface, *, method: str | None = None, n_steps: int = 100) -> float:
    """``KL(ProMP_2 || ProMP_1^s)`` of eq. (8) [nats].

    Parameters
    ----------
    promp_1, promp_2 : ProMP
        ProMPs of the first and second arm (same basis).
    surface : Surface
        Symmetry mapping arm 1 to arm 2.
    method : str, optional
        Symmetrization of ``promp_1``: one of :data:`KL_METHODS`; ``None``
        uses :func:`~symlearn_ros.symmetrize.default_method`.
    n_steps : int
        Time steps of the symmetrization.

    Raises
    ------
    ValueError
        On bad input, or if a covariance is not positive definite.
    """
    _promp_pair(promp_1, promp_2)
    sym = symmetrize_promp(promp_1, surface, _kl_method(surface, method), n_steps=n_steps)
    return kl_gaussian(promp_2.mean_w, promp_2.cov_w, sym.mean_w, sym.cov_w)


# ------------------------------------------------------------ refinement
@dataclass(frozen=True)
class Refinement:
    """Result of :func:`refine_surface`.

    Attributes
    ----------
    surface : Surface
        The refined surface (the initial one if nothing better was found).
    kl_initial, kl_final : float
        ``KL(ProMP_2 || ProMP_1^s)`` before and after [nats].
    n_evaluations : int
        KL evaluations used.
    success : bool
        Whether the optimizer reported convergence.
    message : str
        The optimizer's message.
    """

    surface: Surface
    kl_initial: float
    kl_final: float
    n_evaluations: int
    success: bool
    message: str


def _tangent_basis(v: np.ndarray) -> np.ndarray:
    """Two orthonormal vectors (3, 2) orthogonal to unit ``v``."""
    return np.linalg.svd(v[None, :])[2][1:].T


def _tilted(v0: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Unit vector ``v0`` tilted by two small angles (rad) along its tangent basis."""
    v = v0 + _tangent_basis(v0) @ np.tan(angles)
    return v / np.linalg.norm(v)


#: Bounds of the chart coordinates of :func:`refine_surface`: tilts and twists
#: [rad], shifts [m], log of the curvature ratio (a factor of 50 either way).
TILT_BOUND, SHIFT_BOUND, LOG_CURVATURE_BOUND = 0.5, 0.2, float(np.log(50.0))


def _chart(surface: Surface, pivot: np.ndarray) -> tuple[list[tuple[float, float]], Callable[[np.ndarray], Surface]]:
    """A bounded local parameterization ``x -> surface`` with ``x = 0`` the given surface.

    Every kind is described around its *foot* ``q``, the point of the surface
    closest to ``pivot`` (the data), with unit normal ``n`` there:

    * plane: ``x = (tilt of n (2), shift of q along n)``;
    * sphere: the same 3 plus ``log(kappa / kappa_0)``; the centre is
      ``q + n / kappa`` (``n`` pointing to the centre, ``kappa = 1 / r``), so
      the plane is the limit ``kappa -> 0``;
    * cylinder: the sphere's 4 plus a twist of the axis about ``n``;
    * composed planes: one plane chart per plane.
    """
    tilt, shift, twist = (-TILT_BOUND, TILT_BOUND), (-SHIFT_BOUND, SHIFT_BOUND), (-TILT_BOUND, TILT_BOUND)
    curv = (-LOG_CURVATURE_BOUND, LOG_CURVATURE_BOUND)
    if isinstance(surface, Plane):
        n0 = surface.normal
        q0 = pivot - surface.signed_distance(pivot) * n0

        def plane(x: np.ndarray) -> Plane:
            n = _tilted(n0, x[:2])
            return Plane(n, -n @ (q0 + x[2] * n0))

        return [tilt, tilt, shift], plane
    if isinstance(surface, ComposedSymmetry):
        charts = [_chart(p, pivot) for p in surface.planes]
        bounds = [b for c in charts for b in c[0]]
        return bounds, lambda x: ComposedSymmetry([c[1](x[3 * i : 3 * i + 3]) for i, c in enumerate(charts)])
    if isinstance(surface, (Sphere, Cylinder)):
        q0 = surface.closest_point(pivot)
        r0 = surface.radius
        centre0 = surface.center if isinstance(surface, Sphere) else surface.point + ((q0 - surface.point) @ surface.axis) * surface.axis
        n0 = (centre0 - q0) / r0

        def frame(x: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
            n = _tilted(n0, x[:2])
            radius = r0 * np.exp(-x[3])
            return q0 + x[2] * n0 + radius * n, radius, n

        if isinstance(surface, Sphere):

            def sphere(x: np.ndarray) -> Sphere:
                centre, radius, _ = frame(x)
                return Sphere(centre, radius)

            return [tilt, tilt, shift, curv], sphere
        a0 = surface.axis

        def cylinder(x: np.ndarray) -> Cylinder:
            point, radius, n = frame(x)
            # Twist a0 about n0, then carry it with the tilt of n0 to n.
            side = np.cross(n0, a0)
            axis = np.cos(x[4]) * a0 + np.sin(x[4]) * side
            axis = axis - (axis @ n) * n
            return Cylinder(point, axis, radius)

        return [tilt, tilt, shift, curv, twist], cylinder
    raise ValueError(f"surface must be a Plane, Sphere, Cylinder or ComposedSymmetry, got {type(surface).__name__}")


def refine_surface(
    promp_1: ProMP,
    promp_2: ProMP,
    surface: Surface,
    *,
    method: str | None = None,
    n_steps: int = 100,
    max_iter: int = 200,
) -> Refinement:
    """Refine a surface by minimizing ``KL(ProMP_2 || ProMP_1^s)`` (Section III-C.3).

    The surface is parameterized minimally around the initial one (the
    paper's fmincon constraints become a bounded chart, see ``_chart``):
    around the *foot* (the surface point closest to the centroid of
    ``promp_1``'s mean trajectory), two tilts of the normal there and a
    shift along it (plane, 3); plus the log of the curvature ``1 / r``
    (sphere, 4; the centre is ``foot + r n``, so the plane is the
    zero-curvature limit and the coordinates stay well scaled); plus a twist
    of the axis about the normal (cylinder, 5); one plane chart per plane
    (composed). Bounds: tilts and twist ±0.5 rad, shift ±0.2 m, curvature
    within a factor 50. L-BFGS-B with finite-difference gradients minimizes
    ``log KL`` (same minimizer, better scaled than KL, which spans orders of
    magnitude); a candidate whose KL is undefined (e.g. a trajectory on the
    centre) gets a penalty.

    Parameters
    ----------
    promp_1, promp_2 : ProMP
        ProMPs of the first and second arm (same basis).
    surface : Surface
        The initial surface (e.g. from :func:`estimate_plane`).
    method : str, optional
        Symmetrization inside the KL (see :func:`surface_kl`).
    n_steps : int
        Time steps of the symmetrization.
    max_iter : int
        Maximum L-BFGS-B iterations.

    Returns
    -------
    Refinement
        The refined surface with the KL before and after.

    Raises
    ------
    ValueError
        On bad input or if the KL of the initial surface is undefined.
    """
    _promp_pair(promp_1, promp_2)
    chosen = _kl_method(surface, method)
    steps = positive_int(n_steps, "n_steps", minimum=2)
    iters = positive_int(max_iter, "max_iter")
    pivot = promp_1.mean_trajectory(steps).mean(axis=0)
    bounds, build = _chart(surface, pivot)
    kl_initial = surface_kl(promp_1, promp_2, surface, method=chosen, n_steps=steps)
    penalty = np.log(kl_initial + 1e-12) + 50.0  # for surfaces whose KL is undefined

    def objective(x: np.ndarray) -> float:
        try:
            return float(np.log(surface_kl(promp_1, promp_2, build(x), method=chosen, n_steps=steps) + 1e-12))
        except ValueError:
            return penalty

    res = minimize(objective, np.zeros(len(bounds)), method="L-BFGS-B", bounds=bounds, options={"maxiter": iters})
    refined = build(res.x)
    kl_final = float(np.exp(res.fun) - 1e-12)
    if not kl_final < kl_initial:
        refined, kl_final = surface, kl_initial
    return Refinement(refined, kl_initial, kl_final, int(res.nfev), bool(res.success), str(res.message))


# ------------------------------------------------------------- selection
@dataclass(frozen=True)
class Selection:
    """Result of :func:`select_surface`.

    Attributes
    ----------
    kind : str
        Label of the chosen candidate (its surface kind when the candidates
        are estimated or given as a sequence).
    surface : Surface
        The chosen surface.
    kls : dict of str to float
        ``KL(ProMP_2 || ProMP_1^s)`` of every candidate [nats]; ``inf`` when
        the candidate could not be estimated or symmetrized.
    surfaces : dict of str to Surface or None
        Every candidate (refined if asked); ``None`` when not estimable.
    errors : dict of str to str
        Why a candidate has ``inf`` KL.
    """

    kind: str
    surface: Surface
    kls: dict[str, float]
    surfaces: dict[str, Surface | None] = field(default_factory=dict)
    errors: dict[str, str] = field(default_factory=dict)


def _candidates(
    candidates: Mapping[str, Surface] | Sequence[Surface] | None, left: object, right: object, kinds: Sequence[str]
) -> tuple[dict[str, Surface | None], dict[str, str]]:
    if (candidates is None) == (left is None and right is None):
        raise ValueError("candidates: give either candidate surfaces or the left and right demos, not both")
    errors: dict[str, str] = {}
    if candidates is not None:
        if isinstance(candidates, Mapping):
            named = dict(candidates)
        else:
            named = {}
            for s in candidates:
                if getattr(s, "kind", None) in named:
                    raise ValueError(f"candidates holds two {s.kind}s: pass a mapping to name them")
                named[getattr(s, "kind", repr(s))] = s
        if not named or not all(isinstance(s, Surface) for s in named.values()):
            raise ValueError("candidates must be a non-empty sequence or mapping of Surface")
        return dict(named), errors
    if left is None or right is None:
        raise ValueError("left and right must both be given")
    _demo_pair(left, right)
    unknown = [k for k in kinds if k not in ESTIMATORS]
    if not kinds or unknown:
        raise ValueError(f"kinds must be a non-empty subset of {sorted(ESTIMATORS)}, got {list(kinds)!r}")
    named_opt: dict[str, Surface | None] = {}
    for kind in kinds:
        try:
            named_opt[kind] = ESTIMATORS[kind](left, right)[0]
        except ValueError as exc:
            named_opt[kind], errors[kind] = None, str(exc)
    return named_opt, errors


def select_surface(
    promp_1: ProMP,
    promp_2: ProMP,
    candidates: Mapping[str, Surface] | Sequence[Surface] | None = None,
    *,
    left: object = None,
    right: object = None,
    kinds: Sequence[str] = ("plane", "sphere", "cylinder"),
    refine: bool = False,
    method: str | None = None,
    n_steps: int = 100,
    parsimony: float = 1.0,
) -> Selection:
    """Pick the symmetry with the smallest ``KL(ProMP_2 || ProMP_1^s)`` (Section IV-B).

    With ``parsimony = 1`` this is the paper's rule. Spheres and cylinders
    contain the plane as a limit (infinite radius), so on planar demos an
    estimated, nearly flat sphere or cylinder ties with the plane and often
    wins on noise (the paper's rule picked the true kind in 54 of 75
    synthetic tasks, see :data:`RECOMMENDED_PARSIMONY`); ``parsimony > 1`` picks, among the
    candidates whose KL is at most ``parsimony`` times the smallest, the one
    with the fewest degrees of freedom (:data:`DEGREES_OF_FREEDOM`, 3 per
    composed plane). :data:`RECOMMENDED_PARSIMONY` is the measured choice.
    Refining every candidate (``refine=True``) favours the flexible kinds
    further (on planar demos refined spheres reached 0.6 times the refined
    plane's KL); select first and refine the chosen surface instead.

    Parameters
    ----------
    promp_1, promp_2 : ProMP
        ProMPs of the first and second arm (same basis).
    candidates : sequence or mapping of Surface, optional
        Surfaces to compare (a sequence is labelled by kind).
    left, right : array_like, shape (K, N_t, 3), optional
        Instead of ``candidates``: paired demos from which one surface per
        entry of ``kinds`` is estimated (:data:`ESTIMATORS`).
    kinds : sequence of str
        Kinds to estimate from ``left``/``right`` (keys of :data:`ESTIMATORS`;
        the paper compares plane, sphere and cylinder; add ``"composed"`` for
        anti-symmetric tasks).
    refine : bool
        Refine every candidate with :func:`refine_surface` before comparing.
    method : str, optional
        Symmetrization inside the KL (see :func:`surface_kl`).
    n_steps : int
        Time steps of the symmetrization.
    parsimony : float
        ``>= 1``; see above.

    Returns
    -------
    Selection
        The chosen label and surface and every candidate's KL.

    Raises
    ------
    ValueError
        On bad input, or if no candidate has a finite KL.
    """
    _promp_pair(promp_1, promp_2)
    factor = positive_float(parsimony, "parsimony")
    if factor < 1.0:
        raise ValueError(f"parsimony must be >= 1, got {parsimony!r}")
    named, errors = _candidates(candidates, left, right, kinds)
    kls: dict[str, float] = {}
    for label, surf in named.items():
        if surf is None:
            kls[label] = float("inf")
            continue
        try:
            if refine:
                result = refine_surface(promp_1, promp_2, surf, method=method, n_steps=n_steps)
                named[label], kls[label] = result.surface, result.kl_final
            else:
                kls[label] = surface_kl(promp_1, promp_2, surf, method=method, n_steps=n_steps)
        except ValueError as exc:
            kls[label], errors[label] = float("inf"), str(exc)
    best = min(kls, key=kls.__getitem__)
    if not np.isfinite(kls[best]):
        raise ValueError(f"candidates: no candidate has a finite KL ({errors})")
    eligible = [label for label in kls if kls[label] <= factor * kls[best]]
    label = min(eligible, key=lambda lab: (_degrees_of_freedom(named[lab]), kls[lab]))
    chosen = named[label]
    assert chosen is not None
    return Selection(label, chosen, kls, named, errors)


def _degrees_of_freedom(surface: Surface | None) -> int:
    if isinstance(surface, ComposedSymmetry):
        return 3 * len(surface.planes)
    return DEGREES_OF_FREEDOM[surface.kind]  # type: ignore[union-attr]

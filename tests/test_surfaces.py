"""Symmetry surfaces: reflections, derivatives and Gaussian symmetrization (Section III-A)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from symlearn_ros.gaussian import is_spd
from symlearn_ros.surfaces import ComposedSymmetry, Cylinder, Plane, Sphere

PLANE = Plane([0.08, 1.0, -0.05], -0.02)
SPHERE = Sphere([0.7, 0.9, 0.05], 0.9)
CYLINDER = Cylinder([0.7, 0.9, 0.0], [0.1, -0.2, 1.0], 0.9)
COMPOSED = ComposedSymmetry([Plane([0.0, 1.0, 0.0], 0.0), Plane([0.3, 1.0, 0.2], -0.1)])
SURFACES = [PLANE, SPHERE, CYLINDER, COMPOSED]
IDS = ["plane", "sphere", "cylinder", "composed"]

# A left hand in the Baxter workspace, and a 3x3 covariance (m²) with 1-3 cm std.
MU = np.array([0.7, 0.25, 0.05])


def _covariance(rng: np.random.Generator) -> np.ndarray:
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return (q * rng.uniform(0.01, 0.03, 3) ** 2) @ q.T


def _workspace_points(rng: np.random.Generator, n: int = 200) -> np.ndarray:
    return rng.uniform([0.45, -0.45, -0.17], [0.95, 0.45, 0.25], size=(n, 3))


@given(seed=st.integers(0, 2**32 - 1))
@settings(max_examples=30, deadline=None)
def test_reflecting_twice_is_the_identity(seed):
    pts = _workspace_points(np.random.default_rng(seed))  # all within 2 r of the centre/axis
    for surf in (PLANE, SPHERE, CYLINDER):
        np.testing.assert_allclose(surf.reflect(surf.reflect(pts)), pts, atol=1e-12)
    # Two planes make a rotation: its inverse undoes it; a single plane is an involution.
    np.testing.assert_allclose(COMPOSED.inverse().reflect(COMPOSED.reflect(pts)), pts, atol=1e-12)
    single = ComposedSymmetry([PLANE])
    np.testing.assert_allclose(single.reflect(single.reflect(pts)), pts, atol=1e-12)


def test_curved_reflections_put_the_midpoint_on_the_surface():
    pts = _workspace_points(np.random.default_rng(0))
    for surf in (SPHERE, CYLINDER):
        mid = 0.5 * (pts + surf.reflect(pts))
        np.testing.assert_allclose(surf.closest_point(mid), mid, atol=1e-12)


@pytest.mark.parametrize("surf", SURFACES, ids=IDS)
def test_derivatives_match_finite_differences(surf):
    x = np.array([0.62, 0.28, 0.11])
    e = 1e-5 * np.eye(3)
    jac_fd = np.stack([(surf.reflect(x + e[k]) - surf.reflect(x - e[k])) / 2e-5 for k in range(3)], axis=-1)
    np.testing.assert_allclose(surf.jacobian(x), jac_fd, atol=1e-8)
    hess_fd = np.stack([(surf.jacobian(x + e[k]) - surf.jacobian(x - e[k])) / 2e-5 for k in range(3)], axis=-1)
    np.testing.assert_allclose(surf.hessian(x), hess_fd, atol=1e-7)
    third_fd = np.stack([(surf.hessian(x + e[k]) - surf.hessian(x - e[k])) / 2e-5 for k in range(3)], axis=-1)
    np.testing.assert_allclose(surf.third_derivative(x), third_fd, atol=1e-6)
    assert surf.jacobian(np.tile(x, (4, 2, 1))).shape == (4, 2, 3, 3)


def test_planar_symmetrization_is_exactly_h_sigma_h():
    rng = np.random.default_rng(1)
    mu = rng.uniform([0.5, 0.1, -0.1], [0.9, 0.4, 0.2], size=(50, 3))
    sigma = np.array([_covariance(rng) for _ in range(50)])
    h, b = PLANE.householder()
    for method in ("paper", "linearized"):
        mu_s, sigma_s = PLANE.symmetrize_gaussian(mu, sigma, method)
        np.testing.assert_allclose(mu_s, mu @ h.T + b, atol=1e-15)
        np.testing.assert_allclose(sigma_s, h @ sigma @ h, rtol=0, atol=1e-17)
    a, c = COMPOSED.affine()
    mu_s, sigma_s = COMPOSED.symmetrize_gaussian(mu, sigma)
    np.testing.assert_allclose(mu_s, mu @ a.T + c, atol=1e-15)
    np.testing.assert_allclose(sigma_s, a @ sigma @ a.T, rtol=0, atol=1e-17)


@pytest.mark.parametrize("surf", [SPHERE, CYLINDER], ids=["sphere", "cylinder"])
def test_curved_paper_method_reshapes_tangent_eigenvalues_by_thales_factor(surf):
    # Eigenvectors along the local frame (radial u, circumferential t, axial a):
    # the radial one is only reflected, each curved tangent one stretched by k
    # (inside) or 1/k (outside), the eigenvalue times |v_s| = k, not k².
    r = surf.radius
    for d, inside in ((0.2, True), (0.2, False)):
        rho = r - d if inside else r + d
        if isinstance(surf, Sphere):
            u = np.array([0.0, -1.0, 0.0])
            mu = surf.center + rho * u
            t1, t2 = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])
        else:
            u = np.cross(surf.axis, [1.0, 0.0, 0.0])
            u = u / np.linalg.norm(u)
            mu = surf.point + rho * u
            t1, t2 = np.cross(surf.axis, u), surf.axis
        k = (r + d) / (r - d)
        factor = k if inside else 1.0 / k
        lam = np.array([4e-4, 1e-4, 2.5e-5])
        frame = np.stack([u, t1, t2], axis=1)
        sigma = (frame * lam) @ frame.T
        mu_s, sigma_s = surf.symmetrize_gaussian(mu, sigma, "paper")
        np.testing.assert_allclose(mu_s, surf.reflect(mu), atol=1e-14)
        factors = [1.0, factor, factor if isinstance(surf, Sphere) else 1.0]
        expected = (frame * (lam * factors)) @ frame.T
        np.testing.assert_allclose(sigma_s, expected, atol=1e-15)
        _, sigma_lin = surf.symmetrize_gaussian(mu, sigma, "linearized")
        np.testing.assert_allclose(sigma_lin, (frame * (lam * np.square(factors))) @ frame.T, atol=1e-15)


@pytest.mark.parametrize("kind", ["sphere", "cylinder"])
@pytest.mark.parametrize("method", ["paper", "linearized"])
def test_curved_symmetrization_tends_to_the_planar_one_as_radius_grows(kind, method):
    rng = np.random.default_rng(2)
    sigma = _covariance(rng)
    plane = Plane([0.0, 1.0, 0.0], 0.0)
    mu_p, sigma_p = plane.symmetrize_gaussian(MU, sigma)
    errors = []
    for radius in (1e1, 1e3, 1e5):
        # The surface touches the plane y = 0 at the foot of MU, curving towards +y.
        foot = MU * [1.0, 0.0, 1.0]
        if kind == "sphere":
            surf = Sphere(foot + [0.0, radius, 0.0], radius)
        else:
            surf = Cylinder(foot + [0.0, radius, 0.0], [0.0, 0.0, 1.0], radius)
        mu_s, sigma_s = surf.symmetrize_gaussian(MU, sigma, method)
        errors.append(np.abs(sigma_s - sigma_p).max() / np.abs(sigma_p).max() + np.abs(mu_s - mu_p).max())
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] < 1e-4


@given(seed=st.integers(0, 2**32 - 1))
@settings(max_examples=40, deadline=None)
def test_linearized_symmetrization_is_spd(seed):
    rng = np.random.default_rng(seed)
    mu = rng.uniform([0.45, 0.05, -0.17], [0.95, 0.45, 0.25])
    sigma = _covariance(rng)
    for surf in SURFACES:
        mu_s, sigma_s = surf.symmetrize_gaussian(mu, sigma, "linearized")
        assert is_spd(sigma_s)
        # "paper" is always symmetric (its (S + S^T)/2 step), but not always PD.
        _, sigma_paper = surf.symmetrize_gaussian(mu, sigma, "paper")
        np.testing.assert_array_equal(sigma_paper, sigma_paper.T)


def test_reflect_batch_matches_reflect():
    rng = np.random.default_rng(3)
    pts = _workspace_points(rng, 20).reshape(2, 10, 3)
    for surf in SURFACES:
        params = np.stack([surf.params, surf.params])
        np.testing.assert_allclose(type(surf).reflect_batch(params, pts), surf.reflect(pts), atol=1e-15)
    np.testing.assert_array_equal(PLANE.affine()[0], PLANE.householder()[0])


@pytest.mark.parametrize(
    "call, name",
    [
        (lambda: PLANE.symmetrize_gaussian([np.nan, 0, 0], np.eye(3)), "mu"),
        (lambda: PLANE.symmetrize_gaussian([0.0, 0.0], np.eye(3)), "mu"),
        (lambda: PLANE.symmetrize_gaussian(MU, np.eye(2)), "Sigma"),
        (lambda: PLANE.symmetrize_gaussian(MU, [[1, 2, 0], [0, 1, 0], [0, 0, 1]]), "Sigma"),
        (lambda: PLANE.symmetrize_gaussian(MU, -np.eye(3)), "Sigma"),
        (lambda: PLANE.symmetrize_gaussian(MU, np.eye(3), "exact"), "method"),
        (lambda: SPHERE.symmetrize_gaussian(SPHERE.center, np.eye(3)), "mu"),
        (lambda: CYLINDER.symmetrize_gaussian(CYLINDER.point + CYLINDER.axis, np.eye(3), "linearized"), "mu"),
        (lambda: SPHERE.symmetrize_gaussian(SPHERE.center + [0, 0, 2.5 * SPHERE.radius], np.eye(3)), "mu"),
        (lambda: SPHERE.jacobian(SPHERE.center), "points"),
        (lambda: CYLINDER.hessian(CYLINDER.point), "points"),
        (lambda: Plane([0.0, 0.0, 0.0], 1.0), "normal"),
    ],
)
def test_bad_inputs_raise_value_error_naming_the_argument(call, name):
    with pytest.raises(ValueError, match=name):
        call()

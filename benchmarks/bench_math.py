"""Math benchmark: ProMP speed against dfki-ric/movement_primitives, symmetrization
methods against a Monte-Carlo ground truth, and the estimator choices.

Run from the repository root::

    PYTHONPATH=/work/main .venv/bin/python benchmarks/bench_math.py

Needs ``benchmarks/requirements-bench.txt`` (movement_primitives) installed.
Timings are the best of several repeats (robust to other load on the
machine; the load average is printed) and the median in brackets.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

# Single-threaded BLAS for both libraries: the matrices are small, and BLAS
# threads spinning against other load on 2 cores make timings erratic.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from synthetic_demos import TRUE_PLANE, TRUE_SPHERE, TRUE_SURFACES, bimanual_demos  # noqa: E402

from symlearn_ros.estimation import (  # noqa: E402
    DEGREES_OF_FREEDOM,
    closest_point_to_lines,
    estimate_sphere,
    select_surface,
)
from symlearn_ros.gaussian import kl_gaussian, nearest_spd  # noqa: E402
from symlearn_ros.promp import ProMP  # noqa: E402
from symlearn_ros.surfaces import ComposedSymmetry, Plane, Surface  # noqa: E402
from symlearn_ros.symmetrize import DEFAULT_METHODS, symmetrize_promp  # noqa: E402

COMPOSED = ComposedSymmetry([Plane([0.0, 1.0, 0.0], 0.0), Plane([0.2, 1.0, 0.1], -0.05)])
SURFACES: dict[str, Surface] = {**TRUE_SURFACES, "composed": COMPOSED}
METHODS = ("paper", "exact", "linearized", "second_order", "sampled")


def timed(fn: Callable[[], object], repeat: int = 7, number: int = 1) -> tuple[float, float]:
    """Best and median seconds per call."""
    fn()
    runs = []
    for _ in range(repeat):
        start = time.perf_counter()
        for _ in range(number):
            fn()
        runs.append((time.perf_counter() - start) / number)
    return min(runs), float(np.median(runs))


def fmt_ms(t: tuple[float, float]) -> str:
    return f"{t[0] * 1e3:9.3f} ms [{t[1] * 1e3:8.3f}]"


# --------------------------------------------------------------- ProMP speed
def bench_promp() -> None:
    from movement_primitives.promp import ProMP as TheirProMP

    import movement_primitives

    rng = np.random.default_rng(0)
    demos = bimanual_demos(TRUE_PLANE, rng, n_demos=20, n_steps=100)[0]  # (20, 100, 3)
    t = np.linspace(0.0, 1.0, 100)
    ts = np.tile(t, (20, 1))
    ours = ProMP(10, 0.02)
    theirs = TheirProMP(n_dims=3, n_weights_per_dim=10)

    def their_regression() -> None:  # their per-demo least squares + ML moments (what our fit does)
        w = np.array([theirs.weights(t, y) for y in demos])
        theirs.from_weight_distribution(w.mean(axis=0), np.cov(w, rowvar=False, bias=True))

    print(f"## ProMP: ours vs movement_primitives {movement_primitives.__version__} (20 demos x 100 steps x 3 D, M = 10)")
    t_fit = timed(lambda: ours.fit(demos), repeat=15, number=10)
    t_imitate = timed(lambda: theirs.imitate(ts, demos), repeat=3)
    t_reg = timed(their_regression, repeat=7)
    ours.fit(demos)
    theirs.imitate(ts, demos)
    t_sample = timed(lambda: ours.sample(100, np.random.default_rng(1), 100), repeat=15, number=10)
    t_their_sample = timed(lambda: theirs.sample_trajectories(t, 100, np.random.default_rng(1)), repeat=7)
    print(f"{'operation':44s} {'ours best [median]':>24s} {'theirs best [median]':>24s} {'speed-up':>9s}")
    print(f"{'fit: ours fit vs their imitate (EM)':44s} {fmt_ms(t_fit)} {fmt_ms(t_imitate)} {t_imitate[0] / t_fit[0]:8.1f}x")
    print(f"{'fit: ours fit vs their weights() + moments':44s} {fmt_ms(t_fit)} {fmt_ms(t_reg)} {t_reg[0] / t_fit[0]:8.1f}x")
    print(f"{'sample 100 trajectories':44s} {fmt_ms(t_sample)} {fmt_ms(t_their_sample)} {t_their_sample[0] / t_sample[0]:8.1f}x")
    # Where our sampling time goes, and what a matmul instead of einsum would give.
    phi = ours.basis(ours.phases(100))
    w = ours.sample_weights(100, np.random.default_rng(1))
    t_draw = timed(lambda: ours.sample_weights(100, np.random.default_rng(1)), repeat=15, number=10)
    t_map = timed(lambda: ours.trajectory(w, 100), repeat=15, number=10)
    t_matmul = timed(lambda: np.swapaxes(w.reshape(100, 3, 10) @ phi.T, 1, 2), repeat=15, number=10)
    t_proj = timed(lambda: ours.project(demos), repeat=15, number=10)
    proj = np.linalg.solve(phi.T @ phi + ours.ridge * np.eye(10), phi.T)
    t_proj_mm = timed(lambda: np.swapaxes(proj @ demos, 1, 2).reshape(20, 30), repeat=15, number=10)
    t_marg = timed(lambda: ours.marginals(100), repeat=15, number=10)
    blocks = ours.cov_w.reshape(3, 10, 3, 10)
    t_marg_mm = timed(lambda: np.einsum("tm,amen,tn->tae", phi, blocks, phi, optimize=True), repeat=15, number=10)
    print("ProMP hot spots (current promp.py vs the same product with matmul / einsum(optimize=True)):")
    print(f"  sample_weights(100)                 {fmt_ms(t_draw)}")
    print(f"  trajectory(w (100, 30)) einsum      {fmt_ms(t_map)}   matmul {fmt_ms(t_matmul)}")
    print(f"  project(20 demos) einsum            {fmt_ms(t_proj)}   matmul {fmt_ms(t_proj_mm)}")
    print(f"  marginals(100) einsum               {fmt_ms(t_marg)}   optimize=True {fmt_ms(t_marg_mm)}")
    print(f"targets: fit >= 10x (measured {t_imitate[0] / t_fit[0]:.1f}x vs imitate), sample >= 5x (measured {t_their_sample[0] / t_sample[0]:.1f}x)")
    print()


# ------------------------------------------------------- symmetrization speed
def bench_symmetrize_speed(promp: ProMP) -> None:
    print("## symmetrize_promp time per call (N_t = 100, M = 10; target < 2 ms), best [median]")
    print(f"{'surface':10s}" + "".join(f"{m:>26s}" for m in METHODS))
    for name, surf in SURFACES.items():
        row = f"{name:10s}"
        for method in METHODS:
            if method == "exact" and name in ("sphere", "cylinder"):
                row += f"{'n/a (not affine)':>26s}"
                continue
            t = timed(lambda: symmetrize_promp(promp, surf, method, rng=np.random.default_rng(0)), repeat=15)
            row += f"{fmt_ms(t):>26s}"
        print(row)
    print()


# --------------------------------------------------- methods vs ground truth
def monte_carlo(promp: ProMP, surf: Surface, n: int = 200_000, chunk: int = 20_000, seed: int = 1):
    """Weight moments of 'reflect every step, project back' and per-step trajectory moments."""
    rng = np.random.default_rng(seed)
    psi = promp.basis(promp.phases(100))
    pinv = np.linalg.pinv(psi)
    s1 = np.zeros(promp.n_weights)
    s2 = np.zeros((promp.n_weights, promp.n_weights))
    t1 = np.zeros((100, 3))
    t2 = np.zeros((100, 3, 3))
    for _ in range(n // chunk):
        w = promp.sample_weights(chunk, rng).reshape(chunk, 3, promp.n_basis)
        traj = surf.reflect(np.swapaxes(w @ psi.T, 1, 2))
        ws = np.swapaxes(pinv @ traj, 1, 2).reshape(chunk, -1)
        s1 += ws.sum(axis=0)
        s2 += ws.T @ ws
        t1 += traj.sum(axis=0)
        t2 += np.einsum("nti,ntj->tij", traj, traj)
    mean_w, mean_t = s1 / n, t1 / n
    return mean_w, s2 / n - np.outer(mean_w, mean_w), mean_t, t2 / n - mean_t[:, :, None] * mean_t[:, None, :]


def bench_methods(label: str, promp: ProMP) -> None:
    print(f"## methods vs Monte-Carlo ground truth (200 000 samples) - {label}")
    print("   KL = KL(truth || method) in weight space [nats]; marginal errors vs the reflected sample trajectories:")
    print("   mean error max over steps [mm], covariance relative Frobenius error median / max over steps")
    print(f"{'surface':9s} {'method':13s} {'KL':>10s} {'mean err':>9s} {'cov err med':>12s} {'cov err max':>12s} {'min eig':>11s} {'PD':>4s}")
    for name, surf in SURFACES.items():
        mean_w, cov_w, mean_t, cov_t = monte_carlo(promp, surf)
        second = monte_carlo(promp, surf, seed=2)
        noise_kl = kl_gaussian(mean_w, cov_w, second[0], second[1])
        for method in METHODS:
            if method == "exact" and name in ("sphere", "cylinder"):
                continue
            sym = symmetrize_promp(promp, surf, method, rng=np.random.default_rng(3))
            eig = float(np.linalg.eigvalsh(sym.cov_w)[0])
            pd = eig > 0
            kl = f"{kl_gaussian(mean_w, cov_w, sym.mean_w, sym.cov_w):10.4f}" if pd else f"{'n/a':>10s}"
            mu, sigma = sym.marginals()
            rel = np.linalg.norm(sigma - cov_t, axis=(1, 2)) / np.linalg.norm(cov_t, axis=(1, 2))
            err = np.abs(mu - mean_t).max() * 1e3
            print(f"{name:9s} {method:13s} {kl} {err:9.3f} {np.median(rel):12.4f} {rel.max():12.4f} {eig:11.3e} {'yes' if pd else 'no':>4s}")
        clipped = nearest_spd(symmetrize_promp(promp, surf, "paper").cov_w, min_eig=promp.min_variance)
        kl_clip = kl_gaussian(mean_w, cov_w, symmetrize_promp(promp, surf, "paper").mean_w, clipped)
        print(f"{name:9s} {'paper+clip':13s} {kl_clip:10.4f}   (paper cov_w with eigenvalues clipped at min_variance)")
        print(f"{name:9s} {'(MC vs MC)':13s} {noise_kl:10.4f}   (sampling noise of the ground truth itself)")
    print()


# --------------------------------------------------------- eq. (5) definiteness
def bench_paper_definiteness() -> None:
    print("## eq. (5) weight covariance ('paper') for a plane: 30-weight ProMPs fitted to 20 demos")
    print(f"{'demos':40s} {'paper min eig':>14s} {'paper max eig':>14s} {'exact max eig':>14s} {'marg err med':>13s} {'marg err max':>13s}")
    rng = np.random.default_rng(0)
    base = ProMP(10, 0.02)
    w = rng.multivariate_normal(rng.normal(size=30), np.diag(rng.uniform(0.01, 0.05, 30) ** 2), size=20)
    cases = {
        "workspace demos, 5 mm white noise": bimanual_demos(TRUE_PLANE, rng, n_demos=20)[0],
        "workspace demos, 5 mm smooth deviations": bimanual_demos(TRUE_PLANE, rng, n_demos=20, noise=0.0005, wobble=0.005)[0],
        "random weights (tests/test_promp.py style)": base.trajectory(w, 100),
        "white N(0, 1) samples per step": rng.normal(size=(20, 100, 3)),
    }
    for label, demos in cases.items():
        promp = ProMP(10, 0.02).fit(demos)
        paper = symmetrize_promp(promp, TRUE_PLANE, "paper")
        exact = symmetrize_promp(promp, TRUE_PLANE, "exact")
        mu, sigma = promp.marginals()
        _, sigma_s = TRUE_PLANE.symmetrize_gaussian(mu, sigma)
        rel = np.linalg.norm(paper.marginals()[1] - sigma_s, axis=(1, 2)) / np.linalg.norm(sigma_s, axis=(1, 2))
        eig = np.linalg.eigvalsh(paper.cov_w)
        print(
            f"{label:40s} {eig[0]:14.4g} {eig[-1]:14.4g} {np.linalg.eigvalsh(exact.cov_w)[-1]:14.4g} "
            f"{np.median(rel):13.4f} {rel.max():13.4f}"
        )
    print()


# ------------------------------------------------------------- estimators
def bench_estimators() -> None:
    print("## sphere estimator choices (true sphere r = 0.9 m, 8 demos, 20 seeds), error = estimate - truth, mean +- std")
    rows: dict[str, list[float]] = {k: [] for k in ("paper_true", "mean_true", "paper_est", "mean_est", "all_lines", "mean_lines")}
    for seed in range(20):
        left, right = bimanual_demos(TRUE_SPHERE, np.random.default_rng(seed), n_demos=8, noise=0.005)
        sphere, _ = estimate_sphere(left, right)
        mid = 0.5 * (left.mean(axis=0) + right.mean(axis=0))
        r = TRUE_SPHERE.radius
        rows["paper_true"].append(np.linalg.norm(mid.mean(axis=0) - TRUE_SPHERE.center) - r)
        rows["mean_true"].append(np.linalg.norm(mid - TRUE_SPHERE.center, axis=1).mean() - r)
        rows["paper_est"].append(np.linalg.norm(mid.mean(axis=0) - sphere.center) - r)
        rows["mean_est"].append(sphere.radius - r)
        flat_l, flat_r = left.reshape(-1, 3), right.reshape(-1, 3)
        centre_all = closest_point_to_lines(0.5 * (flat_l + flat_r), flat_l - flat_r, "sphere centre")
        rows["all_lines"].append(np.linalg.norm(centre_all - TRUE_SPHERE.center))
        rows["mean_lines"].append(np.linalg.norm(sphere.center - TRUE_SPHERE.center))
    mm = {k: (1e3 * np.mean(v), 1e3 * np.std(v)) for k, v in rows.items()}
    print("radius [mm]                        with the true centre      with the estimated centre")
    print(f"  paper: |C - centroid(midpoints)|  {mm['paper_true'][0]:+7.2f} +- {mm['paper_true'][1]:5.2f}          {mm['paper_est'][0]:+7.2f} +- {mm['paper_est'][1]:5.2f}")
    print(f"  ours:  mean |C - midpoint|        {mm['mean_true'][0]:+7.2f} +- {mm['mean_true'][1]:5.2f}          {mm['mean_est'][0]:+7.2f} +- {mm['mean_est'][1]:5.2f}")
    print("centre error |C - C_true| [mm] at 5 mm white noise:")
    print(f"  lines of every demo and step (eq. 7 literally)   {mm['all_lines'][0]:7.2f} +- {mm['all_lines'][1]:5.2f}")
    print(f"  lines of the mean trajectories (ours)            {mm['mean_lines'][0]:7.2f} +- {mm['mean_lines'][1]:5.2f}")
    print()


def bench_selection(n_seeds: int = 25) -> None:
    print(f"## select_surface: true kind chosen out of {3 * n_seeds} tasks (plane/sphere/cylinder x {n_seeds} seeds, 8 demos)")
    margins = (1.0, 1.5, 2.0, 3.0)
    print(f"{'demos / ProMP':58s}" + "".join(f"{'parsimony ' + str(m):>16s}" for m in margins))
    cases = [
        ("5 mm smooth deviations, min_variance 1e-6", dict(noise=0.0005, wobble=0.005), 1e-6),
        ("5 mm smooth deviations, min_variance 1e-4", dict(noise=0.0005, wobble=0.005), 1e-4),
        ("5 mm white noise,       min_variance 1e-6", dict(noise=0.005), 1e-6),
    ]
    for label, noise, floor in cases:
        hits = dict.fromkeys(margins, 0)
        for seed in range(n_seeds):
            for kind, surf in TRUE_SURFACES.items():
                left, right = bimanual_demos(surf, np.random.default_rng(1000 + seed), n_demos=8, **noise)
                p1 = ProMP(10, 0.02, min_variance=floor).fit(left)
                p2 = ProMP(10, 0.02, min_variance=floor).fit(right)
                kls = select_surface(p1, p2, left=left, right=right).kls
                best = min(kls.values())
                for m in margins:
                    chosen = min((k for k in kls if kls[k] <= m * best), key=lambda k: (DEGREES_OF_FREEDOM[k], kls[k]))
                    hits[m] += chosen == kind
        print(f"{label:58s}" + "".join(f"{f'{hits[m]}/{3 * n_seeds}':>16s}" for m in margins))
    print()


def main() -> None:
    load = os.getloadavg()
    print(f"# bench_math  numpy {np.__version__}  cores {os.cpu_count()}  load average {load[0]:.1f} {load[1]:.1f} {load[2]:.1f}")
    print(f"# DEFAULT_METHODS = {DEFAULT_METHODS}")
    print()
    bench_promp()
    white = ProMP(10, 0.02).fit(bimanual_demos(TRUE_PLANE, np.random.default_rng(0), n_demos=8)[0])
    smooth = ProMP(10, 0.02).fit(bimanual_demos(TRUE_PLANE, np.random.default_rng(0), n_demos=8, noise=0.0005, wobble=0.005)[0])
    bench_symmetrize_speed(white)
    bench_methods("ProMP of 8 workspace demos, 5 mm white noise", white)
    bench_methods("ProMP of 8 workspace demos, 5 mm smooth deviations", smooth)
    bench_paper_definiteness()
    bench_estimators()
    bench_selection()


if __name__ == "__main__":
    main()

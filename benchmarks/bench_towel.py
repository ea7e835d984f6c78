"""Towel scene benchmark: cloth step cost, render and reward latency, fold rollout time.

Also scores the reference fold and two sets of perturbed scripted folds (a
teacher's "roughly symmetric, not perfect" demonstrations and a wider,
exploration-like spread) to show where the reward's shape and wrinkle terms
land against the paper's Table II, and saves a start / mid-fold / end strip
(colour and depth) of the reference fold to /tmp/towel_strip.png.

Run: ``PYTHONPATH=/work/main .venv/bin/python benchmarks/bench_towel.py``
"""

from __future__ import annotations

import time

import numpy as np

from sim_bridge.camera import KINECT_DEPTH_NOISE, KINECT_DROPOUT, VirtualKinect
from sim_bridge.towel_scene import TowelScene, reference_fold_path
from symlearn_ros.perception.towel_reward import segment_towel, towel_reward

DURATION = 4.0  # s of motion
SETTLE = 1.0  # s after opening the grippers
N_PATH = 200  # samples per gripper path
STRIP_PATH = "/tmp/towel_strip.png"
NOISY = {"depth_noise": KINECT_DEPTH_NOISE, "dropout": KINECT_DROPOUT}


def timed(fn, repeat: int) -> tuple[float, object]:
    """Median wall time [s] of ``repeat`` calls and the last result."""
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), out


def perturbed_paths(rng: np.random.Generator, spread: float) -> tuple[np.ndarray, np.ndarray]:
    """A reference fold with random lift, lay-down point and per-arm offsets (``spread`` scales them)."""
    left, right = reference_fold_path(N_PATH, lift_height=float(np.clip(rng.normal(0.14, 0.04 * spread), 0.04, 0.3)),
                                      lay_offset=float(rng.normal(-0.02, 0.03 * spread)))
    bump = np.sin(np.linspace(0.0, np.pi, N_PATH))[:, None]  # zero at grasp, largest mid-way
    for path in (left, right):
        path += bump * rng.normal(0.0, [0.02 * spread, 0.012 * spread, 0.015 * spread])
        path[-1, :2] += rng.normal(0.0, 0.01 * spread, size=2)
    return left, right


def score_spread(label: str, spread: float, n: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    scene = TowelScene(np.random.default_rng(seed + 1),
                       camera=VirtualKinect(rng=np.random.default_rng(seed + 2), **NOISY))
    totals, slips = [], 0
    for _ in range(n):
        res = scene.run_fold(*perturbed_paths(rng, spread), DURATION, SETTLE)
        slips += int(not res.grasped.all())
        totals.append(towel_reward(res.rgb, res.depth, scene.camera.K, np.zeros((1, 14)))[0])
    t = np.array(totals)
    print(f"  {label:<34s} shape+wrinkle {t.mean():6.2f} ± {t.std():4.2f}  "
          f"(min {t.min():6.2f}, max {t.max():6.2f}, {slips}/{n} grips slipped)")


def save_strip(res, times: tuple[float, ...]) -> None:
    """Colour (top) and depth (bottom) at ``times``, cropped around the towel."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    frames = [res.snapshots[t] for t in times[:-1]] + [(res.rgb, res.depth)]
    towel = np.any([segment_towel(rgb) for rgb, _ in frames], axis=0)
    rows, cols = np.flatnonzero(towel.any(axis=1)), np.flatnonzero(towel.any(axis=0))
    crop = np.s_[max(rows[0] - 40, 0):rows[-1] + 40, max(cols[0] - 40, 0):cols[-1] + 40]
    fig, axes = plt.subplots(2, len(frames), figsize=(4.6 * len(frames), 7.0))
    for col, ((rgb, depth), t) in enumerate(zip(frames, times)):
        axes[0, col].imshow(rgb[crop])
        axes[0, col].set_title(f"t = {t:.1f} s")
        d = depth[crop]
        lo, hi = np.nanpercentile(d, [0.5, 99.5])
        im = axes[1, col].imshow(d, cmap="viridis_r", vmin=lo, vmax=hi)
        fig.colorbar(im, ax=axes[1, col], orientation="horizontal", fraction=0.05, label="depth [m]")
        for ax in axes[:, col]:
            ax.set_xticks([])
            ax.set_yticks([])
    fig.suptitle("Reference fold seen by the roof Kinect: colour (top), depth (bottom, white = NaN)")
    fig.savefig(STRIP_PATH, dpi=80)
    plt.close(fig)


def main() -> None:
    scene = TowelScene(np.random.default_rng(0))
    left, right = reference_fold_path(N_PATH, scene.towel.config)
    dt = scene.control_dt
    n_sub = int(np.ceil(dt / scene.towel.config.substep - 1e-9))
    print(f"towel: {scene.towel.positions.shape[0]} particles, {scene.towel.triangles.shape[0]} triangles; "
          f"control step {dt * 1e3:.0f} ms = {n_sub} substeps")

    # Cloth step cost: held flat (little contact work) and over a whole fold.
    scene.reset()
    corners = scene.towel.positions[scene.towel.corner_indices]
    t_flat, _ = timed(lambda: scene.step(corners[0], corners[1]), 200)
    t0 = time.perf_counter()
    res = scene.run_fold(left, right, DURATION, SETTLE, snapshot_times=(0.0, 2.6))
    t_fold = time.perf_counter() - t0
    sim_time = DURATION + SETTLE
    n_steps = round(sim_time / dt)
    print(f"cloth step: {t_flat * 1e3:.2f} ms/step resting; "
          f"{t_fold / n_steps * 1e3:.2f} ms/step over a fold (incl. 3 renders) -> real-time factor "
          f"{sim_time / t_fold:.1f}")
    print(f"scripted fold rollout ({DURATION:.0f} s motion + {SETTLE:.0f} s settle = {sim_time:.0f} s sim): "
          f"{t_fold:.2f} s wall")

    # Render and reward latency per 640x480 frame, folded towel (noisy camera).
    noisy = TowelScene(np.random.default_rng(0), camera=VirtualKinect(rng=np.random.default_rng(1), **NOISY))
    noisy.run_fold(left, right, DURATION, SETTLE)
    acc = np.zeros((N_PATH, 14))
    t_render, (rgb, depth) = timed(noisy.render, 30)
    t_reward, (total, terms) = timed(lambda: towel_reward(rgb, depth, noisy.camera.K, acc), 30)
    t_segment, _ = timed(lambda: segment_towel(rgb), 30)
    t_clean, _ = timed(scene.render, 30)
    both = (t_render + t_reward) * 1e3
    print(f"render: {t_render * 1e3:.2f} ms/frame with sensor noise ({t_clean * 1e3:.2f} ms without); "
          f"reward: {t_reward * 1e3:.2f} ms/frame "
          f"(segmentation {t_segment * 1e3:.2f} ms); together {both:.2f} ms "
          f"(target < 20 ms: {'met' if both < 20 else f'missed by {both - 20:.2f} ms'})")

    # Reward figures (shape + wrinkle; R_acc needs the arms' joint accelerations).
    print("reward (noisy Kinect; R_acc excluded, it needs the arm's IK):")
    print(f"  reference fold: shape {terms['shape']:.3f}, wrinkle {terms['wrinkle']:.3f}")
    flat = TowelScene(np.random.default_rng(0), camera=VirtualKinect(rng=np.random.default_rng(1), **NOISY))
    _, flat_terms = towel_reward(*flat.render(), flat.camera.K, acc)
    print(f"  flat, unfolded towel: shape {flat_terms['shape']:.3f}, wrinkle {flat_terms['wrinkle']:.3f}")
    score_spread("teacher-like demos (spread 1)", 1.0, 12, seed=10)
    score_spread("exploration-like (spread 2.5)", 2.5, 12, seed=20)

    save_strip(res, (0.0, 2.6, sim_time))
    print(f"strip saved to {STRIP_PATH}")


if __name__ == "__main__":
    main()

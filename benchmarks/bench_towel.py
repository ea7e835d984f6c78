"""Towel scene benchmark: cloth, render and reward costs; scored rollouts; robot execution of the fold.

Prints

- the cloth step cost, the render and reward latency per frame;
- the wall time per rollout of :meth:`symlearn_ros.experiments.towel_task.TowelTask.evaluate`
  (IK, references, cloth fold, images, reward; target well under 1.5 s);
- the rewards (R_acc included) of the reference fold, of the flat towel, of
  a teacher's demonstrations (``demonstration_fold_paths``, spread 1) and of
  wider, exploration-like folds (spread 2.5), against the paper's Table II
  (first policy -4.8 ± 2.7 / -6.8 ± 3.0, converged -1.2 to -1.5);
- the reference fold executed by the robot: IK, computed torque at 500 Hz in
  :class:`sim_bridge.dynamics.DualArmSim` (1 ms physics steps, as the
  simulated world runs it): gripper tracking error against the reference's
  forward kinematics (target < 5 mm RMS), saturated control steps (target
  none), peak shoulder torque, R_acc from the recorded acceleration commands
  against the reference's, and the reward of the towel folded by the
  executed grippers against the one folded by the reference;

and saves a start / mid-fold / end strip (colour and depth) of the reference
fold to /tmp/towel_strip.png.

Run: ``PYTHONPATH=/work/main .venv/bin/python benchmarks/bench_towel.py``
"""

from __future__ import annotations

import os
import time

import numpy as np

from sim_bridge.camera import KINECT_DEPTH_NOISE, KINECT_DROPOUT, VirtualKinect
from sim_bridge.dynamics import DualArmSim
from sim_bridge.towel_scene import TowelScene, reference_fold_path
from symlearn_ros.experiments import towel_task
from symlearn_ros.experiments.towel_task import TowelTask
from symlearn_ros.perception.towel_reward import segment_towel, towel_reward
from symlearn_ros.robot.computed_torque import ComputedTorqueController
from symlearn_ros.robot.model import ARMS

DURATION = towel_task.DURATION
SETTLE = towel_task.SETTLE_TIME
CONTROL_DT = 0.002  # 500 Hz computed-torque control
PHYSICS_DT = 0.001  # arm dynamics step
HOLD = 0.5  # s of control after the motion ends
STRIP_PATH = "/tmp/towel_strip.png"
STRIP_TIMES = (0.0, 2.6, DURATION + SETTLE)
NOISY = {"depth_noise": KINECT_DEPTH_NOISE, "dropout": KINECT_DROPOUT}


def timed(fn, repeat: int) -> tuple[float, object]:
    """Median wall time [s] of ``repeat`` calls and the last result."""
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), out


def terms_text(rollout: towel_task.TowelRollout) -> str:
    return ", ".join(f"{name} {value:.3f}" for name, value in rollout.terms.items())


def score_spread(task: TowelTask, label: str, spread: float, n: int, seed: int) -> None:
    """Mean ± std of ``n`` scored demonstration-like folds drawn with ``spread``."""
    left, right = towel_task.demos(n, np.random.default_rng(seed), spread=spread)
    rollouts = [task.evaluate(left[i], right[i], seed * 1000 + i) for i in range(n)]
    totals = np.array([r.reward for r in rollouts])
    done = [r for r in rollouts if r.ok]
    slips = sum(int(not r.grasped.all()) for r in done)
    acc = np.mean([r.terms["acc"] for r in done])
    print(f"  {label:<30s} {totals.mean():6.2f} ± {totals.std():4.2f}  (min {totals.min():6.2f}, "
          f"max {totals.max():6.2f}; mean R_acc {acc:5.2f}; {slips}/{n} grips slipped, "
          f"{n - len(done)}/{n} failed)")
    for r in rollouts:
        if not r.ok:
            print(f"      failed: {r.failure}")


def execute(task: TowelTask, references: dict) -> dict:
    """Computed-torque execution of both arms' references in DualArmSim.

    Returns the gripper paths at the cloth times (n, 3) per arm, the
    commanded accelerations at the rollout's sample times (n_steps, 14), the
    per-control-step gripper errors against the reference's FK [m] per arm,
    the fraction of saturated control steps, the peak |tau_s1| [N·m] and the
    wall time [s].
    """
    model = task.model
    sim = DualArmSim(model)
    sim.reset(*(references[arm].evaluate(0.0)[0] for arm in ARMS))
    controllers = {arm: ComputedTorqueController(model, arm, references[arm]) for arm in ARMS}
    effort = {arm: model.config(arm).effort_limit for arm in ARMS}
    substeps = round(CONTROL_DT / PHYSICS_DT)
    per_cloth = round(towel_task.CLOTH_DT / CONTROL_DT)
    n_control = round((DURATION + HOLD) / CONTROL_DT)
    errors = {arm: np.empty(n_control) for arm in ARMS}
    grippers = {arm: [model.fk(arm, sim.arm_state(arm)[0])[0]] for arm in ARMS}
    saturated, s1 = 0, 0.0
    t0 = time.perf_counter()
    for k in range(n_control):
        t = k * CONTROL_DT
        tau = {arm: controllers[arm].command(t, *sim.arm_state(arm)) for arm in ARMS}
        for _ in range(substeps):
            sim.step(tau["left"], tau["right"], PHYSICS_DT)
        saturated += int(any(np.any(np.abs(tau[arm]) >= effort[arm]) for arm in ARMS))
        s1 = max(s1, *(abs(tau[arm][1]) for arm in ARMS))
        t_next = (k + 1) * CONTROL_DT
        for arm in ARMS:
            actual = model.fk(arm, sim.arm_state(arm)[0])[0]
            errors[arm][k] = np.linalg.norm(actual - model.fk(arm, references[arm].evaluate(t_next)[0])[0])
            if (k + 1) % per_cloth == 0 and t_next <= DURATION + 1e-9:
                grippers[arm].append(actual)
    wall = time.perf_counter() - t0
    # a_cmd at the rollout's sample times: the first command at or after each (as the arm executor records).
    ticks = np.ceil(np.arange(task.n_steps) * task.dt / CONTROL_DT - 1e-9).astype(int)
    acc = np.hstack([controllers[arm].acceleration_commands[ticks] for arm in ARMS])
    return {"grippers": (np.array(grippers["left"]), np.array(grippers["right"])), "acc": acc,
            "errors": errors, "saturated": saturated / n_control, "s1": s1, "wall": wall}


def bench_robot_execution(task: TowelTask, seed: int) -> None:
    print(f"robot execution of the reference fold: IK + computed torque at {1 / CONTROL_DT:.0f} Hz "
          f"(physics {PHYSICS_DT * 1e3:.0f} ms), {DURATION:.0f} s + {HOLD} s hold")
    left, right = reference_fold_path(task.n_steps, task.towel)
    references = {arm: task.plan(arm, path) for arm, path in zip(ARMS, (left, right))}
    for arm in ARMS:
        vel, _, acc, _ = references[arm].peaks()
        print(f"  {arm:5s} reference peaks: |dq| {vel.max():.3f} rad/s, |ddq| {acc.max():.3f} rad/s^2")
    run = execute(task, references)
    for arm in ARMS:
        e = run["errors"][arm]
        print(f"  {arm:5s} gripper tracking error: RMS {np.sqrt(np.mean(e**2)) * 1e3:.3f} mm, "
              f"max {e.max() * 1e3:.3f} mm (target < 5 mm RMS)")
    print(f"  saturated control steps: {100 * run['saturated']:.1f} % (target 0); "
          f"peak |tau_s1| {run['s1']:.1f} N m of 50; loop wall time {run['wall']:.2f} s")
    reference_acc = task.joint_accelerations(references)
    print(f"  mean(ddq^2): reference {np.mean(reference_acc**2):.4f}, executed a_cmd "
          f"{np.mean(run['acc']**2):.4f} rad^2/s^4")
    planned = task.gripper_paths(references)
    by_reference = task.score(*planned, reference_acc, seed)
    executed = task.score(*run["grippers"], run["acc"], seed)
    gap = max(np.abs(a - b).max() for a, b in zip(run["grippers"], planned))
    print(f"  towel folded by the reference's FK: {by_reference.reward:.3f} ({terms_text(by_reference)})")
    print(f"  towel folded by the executed grippers: {executed.reward:.3f} ({terms_text(executed)}); "
          f"largest gripper gap to the reference's FK {gap * 1e3:.2f} mm")


def save_strip(fold, times: tuple[float, ...]) -> None:
    """Colour (top) and depth (bottom) at ``times``, cropped around the towel."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    frames = [fold.snapshots[t] for t in times[:-1]] + [(fold.rgb, fold.depth)]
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
    fig.suptitle("Reference fold by the robot, seen by the roof Kinect: colour (top), depth (bottom, white = NaN)")
    fig.savefig(STRIP_PATH, dpi=80)
    plt.close(fig)


def main() -> None:
    load = os.getloadavg()
    print(f"(load average {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} on {os.cpu_count()} cores; "
          "timings are wall clock)")
    task = TowelTask()
    cfg = task.towel
    scene = TowelScene(np.random.default_rng(0), cfg)
    left, right = reference_fold_path(task.n_steps, cfg)
    dt = scene.control_dt
    n_sub = int(np.ceil(dt / cfg.substep - 1e-9))
    print(f"towel: {cfg.size_x:.2f} x {cfg.size_y:.2f} m, near edge at x = {cfg.near_edge_x:.2f} m; "
          f"{scene.towel.positions.shape[0]} particles, {scene.towel.triangles.shape[0]} triangles; "
          f"control step {dt * 1e3:.0f} ms = {n_sub} substeps")

    # Cloth step cost: held flat (little contact work) and over a whole fold.
    scene.reset()
    corners = scene.towel.positions[scene.towel.corner_indices]
    t_flat, _ = timed(lambda: scene.step(corners[0], corners[1]), 200)
    t0 = time.perf_counter()
    scene.run_fold(left, right, DURATION, SETTLE)
    t_fold = time.perf_counter() - t0
    sim_time = DURATION + SETTLE
    print(f"cloth step: {t_flat * 1e3:.2f} ms/step resting; {t_fold / round(sim_time / dt) * 1e3:.2f} ms/step "
          f"over a fold (incl. 1 render) -> real-time factor {sim_time / t_fold:.1f}")

    # Render and reward latency per 640x480 frame, folded towel (noisy camera).
    noisy = TowelScene(np.random.default_rng(0), cfg, camera=VirtualKinect(rng=np.random.default_rng(1), **NOISY))
    noisy.run_fold(left, right, DURATION, SETTLE)
    acc = np.zeros((task.n_steps, 14))
    t_render, (rgb, depth) = timed(noisy.render, 30)
    t_reward, _ = timed(lambda: towel_reward(rgb, depth, noisy.camera.K, acc), 30)
    t_segment, _ = timed(lambda: segment_towel(rgb), 30)
    t_clean, _ = timed(scene.render, 30)
    both = (t_render + t_reward) * 1e3
    print(f"render: {t_render * 1e3:.2f} ms/frame with sensor noise ({t_clean * 1e3:.2f} ms without); "
          f"reward: {t_reward * 1e3:.2f} ms/frame "
          f"(segmentation {t_segment * 1e3:.2f} ms); together {both:.2f} ms "
          f"(target < 20 ms: {'met' if both < 20 else f'missed by {both - 20:.2f} ms'})")

    # One scored rollout, as the learner's reward would be computed without ROS.
    t_eval, reference = timed(lambda: task.evaluate(left, right, 0), 5)
    t_plan, references = timed(lambda: {arm: task.plan(arm, p) for arm, p in zip(ARMS, (left, right))}, 5)
    t_kin, _ = timed(lambda: (task.gripper_paths(references), task.joint_accelerations(references)), 5)
    print(f"towel_task.evaluate: {t_eval:.3f} s per rollout (median of 5; IK + references "
          f"{t_plan * 1e3:.0f} ms, reference FK and accelerations {t_kin * 1e3:.0f} ms, the rest cloth, "
          f"images and reward; target well under 1.5 s)")

    print(f"rewards (noisy Kinect, R_acc from the arms' joint references; failed rollout "
          f"{towel_task.FAILURE_REWARD}):")
    print(f"  reference fold: {reference.reward:.3f} ({terms_text(reference)})")
    flat = TowelScene(np.random.default_rng(0), cfg, camera=VirtualKinect(rng=np.random.default_rng(1), **NOISY))
    _, flat_terms = towel_reward(*flat.render(), flat.camera.K, acc)
    print(f"  flat, unfolded towel (no motion): shape {flat_terms['shape']:.3f}, wrinkle {flat_terms['wrinkle']:.3f}")
    score_spread(task, "teacher-like demos (spread 1)", 1.0, 24, seed=10)
    score_spread(task, "exploration-like (spread 2.5)", 2.5, 12, seed=20)

    bench_robot_execution(task, seed=0)

    save_strip(task.evaluate(left, right, 0, snapshot_times=STRIP_TIMES[:-1]).fold, STRIP_TIMES)
    print(f"strip saved to {STRIP_PATH}")


if __name__ == "__main__":
    main()

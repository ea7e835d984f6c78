"""ArmRolloutExecutor: hold, approach, track, outcome — closed loop in DualArmSim."""

import numpy as np
import pytest

from sim_bridge.dynamics import DualArmSim
from symlearn_ros.nodes.common import MotionClock
from symlearn_ros.robot.model import DualArmModel
from symlearn_ros.robot.rollout_execution import ArmRolloutExecutor, StartTooSoon

DT_CONTROL = 0.002


@pytest.fixture(scope="module")
def model():
    return DualArmModel()


def _paths(n=121):
    u = np.linspace(0.0, 1.0, n)[:, None]
    s = u**3 * (10 - 15 * u + 6 * u**2)  # rest to rest, like a demonstration
    left = (
        np.array([0.55, 0.22, -0.05])
        + s * np.array([0.15, 0.05, 0.10])
        + 0.03 * np.sin(np.pi * s) * np.array([0, 1, 0])
    )
    right = left * np.array([1.0, -1.0, 1.0])
    return left, right


def _run(model, sim, execs, t_end):
    t = sim.time
    taus = {}
    while t < t_end:
        for arm, ex in execs.items():
            q, dq = sim.arm_state(arm)
            taus[arm] = ex.command(t, q, dq)
        sim.step(taus["left"], taus["right"], DT_CONTROL)
        t = sim.time
    return t


def test_both_arms_track_a_rollout_from_a_common_start(model):
    sim = DualArmSim(model)
    execs = {arm: ArmRolloutExecutor(model, arm) for arm in ("left", "right")}
    _run(model, sim, execs, 0.2)  # hold
    left, right = _paths()
    start = sim.time + 1.0
    for arm, path in (("left", left), ("right", right)):
        q, _ = sim.arm_state(arm)
        execs[arm].begin(execs[arm].plan(path, 0.025, start, sim.time, q))
        assert execs[arm].start_time == pytest.approx(start)
    _run(model, sim, execs, execs["left"].end_time + 0.01)
    for arm, path in (("left", left), ("right", right)):
        assert execs[arm].done
        out = execs[arm].outcome()
        assert out.executed.shape == path.shape and out.joint_accelerations.shape == (path.shape[0], 7)
        assert out.rms_error < 2e-3, f"{arm} RMS tracking error {out.rms_error * 1e3:.2f} mm"
        assert not execs[arm].active


def test_hold_keeps_the_arm_still_and_relatches_after_a_jump(model):
    sim = DualArmSim(model)
    execs = {arm: ArmRolloutExecutor(model, arm) for arm in ("left", "right")}
    q0 = sim.q
    _run(model, sim, execs, 0.5)
    assert np.max(np.abs(sim.q - q0)) < 1e-3
    # Teleport the arms (a simulator reset): the hold follows instead of yanking back.
    q_new = q0 + 0.2
    sim.reset(q_new[:7], q_new[7:])
    _run(model, sim, execs, 0.5)
    assert np.max(np.abs(sim.q - q_new)) < 1e-3


def test_bad_rollouts_are_rejected_and_the_arm_keeps_holding(model):
    ex = ArmRolloutExecutor(model, "left")
    q = model.config("left").home
    left, _ = _paths()
    with pytest.raises(StartTooSoon, match="future"):  # a later start may work: its own kind
        ex.begin(ex.plan(left, 0.025, 0.0, 0.0, q))
    far = left.copy()
    far[10] = [3.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="point 10 .* outside the configured workspace"):
        ex.begin(ex.plan(far, 0.025, 2.0, 0.0, q))
    with pytest.raises(StartTooSoon, match="too fast"):
        ex.begin(ex.plan(left + [0.0, 0.0, 0.25], 0.025, 0.2, 0.0, q))
    fast = left.copy()
    with pytest.raises(ValueError, match="limit") as refused:
        ex.begin(ex.plan(fast, 0.0005, 1.0, 0.0, q))  # the whole path in 60 ms
    assert not isinstance(refused.value, StartTooSoon)  # the path itself: refused for good
    nan = left.copy()
    nan[3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        ex.begin(ex.plan(nan, 0.025, 1.0, 0.0, q))
    assert not ex.active


def test_a_reset_during_a_rollout_aborts_it_and_the_arm_holds_where_it_was_put(model):
    sim = DualArmSim(model)
    ex = ArmRolloutExecutor(model, "left")
    left, _ = _paths()
    q, _ = sim.arm_state("left")
    ex.begin(ex.plan(left, 0.025, 1.0, 0.0, q))
    t = 0.0
    while t < 1.5:  # into the tracking phase
        q, dq = sim.arm_state("left")
        sim.step(ex.command(t, q, dq), np.zeros(7), DT_CONTROL)
        t += DT_CONTROL
    q_new = model.config("left").home + 0.1
    sim.reset(q_new, None)  # teleport, as /sim_bridge/reset does
    for _ in range(300):
        q, dq = sim.arm_state("left")
        sim.step(ex.command(t, q, dq), np.zeros(7), DT_CONTROL)
        t += DT_CONTROL
    assert not ex.active and "reset" in ex.failure
    assert np.max(np.abs(sim.arm_state("left")[0] - q_new)) < 1e-3


def test_an_approach_planned_from_the_hold_point_commands_exactly_the_hold_until_it_begins(model):
    # What makes a rollout after a reset repeat step for step: whenever the goal arrives (wall time), the plan
    # made from the hold point at the goal's motion start is the same, and before that instant it commands
    # the very torques the hold does, so the step at which it was switched in changes nothing.
    sim = DualArmSim(model)
    core, reference = ArmRolloutExecutor(model, "left"), ArmRolloutExecutor(model, "left")
    _run(model, sim, {"left": core, "right": ArmRolloutExecutor(model, "right")}, 0.1)
    hold = core.hold_position
    assert hold is not None
    q, dq = sim.arm_state("left")
    motion_start = sim.time + 0.3
    left, _ = _paths()
    plan = core.plan(left, 0.025, motion_start + 2.0, motion_start, hold)
    again = core.plan(left, 0.025, motion_start + 2.0, motion_start, hold)
    np.testing.assert_array_equal(
        plan.approach.reference.evaluate(motion_start + 0.2)[0],
        again.approach.reference.evaluate(motion_start + 0.2)[0],
    )
    reference.command(sim.time - DT_CONTROL, hold, np.zeros(7))  # latches the same hold point
    tau_hold = reference.command(sim.time, q, dq)
    core.begin(plan)
    assert core.hold_position is None and core.active
    np.testing.assert_array_equal(core.command(sim.time, q, dq), tau_hold)


def _torques_after_the_last_point(model, read_outcome_after: int, n_steps: int = 400) -> np.ndarray:
    """Left-arm torques (n_steps, 7) from the rollout's last point on, its outcome read that many steps later."""
    sim = DualArmSim(model)
    ex = ArmRolloutExecutor(model, "left")
    left, _ = _paths()
    q, _ = sim.arm_state("left")
    ex.begin(ex.plan(left, 0.025, sim.time + 1.0, sim.time, q))
    gravity_right = model.gravity("right", sim.arm_state("right")[0])
    torques = []
    while len(torques) < n_steps:
        tau = ex.command(sim.time, *sim.arm_state("left"))
        if ex.done or torques:
            torques.append(tau)
            if len(torques) == read_outcome_after + 1:
                ex.outcome()
        sim.step(tau, gravity_right, DT_CONTROL)
    assert not ex.active
    return np.array(torques)


def test_the_motion_after_the_last_point_does_not_depend_on_when_the_outcome_is_read(model):
    # The executor node reads the outcome from its action thread, some wall time after the last point;
    # a lockstep run repeats step for step only if the arm comes to rest the same way whenever that is.
    np.testing.assert_array_equal(_torques_after_the_last_point(model, 0), _torques_after_the_last_point(model, 150))


def _torques_on_a_motion_clock(model, origin_ns: int) -> np.ndarray:
    """Left-arm torques (N, 7) of a rollout whose motion starts 0.12 s after ``origin_ns``, on the executor
    node's MotionClock (times counted from the motion start, re-based while holding)."""
    sim, ex, clock = DualArmSim(model), ArmRolloutExecutor(model, "left"), MotionClock()
    gravity_right = model.gravity("right", sim.arm_state("right")[0])
    left, _ = _paths()
    torques = []
    for k in range(2400):
        if k == 50:  # the goal arrives: time from its motion start on, then plan from the hold
            motion_start = origin_ns + 60 * 2_000_000
            ex.rebase(clock.move_origin(motion_start))
            ex.begin(ex.plan(left, 0.025, clock.seconds(motion_start + 540 * 2_000_000), 0.0, ex.hold_position))
        tau = ex.command(clock.seconds(origin_ns + k * 2_000_000), *sim.arm_state("left"))
        torques.append(tau)
        sim.step(tau, gravity_right, DT_CONTROL)
    return np.array(torques)


def test_a_rollout_after_a_reset_at_another_sim_time_gets_the_same_commands(model):
    # In absolute float seconds the same motion's torques differ by ~1e-11 N m between these two origins.
    np.testing.assert_array_equal(
        _torques_on_a_motion_clock(model, 37_250_000_000), _torques_on_a_motion_clock(model, 1_234_567_890_000)
    )


def test_the_time_base_moves_only_while_the_arm_holds(model):
    sim, ex = DualArmSim(model), ArmRolloutExecutor(model, "left")
    ex.command(sim.time, *sim.arm_state("left"))
    ex.rebase(1.0)  # holding: allowed
    left, _ = _paths()
    ex.begin(ex.plan(left, 0.025, 1.0, 0.0, sim.arm_state("left")[0]))
    with pytest.raises(RuntimeError, match="holds"):
        ex.rebase(1.0)


def test_a_motion_clock_counts_exact_seconds_from_its_origin():
    clock = MotionClock()
    assert clock.move_origin(1_000_002_000_000) == pytest.approx(1000.002)
    assert clock.seconds(1_000_002_000_000 + 7 * 2_000_000) == 7 * 2_000_000 * 1e-9
    stamp = clock.to_msg(0.5)
    assert (stamp.sec, stamp.nanosec) == (1000, 502_000_000) and clock.from_msg(stamp) == pytest.approx(0.5)

"""ArmRolloutExecutor: hold, approach, track, outcome — closed loop in DualArmSim."""

import numpy as np
import pytest

from sim_bridge.dynamics import DualArmSim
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

"""The dual-arm simulator: statics, integrator, saturation, limits, determinism, kinesthetic teaching."""

import numpy as np
import pinocchio as pin
import pytest

from sim_bridge.dynamics import MAX_DT, DualArmSim
from symlearn_ros.robot.ik import ArmIK
from symlearn_ros.robot.model import ARMS, DualArmModel


@pytest.fixture(scope="module")
def model() -> DualArmModel:
    return DualArmModel()


@pytest.fixture
def sim(model) -> DualArmSim:
    return DualArmSim(model)


def test_reset_puts_the_arms_at_rest_at_home(sim, model):
    sim.step(np.ones(7), -np.ones(7), 0.001)
    sim.reset()
    np.testing.assert_array_equal(sim.q, model.home())
    np.testing.assert_array_equal(sim.dq, np.zeros(14))
    assert sim.time == 0.0
    q_left, dq_left = sim.arm_state("left")
    np.testing.assert_array_equal(q_left, model.config("left").home)
    q_left[:] = 0.0  # returned arrays are copies
    np.testing.assert_array_equal(sim.arm_state("left")[0], model.config("left").home)


def test_gravity_compensation_at_rest_holds_the_arms_still(sim, model):
    rng = np.random.default_rng(30)
    for q0 in (model.home(), model.home() + rng.uniform(-0.3, 0.3, 14)):
        sim.reset(q0[:7], q0[7:])
        for _ in range(1000):  # 1 s at 1 kHz
            sim.step(*sim.gravity_compensation(), 0.001)
        assert np.abs(sim.q - q0).max() < 1e-9
        assert np.abs(sim.dq).max() < 1e-9
        assert sim.time == pytest.approx(1.0)


def test_without_torques_the_arms_fall(sim):
    sim.reset()
    for _ in range(100):
        sim.step(np.zeros(7), np.zeros(7), 0.002)
    assert np.abs(sim.q - sim.model.home()).max() > 0.05


def test_one_step_matches_the_implicit_damping_equation(sim, model):
    """(M + dt D) q̈ = τ - h(q, q̇) - D q̇, then semi-implicit Euler."""
    rng = np.random.default_rng(31)
    sim.reset()
    sim.step(rng.normal(size=7), rng.normal(size=7), 0.001)  # get a non-zero velocity
    q, dq = sim.q, sim.dq
    tau = rng.normal(scale=3.0, size=14)
    dt = 0.002
    sim.step(tau[:7], tau[7:], dt)
    mass = pin.crba(model.model, model.model.createData(), q)
    h = pin.nonLinearEffects(model.model, model.model.createData(), q, dq)
    damping = np.concatenate([model.config(a).damping for a in ARMS])
    accel = np.linalg.solve(mass + dt * np.diag(damping), tau - h - damping * dq)
    np.testing.assert_allclose(sim.dq, dq + dt * accel, atol=1e-10)
    np.testing.assert_allclose(sim.q, q + dt * (dq + dt * accel), atol=1e-12)


def test_torques_are_saturated_on_every_step(sim, model):
    effort = np.concatenate([model.config(a).effort_limit for a in ARMS])
    reference = DualArmSim(model)
    rng = np.random.default_rng(32)
    for _ in range(200):
        tau = rng.normal(scale=1e4, size=14)
        applied_left, applied_right = sim.step(tau[:7], tau[7:], 0.001)
        applied = np.concatenate([applied_left, applied_right])
        np.testing.assert_array_equal(applied, np.clip(tau, -effort, effort))
        reference.step(applied[:7], applied[7:], 0.001)
        np.testing.assert_array_equal(sim.q, reference.q)  # absurd torques act exactly like clipped ones


def test_joint_limits_hold_on_every_step_even_for_absurd_commands(sim, model):
    lower = np.concatenate([model.config(a).position_lower for a in ARMS])
    upper = np.concatenate([model.config(a).position_upper for a in ARMS])
    rng = np.random.default_rng(33)
    hits = np.zeros(14, dtype=bool)
    for k in range(3000):
        if k % 300 == 0:
            tau = rng.choice([-1e9, 1e9], size=14)
        sim.step(tau[:7], tau[7:], 0.002)
        q, dq = sim.q, sim.dq
        assert np.all(q >= lower) and np.all(q <= upper)
        at_lower, at_upper = q == lower, q == upper
        assert np.all(dq[at_lower] >= 0.0) and np.all(dq[at_upper] <= 0.0)  # no velocity into a stop
        hits |= at_lower | at_upper
    assert hits.sum() >= 7  # the commands really drove joints onto their stops
    assert np.all(np.isfinite(sim.q)) and np.all(np.isfinite(sim.dq))


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda s: s.step(np.full(7, np.nan), np.zeros(7), 0.001), "tau_left"),
        (lambda s: s.step(np.zeros(7), [0, 0, np.inf, 0, 0, 0, 0], 0.001), "tau_right"),
        (lambda s: s.step(np.zeros(6), np.zeros(7), 0.001), "tau_left"),
        (lambda s: s.step(np.zeros(7), np.zeros(7), 0.0), "dt"),
        (lambda s: s.step(np.zeros(7), np.zeros(7), np.nan), "dt"),
        (lambda s: s.step(np.zeros(7), np.zeros(7), 2 * MAX_DT), "dt"),
        (lambda s: s.kinesthetic_step(np.full(7, np.nan), np.zeros(7), 0.001), "q_target_left"),
        (lambda s: s.reset(np.full(7, 5.0), None), "q_left is outside the joint limits"),
        (lambda s: s.reset(None, np.zeros(3)), "q_right"),
        (lambda s: s.arm_state("torso"), "arm"),
    ],
)
def test_bad_inputs_are_rejected_and_leave_the_state_untouched(sim, call, name):
    before = (sim.q, sim.dq, sim.time)
    with pytest.raises(ValueError, match=name):
        call(sim)
    np.testing.assert_array_equal(sim.q, before[0])
    np.testing.assert_array_equal(sim.dq, before[1])
    assert sim.time == before[2]


def _run(sim: DualArmSim, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    sim.reset()
    states = []
    for k in range(500):
        g_left, g_right = sim.gravity_compensation()
        if k < 250:
            sim.step(g_left + rng.normal(size=7), g_right + rng.normal(size=7), 0.001)
        else:
            sim.kinesthetic_step(sim.model.config("left").home, sim.model.config("right").home, 0.001)
        states.append(np.concatenate([sim.q, sim.dq]))
    return np.array(states)


def test_simulation_is_deterministic(model):
    a = _run(DualArmSim(model), 7)
    b = _run(DualArmSim(model), 7)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, _run(DualArmSim(model), 8))


def _demo_targets(model: DualArmModel, n: int = 401) -> dict[str, np.ndarray]:
    """Joint paths of a 4 s towel-like fold sampled at 100 Hz (the teacher's intention)."""
    s = np.linspace(0.0, 1.0, n)
    s = 3 * s**2 - 2 * s**3
    targets = {}
    for arm, y in (("left", 0.16), ("right", -0.16)):
        path = np.stack([0.50 + 0.30 * s, np.full_like(s, y), -0.19 + 0.15 * np.sin(np.pi * s)], axis=1)
        ik = ArmIK(model, arm)
        home = model.config(arm).home
        targets[arm] = ik.solve(path, ik.solve(path[:1], home).q[0], model.fk(arm, home)[1]).q
    return targets


def test_kinesthetic_teaching_follows_the_target_within_a_few_mm_but_not_exactly(sim, model):
    targets = _demo_targets(model)
    sim.reset(targets["left"][0], targets["right"][0])
    errors = {arm: [] for arm in ARMS}
    for k in range(1, 5001):  # 1 kHz; the 100 Hz targets are interpolated linearly, then held for 1 s
        t = min(k * 0.1, 400.0)
        i, frac = int(t), t - int(t)
        wanted = {arm: targets[arm][i] + frac * (targets[arm][min(i + 1, 400)] - targets[arm][i]) for arm in ARMS}
        sim.kinesthetic_step(wanted["left"], wanted["right"], 0.001)
        for arm in ARMS:
            actual = model.fk(arm, sim.arm_state(arm)[0])[0]
            errors[arm].append(np.linalg.norm(actual - model.fk(arm, wanted[arm])[0]))
    for arm in ARMS:
        e = np.array(errors[arm])
        assert 0.5e-3 < e.max() < 6e-3, (arm, e.max())  # a person's lag: visible, a few mm
        assert e[-1] < 0.5e-3  # settles on the final target once the teacher holds still


@pytest.mark.parametrize("dt", [0.001, 0.002])
def test_kinesthetic_hold_is_stable_and_converges_at_1_and_2_ms(sim, model, dt):
    rng = np.random.default_rng(34)
    for _ in range(3):
        start = model.home() + rng.uniform(-0.4, 0.4, 14)
        sim.reset(start[:7], start[7:])
        target_left, target_right = model.config("left").home, model.config("right").home
        for _ in range(int(round(2.0 / dt))):
            sim.kinesthetic_step(target_left, target_right, dt)
        np.testing.assert_allclose(sim.q, model.home(), atol=1e-3)
        assert np.abs(sim.dq).max() < 1e-2

"""Fuzzing with hypothesis: the public math API and the nodes' service handlers.

Random shapes, values (NaN, inf, huge, empty) and strings go into

* the math API (ProMP, surfaces, estimation, symmetrization, REPS, Gaussians,
  run configuration, storage): each call either returns finite results or
  raises the documented ``ValueError``; nothing else escapes, nothing hangs;
* the service and action handlers of the real node classes, built in this
  process and called directly (no DDS round trip, so hundreds of requests fit
  in seconds): every request gets a response; a refused request changes
  nothing on disk or in the node; no exception escapes (an exception in an
  rclpy callback would stop the node's executor, i.e. kill the node).
"""

from __future__ import annotations

import json
import time
import types
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from symlearn_ros.estimation import estimate_surface
from symlearn_ros.gaussian import kl_gaussian, nearest_spd
from symlearn_ros.learning import make_strategy
from symlearn_ros.promp import ProMP
from symlearn_ros.reps import REPS, solve_temperature
from symlearn_ros.run import LearningRun, RunConfig, mean_ci95
from symlearn_ros.storage import confined_path, read_npz, safe_name
from symlearn_ros.surfaces import Cylinder, Plane, Sphere, surface_from_params
from symlearn_ros.symmetrize import symmetrize_promp

pytestmark = pytest.mark.timeout(240)

FUZZ = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture]
)
FEW = settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture]
)

#: Floats as they come from a sensor or a message: ordinary, tiny, huge, NaN, inf.
ANY_FLOAT = st.one_of(
    st.floats(-2.0, 2.0),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e-300, 1e300, float("nan"), float("inf"), -float("inf")]),
)


def shaped(max_dims: int = 3, max_side: int = 6, elements=ANY_FLOAT):
    """Arrays of random shape (possibly empty or 0-d) with random values."""
    return hnp.arrays(
        np.float64, hnp.array_shapes(min_dims=0, max_dims=max_dims, min_side=0, max_side=max_side), elements=elements
    )


def near(shape, elements=ANY_FLOAT):
    """Arrays of a given shape, or of a shape one off in some axis."""
    shapes = st.sampled_from([shape, tuple(s + 1 for s in shape), shape[:-1], (*shape, 1), (0, *shape[1:])])
    return shapes.flatmap(lambda s: hnp.arrays(np.float64, s, elements=elements))


def outcome(fn, *args, **kwargs):
    """Call ``fn``; return its result, or None if it raised ValueError (the documented error)."""
    try:
        return fn(*args, **kwargs)
    except ValueError as exc:
        assert str(exc), f"{fn.__qualname__} raised a ValueError without a message"
        return None


def all_finite(*arrays) -> bool:
    return all(np.all(np.isfinite(np.asarray(a, dtype=float))) for a in arrays)


# ====================================================================== math API
@FUZZ
@given(n_basis=st.integers(-3, 40), width=ANY_FLOAT, trajs=shaped(4, 7))
def test_promp_fit_and_trajectories(n_basis, width, trajs):
    promp = outcome(ProMP, n_basis, width)
    if promp is None:
        assert n_basis < 2 or not (np.isfinite(width) and width > 0)
        return
    fitted = outcome(promp.fit, trajs)
    if fitted is None:
        return
    assert trajs.ndim == 3 and trajs.shape[0] >= 2 and np.all(np.isfinite(trajs))
    assert fitted.mean_w.shape == (3 * n_basis,)
    # Finite demonstrations of moderate size give a finite distribution and paths.
    if np.max(np.abs(trajs), initial=0.0) < 1e6:
        assert all_finite(fitted.mean_w, fitted.cov_w, fitted.mean_trajectory(20))


@FUZZ
@given(w=shaped(2, 40), n_steps=st.integers(-2, 50), t=shaped(1, 4), x=shaped(2, 4))
def test_promp_trajectory_and_conditioning(w, n_steps, t, x):
    promp = ProMP(5, 0.05)
    traj = outcome(promp.trajectory, w, n_steps)
    if traj is not None:
        assert n_steps >= 2 and np.all(np.isfinite(w))
    cond = outcome(promp.condition, t, x)
    if cond is not None and np.max(np.abs(x), initial=0.0) < 1e6:
        assert all_finite(cond.mean_w)


@FUZZ
@given(
    kind=st.sampled_from(["plane", "sphere", "cylinder", "composed", "", "Plane", "torus"]),
    params=shaped(1, 10),
    points=shaped(3, 5),
)
def test_surfaces_from_params_and_reflections(kind, params, points):
    surface = outcome(surface_from_params, kind, params)
    if surface is None:
        return
    assert np.all(np.isfinite(params))
    out = outcome(surface.reflect, points)
    if out is not None:
        assert out.shape == np.shape(points) and points.shape[-1:] == (3,)
        if np.max(np.abs(points), initial=0.0) < 1e6 and np.max(np.abs(params)) < 1e6:
            assert np.all(np.isfinite(out)) or not np.all(np.isfinite(points))


@FUZZ
@given(normal=near((3,)), offset=ANY_FLOAT, center=near((3,)), radius=ANY_FLOAT, axis=near((3,)))
def test_surface_constructors(normal, offset, center, radius, axis):
    for make in (lambda: Plane(normal, offset), lambda: Sphere(center, radius), lambda: Cylinder(center, axis, radius)):
        surface = outcome(make)
        if surface is not None:
            assert np.all(np.isfinite(surface.params))


@FUZZ
@given(
    kind=st.sampled_from(["plane", "sphere", "cylinder", "composed", "auto", "x"]),
    left=shaped(3, 6),
    right=shaped(3, 6),
)
def test_surface_estimation(kind, left, right):
    result = outcome(estimate_surface, kind, left, right)
    if result is not None:
        surface, cov = result
        assert np.all(np.isfinite(surface.params)) and np.all(np.isfinite(cov))


@FEW
@given(
    method=st.sampled_from(["paper", "exact", "linearized", "second_order", "sampled", "auto", "bogus"]),
    n_steps=st.integers(-1, 40),
    seed=st.integers(0, 9),
)
def test_symmetrize_promp(method, n_steps, seed):
    rng = np.random.default_rng(seed)
    promp = ProMP(5, 0.05).fit(rng.normal(0.5, 0.05, size=(4, 30, 3)))
    surface = [Plane([0.0, 1.0, 0.0], 0.0), Sphere([0.7, 0.9, 0.0], 0.9), Cylinder([0.7, 0.9, 0.0], [0, 0, 1], 0.9)][
        seed % 3
    ]
    result = outcome(symmetrize_promp, promp, surface, method, n_steps=n_steps, rng=rng, n_samples=50)
    if result is not None:
        assert all_finite(result.mean_w, result.cov_w)


@FUZZ
@given(rewards=shaped(2, 8), epsilon=ANY_FLOAT)
def test_reps_temperature(rewards, epsilon):
    result = outcome(solve_temperature, rewards, epsilon)
    if result is not None:
        eta, weights, kl = result
        assert rewards.ndim == 2 and rewards.shape[1] >= 2 and np.all(np.isfinite(rewards)) and epsilon >= 1e-12
        assert np.all(np.isfinite(weights)) and np.allclose(weights.sum(axis=1), 1.0)


@FUZZ
@given(epsilon=ANY_FLOAT, samples=shaped(2, 6), rewards=shaped(1, 6), d=st.integers(1, 4))
def test_reps_update(epsilon, samples, rewards, d):
    reps = outcome(REPS, epsilon, mean=np.zeros(d), cov=np.eye(d))
    if reps is None:
        assert not (np.isfinite(epsilon) and epsilon >= 1e-12)  # documented lower bound
        return
    result = outcome(reps.update, samples, rewards)
    if result is not None:
        assert samples.shape[1:] == (d,) and np.all(np.isfinite(rewards))
        assert all_finite(result.mean, result.cov)


@FUZZ
@given(mu_p=near((3,)), s_p=near((3, 3)), mu_q=near((3,)), s_q=near((3, 3)))
def test_gaussian_kl(mu_p, s_p, mu_q, s_q):
    kl = outcome(kl_gaussian, mu_p, s_p, mu_q, s_q)
    if kl is not None:
        assert kl >= -1e-9
    spd = outcome(nearest_spd, s_p)
    if spd is not None and np.max(np.abs(s_p), initial=0.0) < 1e3:  # covariances in m²; the 1e-10 floor is absolute
        assert np.all(np.isfinite(spd)) and np.linalg.eigvalsh(spd)[0] > 0


@FUZZ
@given(values=shaped(2, 8))
def test_mean_ci95_ignores_nan_and_never_raises(values):
    m, lo, hi = mean_ci95(values.ravel())
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        assert np.isnan(m)
    elif np.max(np.abs(finite)) < 1e100:
        assert lo <= m + 1e-9 * abs(m) + 1e-12 and m <= hi + 1e-9 * abs(m) + 1e-12


@FUZZ
@given(
    strategy=st.sampled_from(["DL", "SL", "RSL", "", "rsl", "PPO"]),
    task=st.sampled_from(["path_plane", "valve", "towel_fold", "", "../etc", "path_plane\x00"]),
    surface=st.sampled_from(["auto", "plane", "sphere", "cylinder", "composed", "", "torus"]),
    n_updates=st.one_of(st.integers(-5, 20), st.sampled_from([10**6, 2**32 - 1]), st.floats(allow_nan=True)),
    n_rollouts=st.one_of(st.integers(-5, 20), st.sampled_from([10**6, True])),
    n_reuse=st.integers(-5, 20_000),
    epsilon=ANY_FLOAT,
    seed=st.integers(-(2**63), 2**63 - 1),
)
@example(strategy="SL", task="path_plane", surface="plane", n_updates=3, n_rollouts=4, n_reuse=0, epsilon=0.0, seed=-1)
@example(
    strategy="RSL", task="valve", surface="composed", n_updates=10**6, n_rollouts=4, n_reuse=0, epsilon=0.5, seed=0
)
def test_run_config_validation(strategy, task, surface, n_updates, n_rollouts, n_reuse, epsilon, seed):
    config = outcome(RunConfig(strategy, task, surface, n_updates, n_rollouts, n_reuse, epsilon, seed).validated)
    if config is not None:
        assert (
            config.strategy in ("DL", "SL", "RSL")
            and 1 <= config.n_updates <= 10_000
            and 2 <= config.n_rollouts <= 1_000
        )
        assert np.isfinite(config.epsilon) and config.epsilon > 0
        np.random.default_rng(config.seed)  # an accepted seed can seed the run's generator


@FUZZ
@given(name=st.text(max_size=140))
def test_names_in_messages_are_plain_or_refused(tmp_path_factory, name):
    root = tmp_path_factory.mktemp("confine", numbered=True)
    ok = outcome(safe_name, name)
    if ok is not None:
        assert (
            "/" not in name
            and "\\" not in name
            and ".." not in name
            and not name.startswith((".", "-"))
            and "\x00" not in name
        )
    path = outcome(confined_path, root, name)
    if path is not None:
        assert path.resolve().parent == root.resolve()


@FUZZ
@given(data=st.binary(max_size=600), cut=st.integers(0, 2000))
def test_corrupt_files_are_refused_with_value_error(tmp_path_factory, data, cut):
    folder = tmp_path_factory.mktemp("corrupt", numbered=True)
    # Random bytes, and a real archive truncated at a random point.
    good = folder / "good.npz"
    ProMP(4, 0.05).save(good)
    for i, blob in enumerate((data, good.read_bytes()[:cut], b"PK\x03\x04" + data)):
        path = folder / f"f{i}.npz"
        path.write_bytes(blob)
        outcome(read_npz, path)
        outcome(ProMP.load, path)
        from symlearn_ros.learning import Strategy

        outcome(Strategy.load, path)


@FEW
@given(rewards=st.one_of(shaped(1, 5), shaped(2, 3)), seed=st.integers(0, 3))
def test_learning_run_complete_with_bad_rewards(tmp_path_factory, rewards, seed):
    run = _tiny_run(tmp_path_factory.mktemp("run", numbered=True), seed)
    before = json.dumps(run.state, sort_keys=True)
    proposal = run.propose()
    record = outcome(run.complete, proposal, rewards)
    if record is None:
        # Refused (wrong shape) or every rollout failed: the iteration is not counted.
        assert json.dumps(run.state, sort_keys=True) == before
        assert json.loads((run.run_dir / "state.json").read_text()) == json.loads(before)
        if rewards.shape == (3,):  # all failed: the same rollouts are proposed again
            np.testing.assert_array_equal(run.propose().params, proposal.params)
        else:  # a refusal leaves the run usable: the proposal can still be completed
            assert run.complete(proposal, [-1.0, -2.0, -3.0]).update_index == 0
    else:
        assert rewards.shape == (3,) and run.next_index == 1
        assert record.failed == np.flatnonzero(~np.isfinite(rewards)).tolist()
        assert all_finite(run.strategy.mean_params())


def _tiny_run(folder: Path, seed: int) -> LearningRun:
    from sim_bridge.teacher import task_demos
    from symlearn_ros.demos import TaskDemos
    from symlearn_ros.tasks import task_spec

    spec = task_spec("path_plane")
    left, right = task_demos("path_plane", 3, np.random.default_rng(seed))
    quat = np.tile([0.0, 1.0, 0.0, 0.0], (3, 1))
    demos = TaskDemos(left, right, ["a", "b", "c"], [], quat, quat)
    assert left.shape[1] == spec.n_steps
    return LearningRun.create(folder / "r", RunConfig("SL", "path_plane", "plane", 2, 3, 0, 0.0, seed), demos, "r")


def test_make_strategy_refuses_unknown_names():
    promp = ProMP(4, 0.05)
    for name in ("", "dl", "PPO", None):
        assert outcome(make_strategy, name, promp, promp) is None


# ============================================================ service handlers
class FakeGoalHandle:
    """What an rclpy ServerGoalHandle offers the accepted and execute callbacks."""

    def __init__(self, request) -> None:
        self.request = request
        self.is_cancel_requested = False
        self.status = "accepted"
        self.feedback = []

    @property
    def is_active(self):
        return self.status in ("accepted", "executing")

    def execute(self):
        self.status = "executing"  # rclpy then runs the execute callback on the executor: the test calls it

    def abort(self):
        self.status = "aborted"

    def succeed(self):
        self.status = "succeeded"

    def canceled(self):
        self.status = "canceled"

    def publish_feedback(self, msg):
        self.feedback.append(msg)


def _tree(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` with its content (to detect any change)."""
    return {
        str(p.relative_to(folder)): (p.read_bytes() if p.is_file() else b"<dir>") for p in sorted(folder.rglob("*"))
    }


@pytest.fixture(scope="module")
def nodes(tmp_path_factory):
    """The real node objects in this process (not spun: the test calls their handlers)."""
    import rclpy
    from reliability_helpers import write_teacher_demos

    data = tmp_path_factory.mktemp("fuzz_nodes") / "data"
    write_teacher_demos(data, "path_plane", 3)
    # Runs that a resume or status request may name: corrupt in different ways.
    for name, content in (
        ("bad-list", "[]"),
        ("bad-keys", '{"format": "symlearn_ros.run", "version": 1}'),
        ("bad-json", '{"format": '),
    ):
        (data / "runs" / name).mkdir(parents=True)
        (data / "runs" / name / "state.json").write_text(content)
    escape = data / "runs" / "bad-checkpoint"
    escape.mkdir()
    (escape / "state.json").write_text(
        json.dumps({"format": "symlearn_ros.run", "version": 1, "checkpoint": "../../../../etc/passwd", "config": {}})
    )
    # Nothing spins these nodes: the learner's rollouts (it sees the in-process sim's /clock) wait for answers
    # that never come, so its time-outs are short enough for a stopped run to end within a test.
    rclpy.init(
        args=[
            "fuzz",
            "--ros-args",
            "-p",
            f"data_dir:={data}",
            "-p",
            "image_timeout:=0.01",
            "-p",
            "state_timeout:=0.0",
            "-p",
            "feedback_rate:=200.0",
            "-p",
            "arm:=left",
            "-p",
            "service_timeout:=1.0",
            "-p",
            "rollout_timeout:=2.0",
        ]
    )
    from symlearn_ros.nodes.arm_executor import ArmExecutor
    from symlearn_ros.nodes.demo_recorder import DemoRecorder
    from symlearn_ros.nodes.learner import Learner
    from symlearn_ros.nodes.reward_evaluator import RewardEvaluator
    from symlearn_ros.nodes.sim_bridge_node import SimBridge

    made = {}
    try:
        made["learner"] = Learner()
        made["recorder"] = DemoRecorder()
        made["evaluator"] = RewardEvaluator()
        made["sim"] = SimBridge()
        made["sim"].close()  # its loop thread is not needed to call the handlers
        made["executor"] = ArmExecutor()  # the left one (parameter arm)
        made["executor"].close()
        made["executor"].running = True  # as if its control loop were up, but no joint states arrive
        yield types.SimpleNamespace(data=data, **made)
    finally:
        learner = made.get("learner")
        if learner is not None:
            learner.stop_requested.set()
            learner.worker.join(timeout=30)
        for name, node in made.items():
            if name == "recorder":  # stop its record loop before it goes (the sim's and executor's are stopped above)
                node.close()
            node.destroy_node()
        rclpy.shutdown()


TEXT = st.one_of(
    st.text(max_size=30),
    st.sampled_from(
        [
            "",
            "..",
            "../runs",
            "/etc/passwd",
            "a/b",
            "path_plane_000",
            ".x.partial",
            "bad-list",
            "bad-keys",
            "bad-json",
            "bad-checkpoint",
        ]
    ),
)
U32 = st.one_of(st.integers(0, 12), st.integers(0, 2**32 - 1))


@FEW
@given(
    strategy=st.sampled_from(["DL", "SL", "RSL", "", "x"]),
    task=st.sampled_from(["path_plane", "path_sphere", "towel_fold", "", "../x"]),
    surface=st.sampled_from(["", "auto", "plane", "sphere", "composed", "torus"]),
    n_updates=U32,
    n_rollouts=U32,
    n_reuse=U32,
    epsilon=ANY_FLOAT,
    seed=st.integers(-(2**63), 2**63 - 1),
    resume=st.one_of(st.just(""), TEXT),
)
@example(
    strategy="RSL",
    task="path_plane",
    surface="plane",
    n_updates=2,
    n_rollouts=3,
    n_reuse=0,
    epsilon=0.0,
    seed=3,
    resume="",
)
def test_learner_start_learning_handler(
    nodes, strategy, task, surface, n_updates, n_rollouts, n_reuse, epsilon, seed, resume
):
    from symlearn_msgs.srv import StartLearning

    learner = nodes.learner
    runs = nodes.data / "runs"
    before = _tree(runs)
    request = StartLearning.Request(
        strategy=strategy,
        task=task,
        surface=surface,
        n_updates=n_updates,
        n_rollouts=n_rollouts,
        n_reuse=n_reuse,
        epsilon=epsilon,
        seed=seed,
        resume_run_id=resume,
    )
    response = learner._on_start(request, StartLearning.Response())
    assert response.message
    if not response.accepted:
        assert _tree(runs) == before, f"refused request changed the runs folder: {response.message}"
        return
    # Accepted: a new run folder with a readable state; then stop it (there is no robot here).
    assert (runs / response.run_id / "state.json").is_file()
    learner._on_stop(None, __import__("std_srvs.srv", fromlist=["Trigger"]).Trigger.Response())
    learner.worker.join(timeout=30)
    assert not learner.worker.is_alive()
    state = json.loads((runs / response.run_id / "state.json").read_text())
    assert state["history"] == [] and state["status"] == "stopped"
    LearningRun.resume(runs / response.run_id)


@FUZZ
@given(run_id=TEXT)
def test_learner_status_handler(nodes, run_id):
    from symlearn_msgs.srv import LearningStatus

    before = _tree(nodes.data / "runs")
    response = nodes.learner._on_status(LearningStatus.Request(run_id=run_id), LearningStatus.Response())
    assert response.found or response.message
    if run_id.startswith("bad-"):
        assert not response.found
    assert _tree(nodes.data / "runs") == before


@FUZZ
@given(name=TEXT, task=TEXT)
def test_demo_recorder_handlers(nodes, name, task):
    from rclpy.parameter import Parameter
    from std_srvs.srv import Trigger

    from symlearn_msgs.srv import DeleteDemo, ListDemos

    rec = nodes.recorder
    demos = nodes.data / "demos"
    before = _tree(demos)
    listed = rec._on_list(ListDemos.Request(task=task), ListDemos.Response())
    assert len(listed.names) == len(listed.tasks) == len(listed.bag_paths)
    if not name.startswith("path_plane_"):
        response = rec._on_delete(DeleteDemo.Request(name=name), DeleteDemo.Response())
        assert not response.success and response.message
        assert _tree(demos) == before
    # Start with any task parameter, stop at once: nothing may be saved (too few samples).
    rec.set_parameters([Parameter("task", value=task)])
    started = rec._on_start(Trigger.Request(), Trigger.Response())
    assert started.message
    stopped = rec._on_stop(Trigger.Request(), Trigger.Response())
    assert not stopped.success and stopped.message
    if started.success:
        assert "samples" in stopped.message
    assert _tree(demos) == before
    assert rec.recording is None


def _points(values):
    from geometry_msgs.msg import Point

    return [Point(x=float(a), y=float(b), z=float(c)) for a, b, c in values]


def _demo_path(arm: str = "left") -> np.ndarray:
    """A smooth path the arm can execute: the mean of a ProMP fitted to the task's demonstrations."""
    from sim_bridge.teacher import task_demos

    left, right = task_demos("path_plane", 4, np.random.default_rng(0))
    return ProMP(10, 0.02).fit(left if arm == "left" else right).mean_trajectory(100)


POINTS = st.integers(0, 120).flatmap(
    lambda n: hnp.arrays(np.float64, (n, 3), elements=st.one_of(st.floats(-1.0, 1.0), ANY_FLOAT))
)


@FUZZ
@given(
    task=st.sampled_from(["path_plane", "valve", "towel_fold", "", "x"]),
    left=POINTS,
    right=POINTS,
    ids=st.tuples(TEXT, TEXT),
    ok=st.tuples(st.booleans(), st.booleans()),
    dt=ANY_FLOAT,
)
@example(task="path_plane", left=_demo_path(), right=_demo_path("right"), ids=("r1", "r1"), ok=(True, True), dt=0.06)
def test_reward_evaluator_handler(nodes, task, left, right, ids, ok, dt):
    from symlearn_msgs.msg import RolloutResult
    from symlearn_msgs.srv import EvaluateRollout

    results = []
    for points, rid, success in zip((left, right), ids, ok):
        r = RolloutResult(rollout_id=rid, success=success, dt=dt, n_joints=7)
        r.executed_positions = _points(points)
        r.joint_accelerations = np.ravel(points).tolist()
        results.append(r)
    before = _tree(nodes.data)
    response = nodes.evaluator._on_evaluate(
        EvaluateRollout.Request(task=task, left=results[0], right=results[1]), EvaluateRollout.Response()
    )
    reward = response.reward
    if reward.success:
        assert np.isfinite(reward.reward) and task.startswith(("path_", "valve")) and ids[0] == ids[1]
    else:
        assert reward.message and np.isnan(reward.reward)
    assert _tree(nodes.data) == before


@FUZZ
@given(
    task=st.sampled_from(["", "path_plane", "towel_fold", "x", "../"]),
    seed=st.integers(-(2**63), 2**63 - 1),
    index=U32,
    count=U32,
    joints=st.one_of(st.just(np.zeros(0)), near((14,)), hnp.arrays(np.float64, (14,), elements=st.floats(-4.0, 4.0))),
)
@example(task="towel_fold", seed=0, index=0, count=0, joints=np.zeros(0))
@example(task="path_plane", seed=1, index=1, count=3, joints=np.zeros(0))
@example(task="", seed=0, index=0, count=0, joints=np.zeros(14))
def test_sim_reset_handler(nodes, task, seed, index, count, joints):
    from symlearn_msgs.srv import ResetSim

    sim = nodes.sim
    world = sim.world
    snapshot = (
        world.task,
        world.scene,
        world.time,
        world.arms.q.copy(),
        {arm: world.gripper_closed(arm) for arm in ("left", "right")},
        world._plan,
    )
    request = ResetSim.Request(
        task=task, seed=seed, demo_index=index, demo_count=count, joint_positions=joints.ravel().tolist()
    )
    response = sim._on_reset(request, ResetSim.Response())
    assert response.message
    if not response.success:
        # A refused reset leaves the world exactly as it was.
        after = (
            world.task,
            world.scene,
            world.time,
            world.arms.q.copy(),
            {arm: world.gripper_closed(arm) for arm in ("left", "right")},
            world._plan,
        )
        assert after[0] == snapshot[0] and after[1] is snapshot[1] and after[2] == snapshot[2]
        np.testing.assert_array_equal(after[3], snapshot[3])
        assert after[4] == snapshot[4] and after[5] is snapshot[5]
    else:
        assert np.all(np.isfinite(world.arms.q))
        lower, upper = world.arms._lower, world.arms._upper
        assert np.all(world.arms.q >= lower - 1e-12) and np.all(world.arms.q <= upper + 1e-12)


@FUZZ
@given(
    positions=POINTS,
    dt=ANY_FLOAT,
    start=st.tuples(st.integers(-(2**31), 2**31 - 1), st.integers(0, 2**32 - 1)),
    arm=st.sampled_from(["left", "right", "", "middle"]),
    quat=hnp.arrays(np.float64, (4,), elements=ANY_FLOAT),
    use_orientation=st.booleans(),
)
@example(
    positions=_demo_path(),
    dt=0.06,
    start=(6, 0),
    arm="left",
    quat=np.array([0.0, 1.0, 0.0, 0.0]),
    use_orientation=False,
)
def test_arm_executor_goal_handlers(nodes, positions, dt, start, arm, quat, use_orientation):
    from geometry_msgs.msg import Quaternion
    from rclpy.action import GoalResponse

    from symlearn_msgs.action import ExecuteRollout

    ex = nodes.executor
    core = ex.executor_core
    ex.state, ex.state_ns = (1.0, ex.model.config("left").home.copy(), np.zeros(7)), 1_000_000_000
    ex.state_wall = time.monotonic()
    goal = ExecuteRollout.Goal()
    r = goal.rollout
    r.rollout_id, r.arm, r.dt, r.use_orientation = "fuzz", arm, dt, use_orientation
    r.start_time.sec, r.start_time.nanosec = start
    r.positions = _points(positions)
    r.orientation = Quaternion(x=quat[0], y=quat[1], z=quat[2], w=quat[3])
    verdict = ex._check_goal(goal)
    if arm not in ("left", ""):
        assert verdict == GoalResponse.REJECT
        return
    handle = FakeGoalHandle(goal)
    ex.slot.accept(handle)
    result = ex._execute(handle).result
    assert handle.status in ("aborted", "succeeded", "canceled")
    # Without joint states the executor cannot have finished a rollout: it refuses or aborts, with a reason.
    assert not result.success and result.message and handle.status == "aborted"
    assert not core.active, "a refused or aborted rollout must leave the executor holding"


def test_arm_executor_plans_a_feasible_rollout_and_aborts_it_without_joint_states(nodes):
    """The fuzz test above can fail: a valid goal gets past every check (and is then aborted, not ignored)."""
    from symlearn_msgs.action import ExecuteRollout

    ex = nodes.executor
    ex.state, ex.state_ns = (1.0, ex.model.config("left").home.copy(), np.zeros(7)), 1_000_000_000
    ex.state_wall = time.monotonic()
    goal = ExecuteRollout.Goal()
    goal.rollout.rollout_id, goal.rollout.arm, goal.rollout.dt = "ok", "left", 6.0 / 99
    goal.rollout.start_time.sec = 4
    goal.rollout.positions = _points(_demo_path())
    handle = FakeGoalHandle(goal)
    ex.slot.accept(handle)
    result = ex._execute(handle).result
    assert handle.status == "aborted" and "no /joint_states" in result.message
    assert not ex.executor_core.active


def test_arm_executor_runs_one_goal_at_a_time_and_refuses_the_others_as_busy(nodes):
    """A goal accepted while another is planned or executed is refused as busy; once that one ended, the next runs."""
    from symlearn_msgs.action import ExecuteRollout
    from symlearn_msgs.msg import RolloutResult

    ex = nodes.executor
    ex.state, ex.state_ns = (1.0, ex.model.config("left").home.copy(), np.zeros(7)), 1_000_000_000
    ex.state_wall = time.monotonic()
    goal = ExecuteRollout.Goal()
    goal.rollout.rollout_id, goal.rollout.arm, goal.rollout.dt = "ok", "left", 6.0 / 99
    goal.rollout.start_time.sec = 4
    goal.rollout.positions = _points(_demo_path())
    first, second, third = FakeGoalHandle(goal), FakeGoalHandle(goal), FakeGoalHandle(goal)
    ex.slot.accept(first)
    ex.slot.accept(second)  # before the first one's execute callback ran
    busy = ex._execute(second).result
    assert (
        second.status == "aborted"
        and busy.failure == RolloutResult.FAILURE_BUSY
        and "another rollout is being planned or executed" in busy.message
    )
    assert "no /joint_states" in ex._execute(first).result.message and first.status == "aborted"
    ex.slot.accept(third)
    assert "no /joint_states" in ex._execute(third).result.message


def test_reward_evaluator_pairs_colour_and_depth_in_either_order_and_keeps_frames_in_stamp_order(nodes):
    """Colour and depth come on two topics: a depth image taken before its colour image still makes a frame
    (it was dropped, and the scoring frame was then the next one, with other depth noise: issue 14)."""
    from sensor_msgs.msg import CameraInfo, Image

    ev = nodes.evaluator
    ev._on_info(CameraInfo(k=np.eye(3).reshape(-1).tolist()))  # the camera info came (a frame waits for it)

    def image(t_ns: int, depth: bool) -> Image:
        msg = Image(height=2, width=2, encoding="32FC1" if depth else "rgb8", step=8 if depth else 6)
        msg.data = (np.full((2, 2), 1.5, np.float32).tobytes()) if depth else bytes(12)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
        return msg

    ev.frames.frames.clear()
    t0 = 7_000_000_000
    ev._on_image(image(t0 + 200_000_000, True), "depth")  # the later frame completes first, depth before colour
    ev._on_image(image(t0 + 200_000_000, False), "rgb")
    ev._on_image(image(t0, True), "depth")
    ev._on_image(image(t0, False), "rgb")
    assert [f[0] for f in ev.frames.frames] == [t0, t0 + 200_000_000] and not ev.frames.pending
    assert ev._frame_after(t0)[0] == t0
    # While the frame at t0 + 0.4 s lacks its depth, the one after it is not the first after t0 + 0.3 s.
    ev._on_image(image(t0 + 400_000_000, False), "rgb")
    ev._on_image(image(t0 + 600_000_000, False), "rgb")
    ev._on_image(image(t0 + 600_000_000, True), "depth")
    assert ev.frames.first_after(t0 + 300_000_000) is None
    ev._on_image(image(t0 + 400_000_000, True), "depth")
    assert ev.frames.first_after(t0 + 300_000_000)[0] == t0 + 400_000_000
    assert ev.frames.missing_before(t0 + 600_000_000) is None
    for t in (t0 + 1_400_000_000, t0 + 1_600_000_000):  # the frames from t0 + 0.8 s to t0 + 1.2 s were lost
        ev._on_image(image(t, False), "rgb")
        ev._on_image(image(t, True), "depth")
    assert ev.frames.missing_before(t0 + 1_400_000_000) == t0 + 600_000_000

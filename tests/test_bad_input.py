"""Bad input: a clear error, nothing else changes, every node keeps running.

Over real DDS against one node system shared by the module (all six nodes):
every service and action request that feeds a decision is sent with bad
values (unknown names, out-of-range counts, NaN/inf, wrong lengths, points
outside the workspace, trajectories above the joint limits, stopped
recordings) and every subscribed message a node acts on is published with
bad values (wrong joint names and lengths, NaN, absurd torques, broken
images). Each answer says what was wrong; the data directory, the arms and
the node processes are unchanged. Then library-level checks of the
demonstrations: each broken one (fewer than 2, different lengths, left/right
mismatch, NaN samples, too short, corrupt archive, truncated or corrupt bag,
unfinished recording) is named in a clear message and the others stay usable.
"""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from action_msgs.msg import GoalStatus
from geometry_msgs.msg import Point
from nodesys import node_system
from reliability_helpers import wait_for, write_teacher_demos
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from sim_bridge.teacher import task_demos
from symlearn_msgs.action import Demonstrate, ExecuteRollout
from symlearn_msgs.msg import RolloutResult
from symlearn_msgs.srv import DeleteDemo, EvaluateRollout, LearningStatus, ListDemos, ResetSim, StartLearning
from symlearn_ros.demo_motion import DemoArrays
from symlearn_ros.demos import DemoStore
from symlearn_ros.nodes.common import CONTROL_QOS, IMAGE_QOS, sec_to_time, wait_future
from symlearn_ros.promp import ProMP
from symlearn_ros.robot.model import DualArmModel
from symlearn_ros.ros_client import RosError
from symlearn_ros.run import RunConfig

pytestmark = pytest.mark.timeout(300)

SERVICES = ("/learner/start_learning", "/demo_recorder/start", "/sim_bridge/reset", "/reward_evaluator/evaluate")
NAN, INF = float("nan"), float("inf")
MODEL = DualArmModel()


def _tree(folder: Path) -> dict[str, int]:
    return {
        str(p.relative_to(folder)): (p.stat().st_size if p.is_file() else -1)
        for p in sorted(folder.rglob("*"))
        if "logs" not in p.parts
    }


@pytest.fixture(scope="module")
def system(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bad_input")
    write_teacher_demos(tmp / "data", "path_plane", 3)
    # A recording needs 20 s of samples here, so stopping one at once is "stopped after a few samples".
    params = {
        "left_arm_executor": {"state_timeout": 2.0},
        "right_arm_executor": {"state_timeout": 2.0},
        "demo_recorder": {"min_samples": 2000},
    }
    with node_system(tmp, params=params, wait_services=SERVICES) as (nodes, client):
        client.sim_time()
        yield nodes, client, tmp / "data"
        assert nodes.dead() == [], "a node died during the bad-input tests"


class JointWatch:
    """The latest /joint_states and the largest applied effort seen (while subscribed)."""

    def __init__(self, client) -> None:
        self.msgs: list[JointState] = []
        self.max_effort = np.zeros(14)
        self.q_min, self.q_max = np.full(14, np.inf), np.full(14, -np.inf)
        self.bad = 0
        self._sub = client.subscribe(JointState, "/joint_states", self._on, CONTROL_QOS)
        self._client = client

    def _on(self, msg: JointState) -> None:
        if list(msg.name) != list(MODEL.joint_names) or len(msg.position) != 14 or len(msg.effort) != 14:
            return  # one of the test's own bogus messages
        q, eff = np.asarray(msg.position), np.asarray(msg.effort)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(eff))):
            self.bad += 1
            return
        self.max_effort = np.maximum(self.max_effort, np.abs(eff))
        self.q_min, self.q_max = np.minimum(self.q_min, q), np.maximum(self.q_max, q)
        self.msgs.append(msg)
        del self.msgs[:-5]

    def q(self) -> np.ndarray:
        wait_for(lambda: self.msgs, 30, "/joint_states")
        return np.asarray(self.msgs[-1].position)

    def close(self) -> None:
        self._client.node.destroy_subscription(self._sub)


def _call(client, srv, name, request):
    return client.call(srv, name, request, timeout=60)


# ====================================================================== learner
BAD_START = [
    (dict(strategy="PPO"), "strategy"),
    (dict(strategy=""), "strategy"),
    (dict(surface="torus"), "surface"),
    (dict(task="fold_laundry"), "unknown task"),
    (dict(task="../path_plane"), "unknown task"),
    (dict(n_rollouts=0), "n_rollouts"),
    (dict(n_rollouts=1), "n_rollouts"),
    (dict(n_updates=0), "n_updates"),
    (dict(n_updates=10**6), "n_updates"),
    (dict(n_rollouts=10**6), "n_rollouts"),
    (dict(n_reuse=10**6), "n_reuse"),
    (dict(epsilon=-0.5), "epsilon"),
    (dict(epsilon=NAN), "epsilon"),
    (dict(epsilon=INF), "epsilon"),
    (dict(epsilon=1e9), "epsilon"),
    (dict(seed=-1), "seed"),
    (dict(task="path_sphere"), "needs at least 2 usable demos"),
    (dict(resume_run_id="path_plane-RSL-s0-20200101-000000"), "no readable run"),
    (dict(resume_run_id="../runs"), "not allowed"),
]


def test_start_learning_refuses_every_bad_request_and_changes_nothing(system):
    nodes, client, data = system
    before = _tree(data)
    for fields, reason in BAD_START:
        request = StartLearning.Request(
            **{
                "strategy": "RSL",
                "task": "path_plane",
                "surface": "plane",
                "n_updates": 2,
                "n_rollouts": 3,
                "seed": 1,
                **fields,
            }
        )
        response = _call(client, StartLearning, "/learner/start_learning", request)
        assert not response.accepted, fields
        assert reason in response.message, (fields, response.message)
    assert _tree(data) == before
    status = _call(client, LearningStatus, "/learner/status", LearningStatus.Request())
    assert not status.found and status.message == "no run yet"
    stop = _call(client, Trigger, "/learner/stop", Trigger.Request())
    assert not stop.success and "no run" in stop.message
    assert not _call(client, LearningStatus, "/learner/status", LearningStatus.Request(run_id="nope")).found
    assert nodes.dead() == []


# ================================================================ demo recorder
def test_demo_recorder_refuses_bad_requests_and_a_recording_stopped_early(system):
    nodes, client, data = system
    before = _tree(data / "demos")
    # No task set: refused.
    start = _call(client, Trigger, "/demo_recorder/start", Trigger.Request())
    assert not start.success and "task" in start.message
    assert not _call(client, Trigger, "/demo_recorder/stop", Trigger.Request()).success
    for name in ("path_plane_042", "", "../demos", "/tmp"):
        deleted = _call(client, DeleteDemo, "/demo_recorder/delete", DeleteDemo.Request(name=name))
        assert not deleted.success and deleted.message
    # Started, then stopped after a handful of samples: refused with the reason, nothing saved.
    client.set_parameters("/demo_recorder", {"task": "path_plane"})
    start = _call(client, Trigger, "/demo_recorder/start", Trigger.Request())
    assert start.success, start.message
    again = _call(client, Trigger, "/demo_recorder/start", Trigger.Request())
    assert not again.success and "already recording" in again.message
    stop = _call(client, Trigger, "/demo_recorder/stop", Trigger.Request())
    assert not stop.success and "samples" in stop.message and "path_plane_003" in stop.message
    assert _tree(data / "demos") == before
    listed = _call(client, ListDemos, "/demo_recorder/list", ListDemos.Request(task="path_plane"))
    assert list(listed.names) == ["path_plane_000", "path_plane_001", "path_plane_002"]
    assert nodes.dead() == []


# =================================================================== sim bridge
def test_sim_reset_and_demonstrate_refuse_bad_requests_and_leave_the_arms(system):
    nodes, client, data = system
    watch = JointWatch(client)
    try:
        q0 = watch.q()
        beyond = MODEL.config("left").position_upper + 0.5
        bad = [
            (dict(task="fold_laundry"), "unknown task"),
            (dict(joint_positions=[0.1, 0.2, 0.3]), "joint_positions"),
            (dict(joint_positions=[NAN] * 14), "NaN"),
            (dict(joint_positions=[*beyond, *beyond]), "joint limits"),
            (dict(task="path_plane", demo_index=5, demo_count=3), "index"),
            (dict(task="path_plane", demo_index=0, demo_count=10**6), "count"),
            (dict(task="path_plane", demo_index=0, demo_count=3, seed=-4), "non-negative"),
        ]
        for fields, reason in bad:
            response = _call(client, ResetSim, "/sim_bridge/reset", ResetSim.Request(**fields))
            assert not response.success and reason in response.message, (fields, response.message)
        status, result = client.send_goal(
            Demonstrate, "/sim_bridge/demonstrate", Demonstrate.Goal(task="path_plane", index=3, count=2), timeout=60
        )
        assert not result.success and "refused" in result.message
        t0 = client.sim_time()
        wait_for(lambda: client.sim_time() > t0 + 0.2, 60, "the sim clock to advance")
        assert np.max(np.abs(watch.q() - q0)) < 0.01, "a refused reset moved the arms"
    finally:
        watch.close()
    assert nodes.dead() == []


def test_a_demonstration_canceled_midway_ends_as_canceled_and_the_teacher_lets_go(system):
    nodes, client, data = system
    demonstrate = client.wait_for_action_server(Demonstrate, "/sim_bridge/demonstrate")
    progress: list[float] = []
    handle = wait_future(
        demonstrate.send_goal_async(
            Demonstrate.Goal(task="path_plane", seed=0, index=0, count=2),
            feedback_callback=lambda msg: progress.append(msg.feedback.progress),
        ),
        30,
        "the goal",
        RosError,
    )
    assert handle.accepted
    wait_for(lambda: progress and progress[-1] > 0.0, 60, "the demonstration to be under way")
    wait_future(handle.cancel_goal_async(), 30, "the cancel request", RosError)
    response = wait_future(handle.get_result_async(), 30, "the result", RosError)
    assert response.status == GoalStatus.STATUS_CANCELED and response.result.message == "canceled"
    assert 0.0 < progress[-1] < 1.0
    # The teacher has let go: a reset takes the arms home and they stay there (held by their executors).
    reset = _call(client, ResetSim, "/sim_bridge/reset", ResetSim.Request())
    assert reset.success and reset.message == "arms at home", reset.message
    watch = JointWatch(client)
    try:
        t0 = client.sim_time()
        wait_for(lambda: client.sim_time() > t0 + 0.5, 60, "the sim clock to advance")
        assert np.max(np.abs(watch.q() - MODEL.home())) < 0.05
    finally:
        watch.close()
    assert nodes.dead() == []


# ================================================================ arm executor
def _goal(points, dt=0.04, start=None, arm="left", quat=None, rollout_id="bad"):
    goal = ExecuteRollout.Goal()
    r = goal.rollout
    r.rollout_id, r.arm, r.dt = rollout_id, arm, float(dt)
    r.start_time = start if start is not None else sec_to_time(0.0)
    r.positions = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in np.reshape(points, (-1, 3))]
    if quat is not None:
        r.use_orientation = True
        r.orientation.x, r.orientation.y, r.orientation.z, r.orientation.w = map(float, quat)
    return goal


def _smooth_path(n=50):
    left, _ = task_demos("path_plane", 4, np.random.default_rng(0))
    return ProMP(10, 0.02).fit(left).mean_trajectory(n)


def test_arm_executor_refuses_bad_rollouts_with_the_reason(system):
    nodes, client, data = system
    path = _smooth_path()
    soon = lambda: sec_to_time(client.sim_time() + 3.0)  # noqa: E731
    nan_path = path.copy()
    nan_path[7, 1] = NAN
    outside = path.copy()
    outside[10] = [1.6, 0.2, 0.0]
    fast = np.linspace([0.55, 0.25, -0.1], [0.9, 0.1, 0.3], 5)
    refused, too_soon = RolloutResult.FAILURE_PATH, RolloutResult.FAILURE_START_TOO_SOON
    cases = [  # (goal, reason in the message, failure kind: the path refused for good, or a start too soon)
        (lambda: _goal(path[:1], start=soon()), "2 to", refused),
        (lambda: _goal(np.zeros((0, 3)), start=soon()), "2 to", refused),
        (lambda: _goal(np.tile(path[:1], (10001, 1)), start=soon()), "2 to", refused),
        (lambda: _goal(nan_path, start=soon()), "NaN", refused),
        (lambda: _goal(outside, start=soon()), "outside the configured workspace", refused),
        (lambda: _goal(path, dt=0.0, start=soon()), "dt", refused),
        (lambda: _goal(path, dt=-0.04, start=soon()), "dt", refused),
        (lambda: _goal(path, dt=NAN, start=soon()), "dt", refused),
        (lambda: _goal(path, start=sec_to_time(0.0)), "future", too_soon),
        (lambda: _goal(path, start=soon(), quat=[0.0, 0.0, 0.0, 0.0]), "unit quaternion", refused),
        (lambda: _goal(path, start=soon(), quat=[NAN, 0.0, 0.0, 1.0]), "unit quaternion", refused),
        (lambda: _goal(fast, dt=0.01, start=soon()), "above its limit", refused),
    ]
    for make, reason, kind in cases:
        status, result = client.send_goal(ExecuteRollout, "/left/arm_executor/execute_rollout", make(), timeout=60)
        assert not result.result.success and reason in result.result.message, (reason, result.result.message)
        assert result.result.failure == kind, (reason, result.result.failure)
    with pytest.raises(RosError, match="rejected"):
        client.send_goal(
            ExecuteRollout, "/left/arm_executor/execute_rollout", _goal(path, start=soon(), arm="right"), timeout=60
        )
    assert nodes.dead() == []


def test_concurrent_goals_to_one_executor_do_not_break_it(system):
    """Two rollouts sent at once (a client retrying, two clients): one runs, the other is refused; the node lives."""
    nodes, client, data = system
    path = _smooth_path(300)  # 300 points: planning takes long enough for the next goals to arrive meanwhile
    start = sec_to_time(client.sim_time() + 4.0)
    outcomes = []

    def send(i):
        try:
            goal = _goal(path, dt=6.0 / 299, start=start, rollout_id=f"c{i}")
            outcomes.append(
                client.send_goal(ExecuteRollout, "/left/arm_executor/execute_rollout", goal, timeout=120)[1].result
            )
        except RosError as exc:
            outcomes.append(exc)

    threads = [threading.Thread(target=send, args=(i,)) for i in range(3)]
    for t in threads:
        t.start()
        time.sleep(0.002)
    for t in threads:
        t.join(timeout=150)
    assert len(outcomes) == 3
    succeeded = [o for o in outcomes if isinstance(o, RolloutResult) and o.success]
    assert len(succeeded) == 1, outcomes
    assert len(succeeded[0].executed_positions) == 300 and succeeded[0].rms_tracking_error < 0.01
    for other in (o for o in outcomes if o is not succeeded[0]):  # refused at the door, or aborted once accepted
        assert isinstance(other, RosError) or (
            "another rollout is being planned or executed" in other.message
            and other.failure == RolloutResult.FAILURE_BUSY
        ), other
    assert nodes.dead() == []


# ============================================================ reward evaluator
def _result(rid="r1", n=100, success=True, value=0.6):
    r = RolloutResult(rollout_id=rid, success=success, dt=0.06, n_joints=7)
    r.executed_positions = [Point(x=value, y=0.2, z=0.0)] * n
    return r


def test_reward_evaluator_refuses_bad_results(system):
    nodes, client, data = system
    bad = [
        (dict(task="fold_laundry", left=_result(), right=_result()), "unknown task"),
        (dict(task="path_plane", left=_result("a"), right=_result("b")), "different rollouts"),
        (dict(task="path_plane", left=_result(success=False), right=_result()), "failed"),
        (dict(task="path_plane", left=_result(n=7), right=_result()), "executed positions"),
        (dict(task="path_plane", left=_result(value=NAN), right=_result()), "NaN or inf"),
        (dict(task="path_plane", left=_result(value=INF), right=_result()), "NaN or inf"),
        (dict(task="towel_fold", left=_result(), right=_result()), "accelerations"),
        (dict(task="path_plane", left=_result("../x"), right=_result("../x")), "rollout_id"),
    ]
    for fields, reason in bad:
        reward = _call(client, EvaluateRollout, "/reward_evaluator/evaluate", EvaluateRollout.Request(**fields)).reward
        assert not reward.success and reason in reward.message and math.isnan(reward.reward), (
            fields["task"],
            reward.message,
        )
    good = _call(
        client,
        EvaluateRollout,
        "/reward_evaluator/evaluate",
        EvaluateRollout.Request(task="path_plane", left=_result(), right=_result()),
    ).reward
    assert good.success and np.isfinite(good.reward)
    assert nodes.dead() == []


# ======================================================= subscribed messages
def test_bad_joint_states_effort_commands_and_images_are_ignored(system):
    """What nodes subscribe to and act on: validated; absurd torques are clipped; the arms stay put."""
    nodes, client, data = system
    watch = JointWatch(client)
    pub_js = client.node.create_publisher(JointState, "/joint_states", CONTROL_QOS)
    pub_cmd = client.node.create_publisher(Float64MultiArray, "/right_effort_controller/commands", CONTROL_QOS)
    pub_img = client.node.create_publisher(Image, "/camera/color/image_raw", IMAGE_QOS)
    names = list(MODEL.joint_names)
    try:
        q0 = watch.q()
        bogus = [
            JointState(name=["a", "b"], position=[0.0, 0.0], velocity=[0.0, 0.0]),
            JointState(name=names, position=[0.0] * 3, velocity=[0.0] * 14),
            JointState(name=names, position=[NAN] * 14, velocity=[0.0] * 14),
            JointState(name=names[::-1], position=[INF] * 14, velocity=[INF] * 14),
        ]
        torques = [[NAN] * 7, [1.0] * 3, [INF] * 7, [1e9] * 7, [-1e9] * 7, []]
        images = [
            Image(height=10, width=10, encoding="bgr16", step=60),
            Image(height=480, width=640, encoding="rgb8", step=1920),
        ]
        for _ in range(20):
            for msg in bogus:
                pub_js.publish(msg)
            for tau in torques:
                pub_cmd.publish(Float64MultiArray(data=tau))
            for img in images:
                pub_img.publish(img)
            time.sleep(0.05)
        t0 = client.sim_time()
        wait_for(lambda: client.sim_time() > t0 + 0.5, 60, "the sim clock to advance")
        effort_limit = np.concatenate([MODEL.config(a).effort_limit for a in ("left", "right")])
        lower = np.concatenate([MODEL.config(a).position_lower for a in ("left", "right")])
        upper = np.concatenate([MODEL.config(a).position_upper for a in ("left", "right")])
        assert watch.bad == 0, "the sim published NaN/inf joint states"
        assert np.all(watch.max_effort <= effort_limit + 1e-9), "an applied torque exceeded its limit"
        assert np.all(watch.q_min >= lower - 1e-9) and np.all(watch.q_max <= upper + 1e-9)
        # Kicked by the clipped torques, the arms come to rest and are held there (the executors' holds
        # re-latch where a disturbance leaves them); nothing falls or drifts.
        wait_for(lambda: np.max(np.abs(watch.msgs[-1].velocity)) < 0.01, 60, "the arms to come to rest")
        q1, t1 = watch.q(), client.sim_time()
        wait_for(lambda: client.sim_time() > t1 + 0.5, 60, "the sim clock to advance")
        assert np.max(np.abs(watch.q() - q1)) < 0.01, "the arms drift after the disturbance"
        assert np.max(np.abs(q1 - q0)[:7]) < 0.01, "the left arm (no bad commands) moved"
    finally:
        watch.close()
        for pub in (pub_js, pub_cmd, pub_img):
            client.node.destroy_publisher(pub)
    logs = {label: nodes.log_tail(label, 400) for label in ("left_arm_executor", "sim_bridge", "reward_evaluator")}
    assert "does not carry the left arm's joints" in logs["left_arm_executor"]
    assert "NaN/inf: ignored" in logs["left_arm_executor"] or "wrong length: ignored" in logs["left_arm_executor"]
    assert "ignored a right effort command" in logs["sim_bridge"]
    assert "unsupported image encoding" in logs["reward_evaluator"] or "cannot reshape" in logs["reward_evaluator"]
    assert nodes.dead() == []


def test_the_executor_still_executes_after_all_that(system):
    nodes, client, data = system
    path = _smooth_path(40)
    status, result = client.send_goal(
        ExecuteRollout,
        "/left/arm_executor/execute_rollout",
        _goal(path, start=sec_to_time(client.sim_time() + 2.0), rollout_id="ok"),
        timeout=120,
    )
    assert result.result.success and result.result.rms_tracking_error < 0.01
    assert nodes.dead() == []


# ======================================================== library: demos
def _save(store: DemoStore, name: str, left, right, t=None, task="path_plane"):
    bag = store.begin(name)
    bag.close()
    n = len(left)
    t = np.linspace(0.0, 6.0, n) if t is None else t
    quat = np.tile([0.0, 1.0, 0.0, 0.0], (n, 1))
    demo = DemoArrays(np.asarray(t), left, right, quat, quat, np.tile(MODEL.home(), (n, 1)), list(MODEL.joint_names))
    return store.finish(name, task, demo, min_samples=2)


def test_each_broken_demonstration_is_named_and_the_others_stay_usable(tmp_path):
    store = DemoStore(tmp_path)
    left, right = task_demos("path_plane", 3, np.random.default_rng(1))
    with pytest.raises(ValueError, match="needs at least 2 usable demos.*none recorded"):
        store.load_task("path_plane", 100)
    _save(store, "path_plane_000", left[0], right[0])
    with pytest.raises(ValueError, match="needs at least 2 usable demos, found 1"):
        store.load_task("path_plane", 100)
    _save(store, "path_plane_001", left[1], right[1])
    _save(store, "path_plane_002", left[2][:60], right[2][:60])  # another length: resampled, usable
    _save(store, "path_plane_003", left[0][:10], right[0][:10])  # too short
    nan = left[1].copy()
    nan[40] = np.nan
    broken = {
        "path_plane_004": "left path",  # left/right of different lengths
        "path_plane_005": "NaN",
        "path_plane_006": "cannot read",  # truncated archive
        "path_plane_007": "bag",  # truncated MCAP
        "path_plane_008": "metadata.yaml",  # bag metadata lost
        "path_plane_009": "did not finish",  # recorder killed
        "path_plane_003": "only 10 samples",
    }
    _save(store, "path_plane_004", left[0], right[0])
    arrays = dict(np.load(store.root / "path_plane_004" / "demo.npz", allow_pickle=False))
    arrays["ee_left"] = arrays["ee_left"][:80]
    np.savez(store.root / "path_plane_004" / "demo.npz", **arrays)
    _save(store, "path_plane_005", left[1], right[1])
    arrays = dict(np.load(store.root / "path_plane_005" / "demo.npz", allow_pickle=False))
    arrays["ee_right"] = nan
    np.savez(store.root / "path_plane_005" / "demo.npz", **arrays)
    _save(store, "path_plane_006", left[1], right[1])
    blob = (store.root / "path_plane_006" / "demo.npz").read_bytes()
    (store.root / "path_plane_006" / "demo.npz").write_bytes(blob[: len(blob) // 2])
    for name in ("path_plane_007", "path_plane_008"):
        _save(store, name, left[2], right[2])
    mcap = store.root / "path_plane_007" / "bag" / "bag.mcap"
    mcap.write_bytes(mcap.read_bytes()[:-20])
    (store.root / "path_plane_008" / "bag" / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed")
    store.begin("path_plane_009")  # a recording that never finished
    demos = store.load_task("path_plane", 100)
    assert demos.names == ["path_plane_000", "path_plane_001", "path_plane_002"]
    assert demos.left.shape == (3, 100, 3) and np.all(np.isfinite(demos.left))
    for name, why in broken.items():
        message = [p for p in demos.problems if repr(name) in p]
        assert len(message) == 1 and why in message[0], (name, demos.problems)
    # The recorder refuses to save bad recordings at all.
    store.begin("path_plane_010")
    quat = np.tile([0.0, 1.0, 0.0, 0.0], (3, 1))
    q = np.tile(MODEL.home(), (3, 1))

    def demo(t, ee_left):
        return DemoArrays(np.asarray(t), ee_left, right[0][:3], quat, quat, q, list(MODEL.joint_names))

    with pytest.raises(ValueError, match="non-increasing"):
        store.finish("path_plane_010", "path_plane", demo((0.0, 0.1, 0.1), left[0][:3]), min_samples=2)
    with pytest.raises(ValueError, match="NaN"):
        store.finish("path_plane_010", "path_plane", demo((0.0, 0.1, 0.2), np.full((3, 3), np.nan)), min_samples=2)
    with pytest.raises(ValueError, match="only 3 samples"):
        store.finish("path_plane_010", "path_plane", demo((0.0, 0.1, 0.2), left[0][:3]))


def test_run_config_refuses_absurd_values_naming_the_field():
    ok = RunConfig("RSL", "path_plane", "plane", 5, 10, 0, 0.0, 0).validated()
    assert ok.epsilon > 0  # epsilon 0 selects the task's default (StartLearning.srv)
    for fields, name in (
        (dict(n_rollouts=0), "n_rollouts"),
        (dict(n_updates=10**6), "n_updates"),
        (dict(epsilon=-1.0), "epsilon"),
        (dict(epsilon=float("nan")), "epsilon"),
        (dict(seed=-1), "seed"),
        (dict(strategy="rsl"), "strategy"),
        (dict(surface="Plane"), "surface"),
    ):
        args = {
            "strategy": "RSL",
            "task": "path_plane",
            "surface": "plane",
            "n_updates": 5,
            "n_rollouts": 10,
            "n_reuse": 0,
            "epsilon": 0.0,
            "seed": 0,
            **fields,
        }
        with pytest.raises(ValueError, match=name):
            RunConfig(**args).validated()

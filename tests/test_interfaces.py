"""symlearn_msgs: every interface imports and crosses DDS between two processes."""

import subprocess
import sys
import time
from pathlib import Path

import pytest
import rclpy
from geometry_msgs.msg import Point
from rclpy.action import ActionClient
from std_msgs.msg import Empty

from symlearn_msgs import action, msg, srv

PEER = Path(__file__).with_name("dds_peer.py")


@pytest.fixture(scope="module")
def peer_node():
    proc = subprocess.Popen([sys.executable, str(PEER)])
    rclpy.init()
    node = rclpy.create_node("interface_test")
    ready = []
    node.create_subscription(Empty, "/peer/ready", lambda _m: ready.append(True), 10)
    deadline = time.monotonic() + 30
    while not ready and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    assert ready, "the peer process did not come up"
    yield node
    quit_pub = node.create_publisher(Empty, "/peer/quit", 10)
    for _ in range(10):
        quit_pub.publish(Empty())
        time.sleep(0.05)
    try:
        proc.wait(timeout=10)
    finally:
        proc.kill()
        node.destroy_node()
        rclpy.shutdown()


def _spin_until(node, future_or_list, timeout=15.0):
    deadline = time.monotonic() + timeout
    done = (lambda: bool(future_or_list)) if isinstance(future_or_list, list) else future_or_list.done
    while not done() and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    assert done(), "no answer over DDS within the time-out"


def _sample_messages():
    rollout = msg.CartesianRollout(rollout_id="r7", arm="left", dt=0.01)
    rollout.positions = [Point(x=0.5, y=0.2, z=-0.1), Point(x=0.6, y=0.25, z=0.0)]
    rollout.start_time.sec = 12
    result = msg.RolloutResult(rollout_id="r7", arm="right", success=True, n_joints=7, rms_tracking_error=0.003)
    result.joint_accelerations = [0.1] * 14
    reward = msg.RolloutReward(rollout_id="r7", task="towel_fold", reward=-1.5)
    reward.term_names, reward.term_values = ["acc", "shape", "wrinkle"], [-0.1, -1.0, -0.4]
    progress = msg.LearningProgress(
        run_id="run-1", strategy="RSL", update_index=3, state=msg.LearningProgress.STATE_RUNNING
    )
    progress.rewards = [-3.0, -2.5, -4.0]
    return [rollout, result, reward, progress]


def test_every_message_round_trips_between_processes(peer_node):
    for message in _sample_messages():
        name = type(message).__name__
        got = []
        sub = peer_node.create_subscription(type(message), f"/peer/out/{name}", got.append, 10)
        pub = peer_node.create_publisher(type(message), f"/peer/in/{name}", 10)
        deadline = time.monotonic() + 15
        while not got and time.monotonic() < deadline:
            pub.publish(message)
            rclpy.spin_once(peer_node, timeout_sec=0.1)
        assert got, f"{name} did not come back from the peer process"
        assert got[0] == message, f"{name} changed on the way"
        peer_node.destroy_subscription(sub)
        peer_node.destroy_publisher(pub)


def test_every_service_answers_across_processes(peer_node):
    cases = [
        (
            srv.StartLearning,
            srv.StartLearning.Request(
                strategy="RSL", task="path_plane", surface="auto", n_updates=3, n_rollouts=4, seed=5
            ),
            lambda r: r.accepted and r.run_id == "path_plane-RSL-5" and r.message == "3x4",
        ),
        (
            srv.LearningStatus,
            srv.LearningStatus.Request(run_id="abc"),
            lambda r: r.found and r.progress.run_id == "abc" and list(r.progress.rewards) == [-1.0, -2.0],
        ),
        (
            srv.ListDemos,
            srv.ListDemos.Request(task="valve"),
            lambda r: list(r.names) == ["valve_0"] and list(r.n_samples) == [42],
        ),
        (srv.DeleteDemo, srv.DeleteDemo.Request(name="d1"), lambda r: r.success and r.message == "d1"),
        (
            srv.GetDemo,
            srv.GetDemo.Request(name="valve_003"),
            lambda r: (
                r.success
                and r.task == "valve_003"
                and list(r.arrays[0].data) == [9.0, -0.0]
                and [(d.label, d.size) for d in r.arrays[0].layout.dim] == [("samples", 1), ("xy", 2)]
            ),
        ),
        (
            srv.ResetSim,
            srv.ResetSim.Request(task="towel_fold", seed=1, demo_count=3),
            lambda r: r.success and r.message == "towel_fold",
        ),
    ]
    evaluate = srv.EvaluateRollout.Request(task="path_plane")
    evaluate.left.rollout_id = "r9"
    evaluate.left.executed_positions = [Point()] * 3
    cases.append((srv.EvaluateRollout, evaluate, lambda r: r.reward.rollout_id == "r9" and r.reward.reward == -3.0))
    for stype, request, check in cases:
        client = peer_node.create_client(stype, f"/peer/{stype.__name__}")
        assert client.wait_for_service(timeout_sec=15), stype.__name__
        future = client.call_async(request)
        _spin_until(peer_node, future)
        assert check(future.result()), f"{stype.__name__} answered {future.result()}"
        peer_node.destroy_client(client)


def test_every_action_runs_across_processes(peer_node):
    goal = action.ExecuteRollout.Goal()
    goal.rollout = _sample_messages()[0]
    for atype, g, check in [
        (
            action.ExecuteRollout,
            goal,
            lambda res: res.result.rollout_id == "r7" and len(res.result.executed_positions) == 2,
        ),
        (
            action.Demonstrate,
            action.Demonstrate.Goal(task="valve", seed=3),
            lambda res: res.success and res.message == "valve",
        ),
    ]:
        client = ActionClient(peer_node, atype, f"/peer/{atype.__name__}")
        assert client.wait_for_server(timeout_sec=15), atype.__name__
        feedback = []
        send = client.send_goal_async(g, feedback_callback=lambda fb: feedback.append(fb.feedback.progress))
        _spin_until(peer_node, send)
        handle = send.result()
        assert handle.accepted
        result = handle.get_result_async()
        _spin_until(peer_node, result)
        assert check(result.result().result), atype.__name__
        _spin_until(peer_node, feedback, timeout=5.0)  # feedback and result travel on separate topics
        assert feedback == [0.5]
        client.destroy()


def test_the_library_failure_kinds_are_the_rollout_result_constants_and_goals_translate_both_ways():
    """The ROS-free orchestration's Failure is RolloutResult.FAILURE_*; the learner's backend translates messages."""
    import numpy as np

    from symlearn_ros.nodes.rollout_backend import arm_result, goal_message
    from symlearn_ros.rollout_orchestration import ArmGoal, Failure

    kinds = {
        name[len("FAILURE_") :]: getattr(msg.RolloutResult, name)
        for name in dir(msg.RolloutResult)
        if name.startswith("FAILURE_")
    }
    assert kinds == {f.name: f.value for f in Failure}
    result = arm_result(msg.RolloutResult(success=False, message="IK failed", failure=msg.RolloutResult.FAILURE_PATH))
    assert (result.success, result.message, result.failure) == (False, "IK failed", Failure.PATH)
    assert (
        arm_result(msg.RolloutResult(failure=200)).failure == Failure.TRANSIENT
    )  # an unknown kind is worth another try
    goal = goal_message(
        ArmGoal(
            "r1",
            "left",
            12.25,
            0.06,
            np.array([[0.6, 0.2, 0.0], [0.61, 0.2, 0.01]]),
            np.array([0.0, 1.0, 0.0, 0.0]),
            True,
        )
    )
    r = goal.rollout
    assert (r.rollout_id, r.arm, r.start_time.sec, r.start_time.nanosec, r.dt, r.header.frame_id) == (
        "r1",
        "left",
        12,
        250_000_000,
        0.06,
        "base",
    )
    assert r.use_orientation and r.orientation.y == 1.0 and r.release_at_end and r.positions[1].z == 0.01

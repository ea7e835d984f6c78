"""A camera that publishes as real drivers do (sensor-data profile: best effort) reaches reward_evaluator.

Over DDS, with the evaluator alone: a publisher of this test plays the roof
Kinect (colour, depth, camera info of a towel folded to the reference size)
with the sensor-data QoS profile or with reliable QoS (as the simulated
Kinect), the evaluator subscribes as the publisher offers, and scores a towel
rollout from its frames.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest
import rclpy
from nodesys import node_system
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from reliability_helpers import wait_for
from sensor_msgs.msg import CameraInfo, Image

from sim_bridge.camera import VirtualKinect
from sim_bridge.cloth import TowelConfig
from symlearn_msgs.msg import RolloutResult
from symlearn_msgs.srv import EvaluateRollout
from symlearn_ros.nodes.common import sec_to_time
from symlearn_ros.perception import A_REF, B_REF

RELIABLE = QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE)
#: Depth of the table top and of the towel's top [m], seen from the roof camera.
Z_TABLE, Z_TOWEL = 1.40, 1.39
#: The rollout being scored: two samples 1 s apart from t = 5 s, so its first frame is the one at 7 s or later.
START, DT, N_SAMPLES = 5.0, 1.0, 2
FRAME_TIME = 8.0


def towel_frame() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Colour, depth [m] and K of an A_REF x B_REF towel lying flat in the middle of the camera's view."""
    cam, cfg = VirtualKinect(), TowelConfig()
    rgb = np.empty((cam.height, cam.width, 3), np.uint8)
    rgb[:] = cfg.table.color
    depth = np.full((cam.height, cam.width), Z_TABLE, np.float32)
    half_u, half_v = (0.5 * s * cam.K[0, 0] / Z_TOWEL for s in (A_REF, B_REF))
    rows = slice(int(cam.K[1, 2] - half_v), int(cam.K[1, 2] + half_v))
    cols = slice(int(cam.K[0, 2] - half_u), int(cam.K[0, 2] + half_u))
    rgb[rows, cols] = cfg.color
    depth[rows, cols] = Z_TOWEL
    return rgb, depth, cam.K


def frame_messages(stamp: float, colour_encoding: str, depth_encoding: str) -> list[Image | CameraInfo]:
    """The colour image, depth image and depth camera info of :func:`towel_frame` at sim time ``stamp``.

    Colour as rgb8 or bgr8, depth as 32FC1 [m] or 16UC1 [mm] (what Kinect and RealSense drivers publish).
    """
    rgb, depth, K = towel_frame()
    colour = rgb if colour_encoding == "rgb8" else np.ascontiguousarray(rgb[..., ::-1])
    depth = depth if depth_encoding == "32FC1" else np.round(depth * 1000.0).astype(np.uint16)
    out: list[Image | CameraInfo] = []
    for arr, encoding in ((colour, colour_encoding), (depth, depth_encoding)):
        img = Image(height=arr.shape[0], width=arr.shape[1], encoding=encoding, step=arr.strides[0])  # bytes per row
        img.header.stamp, img.header.frame_id = sec_to_time(stamp), "camera_optical_frame"
        img.data.frombytes(np.ascontiguousarray(arr).tobytes())
        out.append(img)
    info = CameraInfo(height=rgb.shape[0], width=rgb.shape[1], distortion_model="plumb_bob", k=K.reshape(-1).tolist())
    info.header = out[1].header
    return out + [info]


def rollout_result(arm: str) -> RolloutResult:
    result = RolloutResult(rollout_id="qos-r0", arm=arm, success=True, dt=DT, start_time=sec_to_time(START), n_joints=7)
    result.joint_accelerations = [0.0] * (7 * N_SAMPLES)
    return result


@pytest.mark.parametrize(
    "qos, colour_encoding, depth_encoding",
    [
        (qos_profile_sensor_data, "rgb8", "32FC1"),
        (RELIABLE, "rgb8", "32FC1"),
        (qos_profile_sensor_data, "bgr8", "16UC1"),
    ],
    ids=["best_effort_sensor_data", "reliable", "best_effort_bgr8_16UC1"],
)
def test_the_evaluator_scores_a_towel_from_a_camera_publishing_with(tmp_path, qos, colour_encoding, depth_encoding):
    with node_system(tmp_path, labels=["reward_evaluator"], wait_services=("/reward_evaluator/evaluate",)) as (
        _system,
        client,
    ):
        pubs = [
            client.node.create_publisher(Image, "/camera/color/image_raw", qos),
            client.node.create_publisher(Image, "/camera/depth/image_raw", qos),
            client.node.create_publisher(CameraInfo, "/camera/depth/camera_info", qos),
        ]
        for topic in ("/camera/color/image_raw", "/camera/depth/image_raw", "/camera/depth/camera_info"):

            def subscribed_as_offered(t: str = topic) -> bool:
                return [s.qos_profile.reliability for s in client.node.get_subscriptions_info_by_topic(t)] == [
                    qos.reliability
                ]

            wait_for(
                subscribed_as_offered,
                30,
                f"the evaluator to subscribe to {topic} as the camera publishes ({qos.reliability.name})",
            )
        messages = frame_messages(FRAME_TIME, colour_encoding, depth_encoding)
        streaming = threading.Event()

        def stream() -> None:  # a camera keeps publishing; a best-effort sample may be lost
            while not streaming.wait(0.2):
                for pub, msg in zip(pubs, messages):  # as the sim's camera: colour, depth, camera info
                    pub.publish(msg)

        thread = threading.Thread(target=stream, daemon=True)
        thread.start()
        try:
            request = EvaluateRollout.Request(
                task="towel_fold", left=rollout_result("left"), right=rollout_result("right")
            )
            reward = client.call(EvaluateRollout, "/reward_evaluator/evaluate", request, timeout=90.0).reward
        finally:
            streaming.set()
            thread.join()
    assert reward.success, reward.message
    metrics = dict(zip(reward.metric_names, reward.metric_values))
    assert metrics["frame_time"] == FRAME_TIME and np.isfinite(reward.reward) and reward.reward <= 0.0
    assert metrics["side_a"] == pytest.approx(A_REF, rel=0.05) and metrics["side_b"] == pytest.approx(B_REF, rel=0.05)


def test_a_frame_that_comes_before_the_first_camera_info_is_scored_once_the_info_comes(tmp_path):
    """The camera's three topics arrive in any order: the evaluator waits for the camera info as for a frame.

    Here the first camera info follows the frames by 2 s; scored at once, the rollout failed with "no
    camera_info" (seen in a clean-clone CI run, where the info's callback ran after a frame's)."""
    with node_system(tmp_path, labels=["reward_evaluator"], wait_services=("/reward_evaluator/evaluate",)) as (
        _system,
        client,
    ):
        topics = ("/camera/color/image_raw", "/camera/depth/image_raw", "/camera/depth/camera_info")
        pubs = [
            client.node.create_publisher(t, topic, RELIABLE) for t, topic in zip((Image, Image, CameraInfo), topics)
        ]
        wait_for(
            lambda: all(client.node.get_subscriptions_info_by_topic(topic) for topic in topics),
            30,
            "the evaluator to subscribe to the camera topics",
        )
        *images, info = frame_messages(FRAME_TIME, "rgb8", "32FC1")
        info_due, streaming = threading.Event(), threading.Event()

        def stream() -> None:
            while not streaming.wait(0.2):
                for pub, msg in zip(pubs, images):
                    pub.publish(msg)
                if info_due.is_set():
                    pubs[2].publish(info)

        thread = threading.Thread(target=stream, daemon=True)
        thread.start()
        timer = threading.Timer(2.0, info_due.set)
        timer.start()
        try:
            request = EvaluateRollout.Request(
                task="towel_fold", left=rollout_result("left"), right=rollout_result("right")
            )
            reward = client.call(EvaluateRollout, "/reward_evaluator/evaluate", request, timeout=90.0).reward
        finally:
            timer.cancel()
            streaming.set()
            thread.join()
    assert reward.success, reward.message
    assert dict(zip(reward.metric_names, reward.metric_values))["frame_time"] == FRAME_TIME


def test_the_subscription_is_replaced_while_the_executor_spins_without_ending_the_node():
    """Publishers that switch between reliable and best effort make the subscription be made again, from a
    timer on an executor thread, while the executor's own thread builds its wait sets. With rclpy's default
    QoS event handler on the subscription, a handler destroyed in between raised InvalidHandle out of
    ``spin_once`` (ros2/rclpy#1206; it ended the evaluator in a clean-clone CI run). In-process, a private
    context, three topics switched 40 times each: this test failed in 2 of 3 runs before the fix."""
    from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
    from rclpy.context import Context
    from rclpy.executors import MultiThreadedExecutor
    from std_msgs.msg import String

    from symlearn_ros.nodes.common import MatchedSubscription

    context = Context()
    rclpy.init(context=context)
    errors: list[BaseException] = []
    done = threading.Event()
    try:
        node, peer = (rclpy.create_node(name, context=context) for name in ("matched", "camera"))
        group = MutuallyExclusiveCallbackGroup()
        topics = [f"/qos_switch_{k}" for k in range(3)]
        matched = [MatchedSubscription(node, String, t, lambda _m: None, RELIABLE, group, period=0.002) for t in topics]
        executor = MultiThreadedExecutor(num_threads=4, context=context)
        executor.add_node(node)

        def spin() -> None:
            while not done.is_set():
                try:
                    executor.spin_once(timeout_sec=0.05)
                except Exception as exc:  # what ends a node's spin loop
                    errors.append(exc)

        thread = threading.Thread(target=spin)
        thread.start()
        switches = 0
        try:
            for switches in range(40):
                reliability = ReliabilityPolicy.BEST_EFFORT if switches % 2 == 0 else ReliabilityPolicy.RELIABLE
                pubs = [peer.create_publisher(String, t, QoSProfile(depth=2, reliability=reliability)) for t in topics]
                wait_for(
                    lambda r=reliability: all(m.reliability == r for m in matched),
                    10,
                    f"a switch to {reliability.name}",
                )
                for pub in pubs:
                    peer.destroy_publisher(pub)
        finally:
            done.set()
            thread.join()
            executor.shutdown()
    finally:
        rclpy.try_shutdown(context=context)
    assert switches == 39 and not errors, errors[:3]

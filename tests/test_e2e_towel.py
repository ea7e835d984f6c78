"""The towel-folding scenario over real DDS: teacher demos, camera reward, RSL learning."""

import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from nodesys import node_system
from sensor_msgs.msg import CameraInfo, Image

from sim_bridge.camera import look_down_pose
from sim_bridge.cloth import TowelConfig
from symlearn_msgs.msg import LearningProgress
from symlearn_msgs.srv import LearningStatus, StartLearning
from symlearn_ros.client import record_demos, run_learning
from symlearn_ros.nodes.common import IMAGE_QOS
from symlearn_ros.video import read_frame_count

SERVICES = ("/learner/start_learning", "/demo_recorder/start", "/sim_bridge/reset", "/reward_evaluator/evaluate")


@pytest.mark.timeout(600)
def test_towel_fold_learning_over_dds_scores_from_the_camera(tmp_path):
    params = {"sim_bridge": {"task": "towel_fold"}}
    with node_system(tmp_path, params=params, wait_services=SERVICES) as (system, client):
        frames, infos = [], []
        client.subscribe(Image, "/camera/depth/image_raw", frames.append, IMAGE_QOS)
        client.subscribe(CameraInfo, "/camera/depth/camera_info", infos.append, IMAGE_QOS)
        record_demos(client, "towel_fold", 3, seed=0, log=lambda _m: None)
        request = StartLearning.Request(
            strategy="RSL", task="towel_fold", surface="plane", n_updates=1, n_rollouts=3, n_reuse=3, seed=2
        )
        final, response = run_learning(client, request, timeout=480, log=lambda _m: None)
        assert final.state == LearningProgress.STATE_COMPLETED, final.message
        run_dir = Path(
            client.call(LearningStatus, "/learner/status", LearningStatus.Request(run_id=response.run_id)).run_dir
        )
        assert system.dead() == []
        # The Kinect publishes from its own node (own DDS participant), the joint states from the sim bridge.
        assert {i.node_name for i in client.node.get_publishers_info_by_topic("/camera/depth/image_raw")} == {
            "sim_camera"
        }
        assert {i.node_name for i in client.node.get_publishers_info_by_topic("/joint_states")} == {"sim_bridge"}
    # REP 118 depth in metres with a consistent pinhole CameraInfo.
    depth = frames[-1]
    assert depth.encoding == "32FC1" and infos and infos[-1].k[0] > 0 and infos[-1].width == depth.width
    d = np.frombuffer(depth.data, dtype=np.float32).reshape(depth.height, depth.width)
    # Metres, not millimetres: most valid pixels see the table top (or the towel on it) from the camera's height.
    camera_to_table = look_down_pose()[2, 3] - TowelConfig().center[2]
    assert abs(np.nanmedian(d) - camera_to_table) < 0.02, (np.nanmedian(d), camera_to_table)
    assert (
        np.isnan(d).any() and np.isfinite(d).mean() > 0.5
    )  # NaN where invalid (off the table, dropouts), as REP 118 says
    state = json.loads((run_dir / "state.json").read_text())
    assert len(state["history"]) == 2
    for h in state["history"]:  # a failed rollout (e.g. exploration beyond a joint limit) is NaN and listed
        rewards = np.array(h["rewards"])
        assert sorted(h["failed"]) == np.flatnonzero(~np.isfinite(rewards)).tolist()
        assert np.isfinite(rewards).sum() >= 2 and np.nanmax(rewards) < 0
    final_mean = state["final_mean"]
    assert final_mean["success"] and set(final_mean["terms"]) == {"acc", "shape", "wrinkle"}
    assert final_mean["reward"] == pytest.approx(sum(final_mean["terms"].values()))
    assert {"side_a", "side_b", "wrinkle_slope"} <= set(final_mean["metrics"])
    after = tmp_path / "data" / "rollouts" / f"{response.run_id}-final-mean_after.png"
    img = cv2.imread(str(after))
    assert img is not None and img.shape == (480, 640, 3)
    # And its video, from the rollout's start to the scoring frame at the camera's 5 Hz of sim time.
    assert read_frame_count(after.with_name(f"{response.run_id}-final-mean.mp4")) >= 5
    assert (run_dir / "report.md").read_text().count("final mean policy") == 1
    # Each executor closed its gripper where its rollouts started, and the sim pinched the towel there: every
    # rollout of the towel task starts at the demonstrations' grasp points (the towel's corners), RSL's
    # mirrored right arm included (TaskSpec.grasp_start, docs/towel.md "Grasping where a rollout starts").
    sim_log = (tmp_path / "logs" / "sim_bridge.log").read_text(errors="replace")
    closed = re.findall(r"(left|right) gripper closed on (\d+) cloth particles", sim_log)
    assert {arm for arm, _ in closed} == {"left", "right"}, closed
    assert all(int(n) >= 1 for _, n in closed), closed

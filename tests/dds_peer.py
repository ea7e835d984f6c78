"""A second process for the interface tests: echoes symlearn_msgs over DDS.

Run as ``python tests/dds_peer.py``. For every message type it republishes
what arrives on ``/peer/in/<Type>`` to ``/peer/out/<Type>``; it serves every
service type on ``/peer/<Type>`` by answering with a response derived from the
request; and it serves every action type on ``/peer/<Type>`` (one feedback,
then a result). It exits when ``/peer/quit`` (std_msgs/Empty) arrives or after
a time-out.
"""

import sys
import time

import rclpy
from rclpy.action import ActionServer
from rclpy.executors import MultiThreadedExecutor
from std_msgs.msg import Empty, Float64MultiArray, MultiArrayDimension

from symlearn_msgs import action, msg, srv

MESSAGES = [msg.CartesianRollout, msg.RolloutResult, msg.RolloutReward, msg.LearningProgress]


def _respond(request, response):
    """Fill a response from a request so the caller can check the round trip."""
    if hasattr(request, "strategy"):  # StartLearning
        response.accepted = True
        response.run_id = f"{request.task}-{request.strategy}-{request.seed}"
        response.message = f"{request.n_updates}x{request.n_rollouts}"
    elif hasattr(response, "progress") and hasattr(request, "run_id"):  # LearningStatus
        response.found = True
        response.progress.run_id = request.run_id
        response.progress.rewards = [-1.0, -2.0]
    elif hasattr(response, "names"):  # ListDemos
        response.names = [request.task + "_0"]
        response.n_samples = [42]
    elif hasattr(response, "arrays"):  # GetDemo: the name's length as a (1, 2) array
        response.success, response.task = True, request.name
        response.array_names = ["t"]
        response.arrays = [Float64MultiArray(data=[float(len(request.name)), -0.0])]
        response.arrays[0].layout.dim = [MultiArrayDimension(label="samples", size=1, stride=2)]
        response.arrays[0].layout.dim.append(MultiArrayDimension(label="xy", size=2, stride=2))
    elif hasattr(request, "left"):  # EvaluateRollout
        response.reward.rollout_id = request.left.rollout_id
        response.reward.reward = -float(len(request.left.executed_positions))
    else:  # DeleteDemo, ResetSim
        response.success = True
        response.message = getattr(request, "name", getattr(request, "task", ""))
    return response


def _execute(goal_handle):
    feedback = goal_handle._action_type.Feedback()
    feedback.progress = 0.5
    goal_handle.publish_feedback(feedback)
    goal_handle.succeed()
    result = goal_handle._action_type.Result()
    goal = goal_handle.request
    if hasattr(goal, "rollout"):
        result.result.rollout_id = goal.rollout.rollout_id
        result.result.executed_positions = goal.rollout.positions
        result.result.success = True
    else:
        result.success = True
        result.message = goal.task
    return result


def main() -> int:
    rclpy.init()
    node = rclpy.create_node("dds_peer")
    done = []
    pubs = {}
    for mtype in MESSAGES:
        name = mtype.__name__
        pubs[name] = node.create_publisher(mtype, f"/peer/out/{name}", 10)
        node.create_subscription(mtype, f"/peer/in/{name}", lambda m, n=name: pubs[n].publish(m), 10)
    for stype in [
        srv.StartLearning,
        srv.LearningStatus,
        srv.ListDemos,
        srv.DeleteDemo,
        srv.GetDemo,
        srv.EvaluateRollout,
        srv.ResetSim,
    ]:
        node.create_service(stype, f"/peer/{stype.__name__}", _respond)
    servers = []
    for atype in [action.ExecuteRollout, action.Demonstrate]:

        def cb(gh, t=atype):
            gh._action_type = t
            return _execute(gh)

        servers.append(ActionServer(node, atype, f"/peer/{atype.__name__}", cb))
    node.create_subscription(Empty, "/peer/quit", lambda _m: done.append(True), 10)
    ready = node.create_publisher(Empty, "/peer/ready", 10)
    node.create_timer(0.2, lambda: ready.publish(Empty()))
    executor = MultiThreadedExecutor()
    executor.add_node(node)
    deadline = time.monotonic() + 120
    while not done and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.1)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Over real DDS: the simulator applies a reset and a rollout's grasp and release at defined steps.

A rollout that carries the towel closes its gripper at its start time and opens it at its last point's
time, whenever the executor's messages arrive; the reset takes effect at a step boundary, the first
state after it showing the reset pose. Two runs of one seed then see the same steps (issue 14).
"""

import re

import numpy as np
import pytest
from geometry_msgs.msg import Point
from nodesys import node_system
from reliability_helpers import wait_for

from sim_bridge.world import SimWorld
from symlearn_msgs.action import ExecuteRollout
from symlearn_msgs.srv import ResetSim
from symlearn_ros.nodes.common import sec_to_time, time_to_sec
from symlearn_ros.robot.model import DualArmModel

LABELS = ["sim_bridge", "left_arm_executor", "right_arm_executor"]
#: A hold (see test_demo_bags) shifts no event; one at start-up must end before an executor's state_timeout (5 s).
PARAMS = {"sim_bridge": {"task": "towel_fold", "command_timeout": 3.0}}
DT, N = 0.04, 26


@pytest.mark.timeout(300)
def test_a_carrying_rollout_grasps_at_its_start_and_releases_at_its_last_point(tmp_path):
    world = SimWorld(DualArmModel())
    world.reset("towel_fold", seed=3)
    corner = world.gripper_position("left")  # where the reset puts the left gripper: on the towel's corner
    path = np.linspace(corner, corner + [0.0, 0.0, 0.05], N)  # lift the corner 5 cm
    with node_system(tmp_path, LABELS, PARAMS, wait_services=("/sim_bridge/reset",)) as (system, client):
        for arm in ("left", "right"):
            wait_for(lambda a=arm: client.node.count_publishers(f"/{a}_effort_controller/commands"), 60, arm)
        t0 = client.sim_time()  # then past a start-up hold (an executor that matched after the first state went out)
        wait_for(lambda: client.sim_time() > t0 + 0.5, 60, "the lockstep to run with both executors")
        # Discovered before the reset, as the learner does (753483a): a goal that waited for the server's
        # discovery after it came 10.1 sim-s after the reset in a clean-clone CI run at load 7-12.
        client.wait_for_action_server(ExecuteRollout, "/left/arm_executor/execute_rollout", 60)
        reset = client.call(ResetSim, "/sim_bridge/reset", ResetSim.Request(task="towel_fold", seed=3), 60)
        assert reset.success, reset.message
        goal = ExecuteRollout.Goal()
        r = goal.rollout
        r.rollout_id, r.arm, r.dt, r.release_at_end = "carry", "left", DT, True
        # From the reset's own stamp, well after it: the client's /clock view can lag the sim by seconds under
        # load (seen: 7 s), and the goal can arrive seconds of sim time after the reset.
        r.start_time = sec_to_time(time_to_sec(reset.stamp) + 10.0)
        r.positions = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in path]
        _, result = client.send_goal(ExecuteRollout, "/left/arm_executor/execute_rollout", goal, timeout=120)
        assert result.result.success, result.result.message
        assert system.dead() == []
    log = (tmp_path / "logs" / "sim_bridge.log").read_text(errors="replace")
    step = r"at step (\d+) \(t = ([\d.]+) s, (\d+) steps after the reset\)"
    resets = re.findall(r"reset \(towel_fold\): .* " + step, log)
    closed = re.findall(r"left gripper closed on (\d+) cloth particles " + step, log)
    opened = re.findall(r"left gripper opened " + step, log)
    assert len(resets) == 1 and resets[0][2] == "0", resets
    assert len(closed) == 1 and len(opened) == 1, (closed, opened)
    start = time_to_sec(r.start_time)
    assert int(closed[0][0]) >= 1, closed  # it pinched the corner
    assert float(closed[0][2]) == pytest.approx(start, abs=1e-3)
    assert float(opened[0][1]) == pytest.approx(start + (N - 1) * DT, abs=1e-3)
    assert int(opened[0][0]) - int(closed[0][1]) == round((N - 1) * DT / 0.002)  # 500 Hz steps apart


@pytest.mark.timeout(300)
def test_the_lockstep_waits_for_the_answer_to_its_current_state_not_to_an_older_one(tmp_path):
    """An executor one state behind (each command tagged with the previous state's stamp, see
    EffortCommandCodec) does not answer: the sim waits for the current state's answer and holds when it
    never comes, again and again. Taking such answers left a run a step behind for good after one stall."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    from symlearn_ros.nodes.common import CONTROL_QOS, CONTROL_SUB_QOS, time_to_ns

    params = {"sim_bridge": {"command_timeout": 0.5}}
    with node_system(tmp_path, ["sim_bridge"], params, wait_services=("/sim_bridge/reset",)) as (system, client):
        previous, publishers = [], {}

        def answer_the_previous_state(msg: JointState) -> None:
            if previous and publishers:
                command = Float64MultiArray(data=[0.0] * 7)
                command.layout.dim = [MultiArrayDimension(label=f"state@{previous[-1]:019d}", size=7, stride=7)]
                for pub in publishers.values():
                    pub.publish(command)
            previous.append(time_to_ns(msg.header.stamp))

        client.node.create_subscription(JointState, "/joint_states", answer_the_previous_state, CONTROL_SUB_QOS)
        wait_for(lambda: len(previous) > 10, 60, "joint states")
        for arm in ("left", "right"):
            publishers[arm] = client.node.create_publisher(
                Float64MultiArray, f"/{arm}_effort_controller/commands", CONTROL_QOS
            )
        log = tmp_path / "logs" / "sim_bridge.log"
        # At most one hold comes from start-up (a command sent before the sim matched the publisher).
        wait_for(lambda: log.read_text(errors="replace").count("holding the last one") >= 3, 120, "three holds")
        assert system.dead() == []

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
        reset = client.call(ResetSim, "/sim_bridge/reset", ResetSim.Request(task="towel_fold", seed=3), 60)
        assert reset.success, reset.message
        goal = ExecuteRollout.Goal()
        r = goal.rollout
        r.rollout_id, r.arm, r.dt, r.release_at_end = "carry", "left", DT, True
        r.start_time = sec_to_time(client.sim_time() + 1.0)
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

"""composed_robot: one robot's sim bridge and both arm executors as nodes of one process.

ROS 2 composition (several nodes in one process, one context, one executor) for training: the nodes are
those of :mod:`~symlearn_ros.nodes.sim_bridge_node` and :mod:`~symlearn_ros.nodes.arm_executor`, with
their names, namespaces (``/sim_bridge``, ``/left/arm_executor``, ``/right/arm_executor``; under
``/robotK`` with ``--robot robotK``), parameters, topics, services and actions, and the same lockstep.
The control-rate hand-off is in-process, as rclcpp's intra-process communication does it: the sim
bridge's loop gives each joint state to both executors' control (:meth:`ArmExecutor.control`) and
applies the torques they return, in its own thread, with the lockstep's semantics (every state is
answered by both arms before the step; the same floats as over DDS). The topics are still published
for outside subscribers (``/joint_states`` always, the effort commands while one is matched), and
everything else (services, actions, gripper commands, ``/clock``) goes over DDS as before. With
``--over-dds`` the hand-off goes over DDS too, within the process's one participant (for measurements;
the figures: docs/nodes.md, "Composed mode (training)").
Separate processes stay the default (``symlearn up``); ``symlearn up --composed`` starts one of these
per robot. The ROS arguments (remappings, params files) apply to all three nodes; give the namespace
with ``--robot``, not with ``-r __ns:=``, which would move every node of the process into it.

Usage: ``python -m symlearn_ros.nodes.composed_robot [--robot robotK] [--over-dds] --ros-args --params-file ...``
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from rclpy.node import Node

from symlearn_ros.nodes import arm_executor, sim_bridge_node
from symlearn_ros.nodes.common import run_nodes
from symlearn_ros.robot_names import ARMS


def member_namespaces(robot: str) -> list[str]:
    """The namespaces of the sim bridge and the left and right executors of the robot ``robot`` ("": the only one)."""
    return [robot, *(f"{robot}/{arm}" if robot else arm for arm in ARMS)]


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: the three nodes of one robot until Ctrl-C/SIGTERM."""
    args = list(sys.argv if argv is None else argv)
    user = args[1 : args.index("--ros-args")] if "--ros-args" in args else args[1:]
    parser = argparse.ArgumentParser(prog="composed_robot", description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="", help="the robot's namespace (robotK of several; default: none)")
    parser.add_argument("--over-dds", action="store_true", help="the control-rate hand-off over DDS, not in-process")
    options = parser.parse_args(user)
    sim_ns, *arm_ns = member_namespaces(options.robot)
    in_process = not options.over_dds
    executors: list[arm_executor.ArmExecutor] = []

    def executor(namespace: str) -> Node:
        executors.append(arm_executor.ArmExecutor(namespace, in_process))
        return executors[-1]

    def sim() -> Node:
        return sim_bridge_node.SimBridge(sim_ns, [e.control for e in executors] if in_process else ())

    # The executors first: the sim's loop calls them from its start on (and it is closed first, run_nodes).
    factories: list[Callable[[], Node]] = [lambda ns=ns: executor(ns) for ns in arm_ns]
    return run_nodes([*factories, sim], args)


if __name__ == "__main__":
    raise SystemExit(main())

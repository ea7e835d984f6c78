"""The ROS names of one robot's side of the node system, and how each of several robots gets its own.

One robot (the default) keeps the names the nodes are written with: ``/joint_states``, ``/clock``,
``/sim_bridge/reset``, ``/left/arm_executor/execute_rollout``, ``/reward_evaluator/evaluate``, ... With
several (``symlearn up --robots N``), robot K's nodes (sim bridge, robot_state_publisher, both arm
executors, reward evaluator) run under the namespace ``/robotK`` (the executors under ``/robotK/left`` and
``/robotK/right``), and each absolute robot-side name of :data:`ROBOT_TOPICS` is remapped under it on
the node's command line (``-r /joint_states:=/robotK/joint_states``, :func:`remap_rules`).

Remapped, not made relative: a relative ``joint_states`` resolves in the node's namespace, and the
executors live in ``/left`` and ``/right``, so one robot's names would change (users, launch files and
the acceptance checks rely on them). rcl remaps absolute names too, for every node of the process: the
hidden control-path nodes and the ``/clock`` subscription of ``use_sim_time``. An action is remapped
through its five topics and services (``<action>/_action/send_goal`` ...: rcl_action does not remap
an action's own name). The nodes' code is thus the same for one robot and for many. The shared nodes
get robot0's rules (the recorder records robot0, the learner's stamps follow its clock); the learner
names each robot's services and clocks itself, with :func:`robot_name`.
"""

from __future__ import annotations

#: :data:`symlearn_ros.robot.model.ARMS`, not imported: that module loads pinocchio, and the launcher
#: (``symlearn up``) imports this one.
ARMS: tuple[str, str] = ("left", "right")
#: Every absolute topic name a robot's nodes use (their services are under the node's namespace).
ROBOT_TOPICS: tuple[str, ...] = (
    "/joint_states",
    "/clock",
    "/robot_description",
    "/tf",
    "/tf_static",
    *(f"/camera/{kind}/{topic}" for kind in ("color", "depth") for topic in ("image_raw", "camera_info")),
    *(name for arm in ARMS for name in (f"/{arm}_effort_controller/commands", f"/{arm}/gripper_command")),
)
#: Every absolute action name a robot's nodes serve.
ROBOT_ACTIONS: tuple[str, ...] = tuple(f"/{arm}_arm_controller/follow_joint_trajectory" for arm in ARMS)
#: The topics and services of an action ``a``: ``a + suffix``.
ACTION_PARTS = (
    "/_action/send_goal",
    "/_action/cancel_goal",
    "/_action/get_result",
    "/_action/feedback",
    "/_action/status",
)


def robot_namespaces(count: int) -> list[str]:
    """The robots' namespaces: ``[""]`` for one robot (today's names), ``["robot0", ...]`` for more.

    Raises
    ------
    ValueError
        If ``count`` is below 1.
    """
    if count < 1:
        raise ValueError(f"the number of robots must be at least 1, got {count}")
    return [""] if count == 1 else [f"robot{k}" for k in range(count)]


def robot_name(robot: str, name: str) -> str:
    """The absolute ``name`` (``/clock``, ``/sim_bridge/reset``) of the robot in namespace ``robot`` ("": itself)."""
    return f"/{robot}{name}" if robot else name


def robot_side_names() -> list[str]:
    """Every absolute name a robot's nodes use: :data:`ROBOT_TOPICS` and the parts of :data:`ROBOT_ACTIONS`."""
    return [*ROBOT_TOPICS, *(action + part for action in ROBOT_ACTIONS for part in ACTION_PARTS)]


def remap_rules(robot: str) -> list[str]:
    """The ``--ros-args -r`` rules that move :func:`robot_side_names` under ``robot`` (none for "")."""
    return [f"{name}:={robot_name(robot, name)}" for name in robot_side_names()] if robot else []

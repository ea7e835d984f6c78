"""Launch the symlearn_ros node system, as ``symlearn up`` starts it.

    ros2 launch symlearn_ros symlearn.launch.py [use_sim_time:=true] [mode:=lockstep|realtime]
        [data_dir:=symlearn_data] [params_file:=<share>/config/symlearn.yaml] [robots:=1] [nodes:=LIST]
        [composed:=false]

The simulated robot (sim_bridge, with its camera node sim_camera), the
robot's TF (robot_state_publisher), one arm
executor per arm in the namespaces ``left`` and ``right``, the demo recorder,
the reward evaluator and the learner, each with the params file; the launch
arguments go to every node under ``/**``, so they override the params file's
``/**`` keys (its node sections hold everything else). ``robots:=N`` starts N
robots, robot K's nodes under ``/robotK`` with its remapping rules, and ``nodes:=``
a selection, both as ``symlearn up --robots N --nodes LIST`` does, and ``composed:=true``
each robot's sim bridge and arm executors in one process (``composed_robot``, for
training), as ``symlearn up --composed``: the nodes,
namespaces, remapping rules and robot parameters come from the launcher's own
table (:func:`symlearn_ros.launcher.node_specs`, :func:`~symlearn_ros.launcher.compose_robots`,
:func:`~symlearn_ros.launcher.select_nodes`, :func:`~symlearn_ros.launcher.shared_params`,
:func:`~symlearn_ros.launcher.session_params`). A composed process's nodes get their own
sections in a params file written for it (a dict would reach all three under ``/**``).
A node that exits is restarted, and the learner then resumes the run it was on,
as under ``symlearn up``. Nodes are not renamed: ``sim_bridge``'s process holds
more than one node, and a name given here would rename them all.
"""

import tempfile
from pathlib import Path
from typing import List  # noqa: UP035 (launch accepts typing.List[str], not list[str], as a value type)

import yaml
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

from launch import LaunchDescription
from symlearn_ros.launcher import compose_robots, node_specs, select_nodes, session_params, shared_params

PACKAGE = "symlearn_ros"
#: Seconds before a node that exited is started again.
RESPAWN_DELAY = 2.0


def typed(value: object) -> object:
    """A parameter value of the launcher's table as launch_ros passes it on unchanged: it reads a plain string
    (and each string of a list) as YAML, which would make ``""`` None and ``"true"`` a bool."""
    if isinstance(value, str):
        return ParameterValue(value, value_type=str)
    if isinstance(value, list) and value and all(isinstance(v, str) for v in value):
        return ParameterValue(value, value_type=List[str])  # noqa: UP006 (see the import)
    return value


def launch_nodes(context) -> list[Node]:
    """The nodes of the system the launch arguments in ``context`` name (robots, selection, parameters)."""
    robots = int(LaunchConfiguration("robots").perform(context))
    wanted = [name for name in LaunchConfiguration("nodes").perform(context).split(",") if name.strip()]
    params_file = LaunchConfiguration("params_file").perform(context)
    specs = node_specs(robots)
    specs = compose_robots(specs) if LaunchConfiguration("composed").perform(context) == "true" else specs
    specs = select_nodes(specs, [name.strip() for name in wanted]) if wanted else specs
    own = session_params(specs, shared_params(robots), yaml.safe_load(Path(params_file).read_text()))
    session = {
        "use_sim_time": ParameterValue(LaunchConfiguration("use_sim_time"), value_type=bool),
        "data_dir": ParameterValue(LaunchConfiguration("data_dir"), value_type=str),
    }
    by_kind = {
        "sim_bridge": {"mode": ParameterValue(LaunchConfiguration("mode"), value_type=str)},
        "learner": {"resume_interrupted": True},
    }
    nodes = []
    for spec in specs:
        if spec.members:  # the process sets its nodes' namespaces from --robot; their values by node name
            namespace, arguments = None, ["--robot", spec.robot] if spec.robot else []
            members = members_params_file({m.fqn: own[m.fqn] for m in spec.members})
            parameters = [params_file, members, {**session, **by_kind["sim_bridge"]}]
        else:
            namespace, arguments = spec.namespace or None, []
            values = {key: typed(value) for key, value in own[spec.fqn]["ros__parameters"].items()}
            parameters = [params_file, {**values, **session, **by_kind.get(spec.kind, {})}]
        nodes.append(
            Node(
                package=PACKAGE,
                executable=spec.executable,
                namespace=namespace,
                arguments=arguments,
                remappings=[tuple(rule.split(":=", 1)) for rule in spec.remaps],
                parameters=parameters,
                output="screen",
                respawn=True,
                respawn_delay=RESPAWN_DELAY,
            )
        )
    return nodes


def members_params_file(sections: dict) -> str:
    """A params file of a composed process's nodes' own sections (a later file's section wins over an earlier's);
    its path."""
    with tempfile.NamedTemporaryFile("w", prefix="symlearn_composed_", suffix=".yaml", delete=False) as f:
        yaml.safe_dump(sections, f, sort_keys=False)
    return f.name


def generate_launch_description() -> LaunchDescription:
    """The launch arguments and the nodes."""
    arguments = [
        DeclareLaunchArgument(
            "use_sim_time",
            default_value="true",
            choices=["true", "false"],
            description="nodes' clocks follow /clock (the simulator's)",
        ),
        DeclareLaunchArgument(
            "mode",
            default_value="lockstep",
            choices=["lockstep", "realtime"],
            description="sim_bridge: lockstep (deterministic) or realtime",
        ),
        DeclareLaunchArgument(
            "data_dir", default_value="symlearn_data", description="demonstrations, runs and rollout images"
        ),
        DeclareLaunchArgument(
            "params_file",
            default_value=PathJoinSubstitution([FindPackageShare(PACKAGE), "config", "symlearn.yaml"]),
            description="every node's parameters",
        ),
        DeclareLaunchArgument(
            "robots", default_value="1", description="simulated robots, robot K's nodes under /robotK (N > 1)"
        ),
        DeclareLaunchArgument(
            "nodes",
            default_value="",
            description="start only these nodes (comma-separated labels, kinds such as sim_bridge, robot namespaces "
            "such as robot1, or the groups shared and robots; default: all), as symlearn up --nodes",
        ),
        DeclareLaunchArgument(
            "composed",
            default_value="false",
            choices=["true", "false"],
            description="each robot's sim bridge and arm executors in one process (training), as symlearn up "
            "--composed",
        ),
    ]
    return LaunchDescription([*arguments, OpaqueFunction(function=launch_nodes)])

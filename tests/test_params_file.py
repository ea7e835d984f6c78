"""config/symlearn.yaml against every node's declared parameters, and launch/symlearn.launch.py against the launcher.

launch_ros cannot be installed with the ROS wheels used here (README), so the
launch file is run over stand-ins of launch and launch_ros that record what it
makes: its nodes, namespaces, remapping rules, arguments and the parameters it
sets are compared with what ``symlearn up`` starts, for one robot and for two. The params
file is read by rcl itself (``--params-file``), as a node reads it.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import tomllib
from pathlib import Path
from types import ModuleType, SimpleNamespace
from typing import List  # noqa: UP035 (what the launch file hands launch as a value type)

import pytest
import rclpy
import yaml
from rclpy.context import Context
from rclpy.node import Node

from symlearn_ros.launcher import NODES, NodeSpec, NodeSystem, params_file, session_params
from symlearn_ros.nodes.common import declare_parameters
from symlearn_ros.ros_domain import pick_domain_id

ROOT = Path(__file__).resolve().parents[1]
LAUNCH_FILE = ROOT / "launch" / "symlearn.launch.py"
PARAMS_FILE = ROOT / "config" / "symlearn.yaml"
#: Parameters every node has besides its own PARAMS (rclpy's).
ROS_PARAMS = {"use_sim_time"}


def executable_of(module: str) -> str:
    """The name ``ros2 run symlearn_ros`` knows a node module by: its script in scripts/nodes/."""
    names = [p.name for p in (ROOT / "scripts" / "nodes").iterdir() if f"from {module} import main" in p.read_text()]
    assert len(names) == 1, (module, names)
    return names[0]


def resolved_overrides(spec: NodeSpec) -> dict[str, object]:
    """The parameters the params file gives node ``spec``, as rcl resolves them (``/**`` and its own section)."""
    context = Context()
    rclpy.init(args=["--ros-args", "--params-file", str(PARAMS_FILE)], context=context, domain_id=pick_domain_id())
    try:
        node = Node(
            spec.name,
            namespace=spec.namespace or None,
            context=context,
            automatically_declare_parameters_from_overrides=True,
        )
        values = {name: p.value for name, p in node.get_parameters_by_prefix("").items()}
        node.destroy_node()
        return values
    finally:
        context.try_shutdown()


def declared(spec: NodeSpec) -> dict[str, object]:
    """Declare node ``spec``'s PARAMS (descriptors: types, ranges, choices) over the params file; their values."""
    params = importlib.import_module(spec.module).PARAMS
    context = Context()
    rclpy.init(args=["--ros-args", "--params-file", str(PARAMS_FILE)], context=context, domain_id=pick_domain_id())
    try:
        node = Node(spec.name, namespace=spec.namespace or None, context=context)
        values = declare_parameters(node, params)
        node.destroy_node()
        return values
    finally:
        context.try_shutdown()


def test_the_launcher_reads_this_params_file():
    assert params_file().read_text() == PARAMS_FILE.read_text()


@pytest.mark.parametrize("spec", NODES, ids=lambda s: s.label)
def test_the_params_file_sets_every_declared_parameter_of_each_node_and_nothing_else(spec):
    names = {p.name for p in importlib.import_module(spec.module).PARAMS} | ROS_PARAMS
    given = resolved_overrides(spec)
    section = yaml.safe_load(PARAMS_FILE.read_text())[spec.fqn.lstrip("/")]["ros__parameters"]
    assert set(section) <= names, f"{spec.fqn} sets undeclared parameters {sorted(set(section) - names)}"
    assert names <= set(given), f"{spec.fqn} lacks {sorted(names - set(given))}"
    assert given["use_sim_time"] is True


@pytest.mark.parametrize("spec", NODES, ids=lambda s: s.label)
def test_every_value_has_its_parameters_type_and_lies_in_its_range(spec):
    # rcl refuses a wrong type or a number outside the descriptor's range; declare_parameters a wrong choice.
    values = declared(spec)
    given = resolved_overrides(spec)
    for param in importlib.import_module(spec.module).PARAMS:
        assert type(given[param.name]) is type(param.default), (spec.fqn, param.name, given[param.name])
        assert values[param.name] == given[param.name]
        if param.range is not None:
            assert param.range[0] <= values[param.name] <= param.range[1]


def test_keys_under_the_wildcard_are_declared_by_some_node():
    wildcard = yaml.safe_load(PARAMS_FILE.read_text())["/**"]["ros__parameters"]
    everywhere = set().union(*({p.name for p in importlib.import_module(s.module).PARAMS} for s in NODES)) | ROS_PARAMS
    assert set(wildcard) <= everywhere


# ------------------------------------------------------------ launch file
class _Recorded:
    """A launch or launch_ros class of the launch file, recording how it was made."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        self.args, self.kwargs = args, kwargs


class _LaunchConfiguration(_Recorded):
    def perform(self, context: SimpleNamespace) -> str:
        return context.launch_configurations[self.args[0]]


def _stand_ins() -> dict[str, SimpleNamespace]:
    """Modules of launch and launch_ros with the names the launch file imports (they cannot be installed)."""
    recorded = {name: type(name, (_Recorded,), {}) for name in ("DeclareLaunchArgument", "OpaqueFunction", "Node")}
    names = ("LaunchDescription", "PathJoinSubstitution", "ParameterValue", "FindPackageShare")
    recorded |= {name: type(name, (_Recorded,), {}) for name in names}
    return {
        "launch": SimpleNamespace(LaunchDescription=recorded["LaunchDescription"]),
        "launch.actions": SimpleNamespace(
            DeclareLaunchArgument=recorded["DeclareLaunchArgument"], OpaqueFunction=recorded["OpaqueFunction"]
        ),
        "launch.substitutions": SimpleNamespace(
            LaunchConfiguration=_LaunchConfiguration, PathJoinSubstitution=recorded["PathJoinSubstitution"]
        ),
        "launch_ros.actions": SimpleNamespace(Node=recorded["Node"]),
        "launch_ros.parameter_descriptions": SimpleNamespace(ParameterValue=recorded["ParameterValue"]),
        "launch_ros.substitutions": SimpleNamespace(FindPackageShare=recorded["FindPackageShare"]),
    }


@pytest.fixture
def launch_file(monkeypatch) -> ModuleType:
    """The launch file, imported over stand-ins of launch and launch_ros."""
    for name, module in _stand_ins().items():
        monkeypatch.setitem(sys.modules, name, module)
    spec = importlib.util.spec_from_file_location("symlearn_launch", LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _launch(launch_file: ModuleType, **arguments: str) -> tuple[dict[str, _Recorded], list[_Recorded]]:
    """(declared arguments by name, launched nodes) of ``ros2 launch ... name:=value ...``."""
    description = launch_file.generate_launch_description()
    declared = {a.args[0]: a for a in description.args[0] if type(a).__name__ == "DeclareLaunchArgument"}
    (opaque,) = [a for a in description.args[0] if type(a).__name__ == "OpaqueFunction"]
    values = {name: a.kwargs["default_value"] for name, a in declared.items()}
    values |= {"params_file": str(PARAMS_FILE), **arguments}
    return declared, opaque.kwargs["function"](SimpleNamespace(launch_configurations=values))


def _launched(node: _Recorded) -> tuple[str, str, list[str]]:
    """(executable, fully qualified name, remapping rules) of a launched node."""
    namespace = node.kwargs["namespace"]
    name = next(spec.name for spec in NODES if spec.executable == node.kwargs["executable"])
    rules = [f"{a}:={b}" for a, b in node.kwargs["remappings"]]
    return node.kwargs["executable"], f"/{namespace}/{name}" if namespace else f"/{name}", rules


def _values(node: _Recorded) -> dict[str, object]:
    """The launch file's own parameters of a node, each as given (a ParameterValue's value)."""
    given = node.kwargs["parameters"][1]
    typed = {k: v for k, v in given.items() if type(v).__name__ == "ParameterValue"}
    assert all(v.kwargs["value_type"] in (str, bool, List[str]) for v in typed.values()), typed  # noqa: UP006
    return {k: v.args[0] if k in typed else v for k, v in given.items()}


def test_the_launch_file_starts_the_launchers_nodes_in_their_namespaces(launch_file):
    _, nodes = _launch(launch_file)
    assert [executable_of(spec.module) for spec in NODES] == [spec.executable for spec in NODES]
    assert [_launched(n) for n in nodes] == [(spec.executable, spec.fqn, []) for spec in NODES]


@pytest.mark.parametrize("selection", ["", "robot1,learner", "sim_bridge"])
def test_robots_2_launches_the_nodes_namespaces_remaps_and_robot_parameters_of_symlearn_up(
    launch_file, tmp_path, selection
):
    """``robots:=2 [nodes:=...]`` against ``symlearn up --robots 2 [--nodes ...]`` (its NodeSystem)."""
    _, nodes = _launch(launch_file, robots="2", nodes=selection)
    system = NodeSystem(None, tmp_path, robots=2, labels=selection.split(",") if selection else None)
    assert [_launched(n) for n in nodes] == [(s.executable, s.fqn, list(s.remaps)) for s in system.specs]
    session = session_params(system.specs, system.params, yaml.safe_load(PARAMS_FILE.read_text()))
    for node, spec in zip(nodes, system.specs):
        given = _values(node)
        assert node.kwargs["parameters"][0] == str(PARAMS_FILE) and node.kwargs["respawn"] is True
        own = session[spec.fqn]["ros__parameters"]
        assert {k: v for k, v in given.items() if k in own} == own, spec.label
    if not selection:
        learner = _values(nodes[[s.label for s in system.specs].index("learner")])
        recorder = _values(nodes[[s.label for s in system.specs].index("demo_recorder")])
        assert learner["robots"] == recorder["robots"] == ["robot0", "robot1"] and learner["reset_every_rollout"]


@pytest.mark.parametrize("robots", ["1", "2"])
def test_composed_true_launches_each_robots_composed_process_as_symlearn_up_composed(launch_file, tmp_path, robots):
    """``composed:=true``: one ``composed_robot`` per robot where its sim bridge was, with ``--robot``, the robot's
    remapping rules, and its three nodes' own sections (by node name) in a params file of their own."""
    _, nodes = _launch(launch_file, robots=robots, composed="true")
    system = NodeSystem(None, tmp_path, robots=int(robots), composed=True)
    assert [n.kwargs["executable"] for n in nodes] == [s.executable for s in system.specs]
    session = session_params(system.specs, system.params, yaml.safe_load(PARAMS_FILE.read_text()))
    composed = [(n, s) for n, s in zip(nodes, system.specs) if s.members]
    assert len(composed) == int(robots) and all(n.kwargs["executable"] == "composed_robot" for n, _ in composed)
    for node, spec in composed:
        assert node.kwargs["namespace"] is None and node.kwargs["respawn"] is True
        assert node.kwargs["arguments"] == (["--robot", spec.robot] if spec.robot else [])
        assert [f"{a}:={b}" for a, b in node.kwargs["remappings"]] == list(spec.remaps)
        first, members, wildcard = node.kwargs["parameters"]
        assert first == str(PARAMS_FILE) and set(wildcard) == {"use_sim_time", "data_dir", "mode"}
        sections = yaml.safe_load(Path(members).read_text())
        Path(members).unlink()
        assert list(sections) == [m.fqn for m in spec.members]
        assert sections == {m.fqn: session[m.fqn] for m in spec.members}


def test_the_launch_file_declares_its_arguments_and_passes_them_where_they_take_effect(launch_file):
    declared_args, nodes = _launch(launch_file, robots="2")
    assert set(declared_args) == {"use_sim_time", "mode", "data_dir", "params_file", "robots", "nodes", "composed"}
    # A launch file passes dict parameters under /**, which lose to a key in a node's own section of the params
    # file: for a node with a section there, every key the launch file sets is under /** there.
    sections = yaml.safe_load(PARAMS_FILE.read_text())
    wildcard = sections["/**"]["ros__parameters"]
    for node in nodes:
        _, fqn, _ = _launched(node)
        if fqn.lstrip("/") in sections:
            assert set(node.kwargs["parameters"][1]) <= set(wildcard), fqn
    given = {key for node in nodes for key in node.kwargs["parameters"][1]}
    assert {"use_sim_time", "data_dir", "mode", "resume_interrupted", "robots", "reset_every_rollout"} <= given


def test_the_launch_file_and_params_file_are_installed_where_ros2_launch_finds_them():
    files = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["data-files"]
    assert files["share/symlearn_ros/launch"] == ["launch/symlearn.launch.py"]
    assert files["share/symlearn_ros/config"] == ["config/symlearn.yaml"]

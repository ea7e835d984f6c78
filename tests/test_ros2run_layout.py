"""The installed layout is the one `ros2 run symlearn_ros <node>` and RViz resolve.

ros2run looks the package up in the ament index
(``ament_index_python.get_package_prefix``) and runs the executable of that
name found in ``<prefix>/lib/symlearn_ros/``; RViz resolves a
``package://symlearn_ros/...`` URI to ``<share directory of symlearn_ros>/...``.
"""

import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml
from ament_index_python.packages import get_package_prefix, get_package_share_directory

#: The node executables; composed_robot is a robot's sim bridge and arm executors in one process (--composed).
NODES = [
    "sim_bridge",
    "arm_executor",
    "demo_recorder",
    "learner",
    "reward_evaluator",
    "robot_state_publisher",
    "composed_robot",
]


def resolve_package_uri(uri: str) -> Path:
    """The file a ``package://PKG/PATH`` URI names, found through the ament index as RViz finds it."""
    assert uri.startswith("package://"), uri
    package, _, relative = uri.removeprefix("package://").partition("/")
    return Path(get_package_share_directory(package)) / relative


@pytest.fixture(autouse=True)
def ament_prefix(monkeypatch, installed_prefix):
    # On a ROS install, sourcing setup.bash sets this: this checkout's install, then the venv (ROS, symlearn_msgs).
    monkeypatch.setenv("AMENT_PREFIX_PATH", f"{installed_prefix}{os.pathsep}{sys.prefix}")


def test_package_is_in_the_ament_index(installed_prefix):
    prefix = Path(get_package_prefix("symlearn_ros"))
    assert prefix == installed_prefix
    share = Path(get_package_share_directory("symlearn_ros"))
    assert (share / "package.xml").read_text().count("<name>symlearn_ros</name>") == 1
    assert Path(get_package_share_directory("symlearn_msgs")).is_dir()


@pytest.mark.parametrize("node", NODES)
def test_every_node_has_an_executable_that_ros2run_finds(node):
    exe = Path(get_package_prefix("symlearn_ros")) / "lib" / "symlearn_ros" / node
    assert exe.is_file(), f"{exe} missing from the install"
    assert os.access(exe, os.X_OK), f"{exe} is not executable"
    # ros2run executes the file itself; --help must work without a ROS graph.
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    out = subprocess.run([str(exe), "--help"], capture_output=True, text=True, timeout=60, env=env)
    assert out.returncode == 0, out.stderr
    assert node.split("_")[0] in out.stdout.lower()


def test_installed_urdf_meshes_and_rviz_config_resolve():
    share = Path(get_package_share_directory("symlearn_ros"))
    root = ET.parse(share / "urdf" / "baxter_dual_arm.urdf").getroot()
    uris = {mesh.get("filename") for mesh in root.iter("mesh")}
    assert len(uris) >= 15
    for uri in uris:
        assert resolve_package_uri(uri).is_file(), uri
    rviz = yaml.safe_load((share / "rviz" / "symlearn.rviz").read_text())["Visualization Manager"]
    topics = {d["Topic"]["Value"] for d in rviz["Displays"] if "Topic" in d}
    assert topics == {
        "/camera/color/image_raw",
        "/camera/depth/image_raw",
        "/learner/markers",
        "/demo_recorder/demo_paths",
    }
    kinds = {d["Class"] for d in rviz["Displays"]}
    assert {"rviz_default_plugins/RobotModel", "rviz_default_plugins/TF"} <= kinds and rviz["Global Options"][
        "Fixed Frame"
    ] == "base"

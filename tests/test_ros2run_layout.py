"""The installed layout is the one `ros2 run symlearn_ros <node>` resolves.

ros2run looks the package up in the ament index
(``ament_index_python.get_package_prefix``) and runs the executable of that
name found in ``<prefix>/lib/symlearn_ros/``.
"""

import os
import subprocess
import sys
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_prefix, get_package_share_directory

NODES = ["sim_bridge", "arm_executor", "demo_recorder", "learner", "reward_evaluator"]


@pytest.fixture(autouse=True)
def ament_prefix(monkeypatch):
    # On a ROS install, sourcing setup.bash sets this; the venv is our prefix.
    monkeypatch.setenv("AMENT_PREFIX_PATH", sys.prefix)


def test_package_is_in_the_ament_index():
    prefix = Path(get_package_prefix("symlearn_ros"))
    assert prefix == Path(sys.prefix)
    share = Path(get_package_share_directory("symlearn_ros"))
    assert (share / "package.xml").read_text().count("<name>symlearn_ros</name>") == 1
    assert Path(get_package_share_directory("symlearn_msgs")).is_dir()


@pytest.mark.parametrize("node", NODES)
def test_every_node_has_an_executable_that_ros2run_finds(node):
    exe = Path(get_package_prefix("symlearn_ros")) / "lib" / "symlearn_ros" / node
    assert exe.is_file(), f"{exe} missing: install the project non-editable (make setup)"
    assert os.access(exe, os.X_OK), f"{exe} is not executable"
    # ros2run executes the file itself; --help must work without a ROS graph.
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    out = subprocess.run([str(exe), "--help"], capture_output=True, text=True, timeout=60, env=env)
    assert out.returncode == 0, out.stderr
    assert node.split("_")[0] in out.stdout.lower()

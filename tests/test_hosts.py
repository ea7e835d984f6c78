"""A node system across hosts: the discovery range, the Fast DDS profile and the peers the nodes get.

``symlearn up --discovery subnet`` (README, "Robots on other hosts") gives every node subnet discovery and
the UDP profile without the loopback-only locator; ``--peer HOST`` adds unicast discovery peers for networks
without multicast. Over DDS: two processes with that environment find each other, in a network namespace
with only a loopback interface, so that no discovery traffic of a test leaves this machine; and no peer or
subnet setting leaks into a localhost session. A host runs part of the system (``--nodes``) and joins
another host's domain (``--join``): two launchers on this machine stand in for two hosts.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys

import pytest
from nodesys import SymlearnUp
from reliability_helpers import wait_for, write_teacher_demos

from symlearn_ros.launcher import (
    FASTDDS_PROFILE,
    FASTDDS_SUBNET_PROFILE,
    ROBOT_NODES,
    NodeSystem,
    read_session,
    ros_environment,
)
from symlearn_ros.ros_domain import DomainInUse, pick_domain_id

#: Run in a network namespace of its own: a talker process, then a listener that prints what it heard.
PAIR = """
import subprocess, sys, time
TALKER = (
    "import rclpy\\n"
    "from std_msgs.msg import String\\n"
    "rclpy.init()\\n"
    "node = rclpy.create_node('talker')\\n"
    "pub = node.create_publisher(String, '/hosts_chatter', 10)\\n"
    "while True:\\n"
    "    pub.publish(String(data='from the other host'))\\n"
    "    rclpy.spin_once(node, timeout_sec=0.2)\\n"
)
talker = subprocess.Popen([sys.executable, "-c", TALKER])
try:
    import rclpy
    from std_msgs.msg import String
    rclpy.init()
    node = rclpy.create_node("listener")
    got = []
    node.create_subscription(String, "/hosts_chatter", lambda m: got.append(m.data), 10)
    end = time.monotonic() + 50
    while time.monotonic() < end and not got:
        rclpy.spin_once(node, timeout_sec=0.2)
    print(got[0] if got else "nothing")
finally:
    talker.kill()
    talker.wait()
"""


def test_subnet_discovery_uses_the_udp_profile_on_every_interface_and_the_peers_given():
    env = ros_environment(42, discovery="subnet", peers=["10.0.0.7", "robot-b.local"])
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET" and env["ROS_DOMAIN_ID"] == "42"
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(FASTDDS_SUBNET_PROFILE)
    assert env["ROS_STATIC_PEERS"] == "10.0.0.7;robot-b.local"
    profile = FASTDDS_SUBNET_PROFILE.read_text()
    assert "<useBuiltinTransports>false</useBuiltinTransports>" in profile and "<type>UDPv4</type>" in profile
    assert "127.0.0.1" not in profile
    assert "ROS_STATIC_PEERS" not in ros_environment(42, discovery="subnet")


def test_a_localhost_session_drops_the_callers_peers_and_keeps_the_loopback_profile(monkeypatch):
    monkeypatch.setenv("ROS_STATIC_PEERS", "192.0.2.1")
    env = ros_environment(42)
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST" and "ROS_STATIC_PEERS" not in env
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(FASTDDS_PROFILE)
    assert "ROS_STATIC_PEERS" not in ros_environment(42, transport="shm")


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"discovery": "wan"}, "unknown discovery range 'wan'"),
        ({"peers": ["10.0.0.7"]}, "peers on other hosts need discovery='subnet'"),
    ],
)
def test_bad_discovery_settings_are_refused_with_the_reason(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ros_environment(42, **kwargs)


@pytest.mark.skipif(
    not (shutil.which("unshare") and shutil.which("ip") and os.geteuid() == 0),
    reason="needs root, unshare and ip: subnet discovery is only tested in a network namespace of its own",
)
def test_two_processes_with_subnet_discovery_and_a_static_peer_talk_over_udp():
    env = ros_environment(42, discovery="subnet", peers=["127.0.0.1"])
    heard = subprocess.run(
        ["unshare", "-n", "sh", "-c", 'ip link set lo up && exec "$0" -c "$1"', sys.executable, PAIR],
        env=env,
        capture_output=True,
        text=True,
        timeout=90,
        check=True,
    )
    assert heard.stdout.strip() == "from the other host", heard.stderr[-2000:]


# ================================================== parts of a system, joined
def test_a_host_starts_the_nodes_it_names_by_label_kind_robot_or_group(tmp_path):
    def labels(names: list[str], robots: int = 2) -> list[str]:
        return sorted(NodeSystem(None, tmp_path, labels=names, robots=robots).nodes)

    assert labels(["shared", "robot1"]) == sorted(
        ["learner", "demo_recorder", *(f"robot1_{kind}" for kind in ROBOT_NODES)]
    )
    assert labels(["robots"], robots=1) == sorted(ROBOT_NODES)
    assert labels(["sim_bridge", "robot0_reward_evaluator"]) == sorted(
        ["robot0_sim_bridge", "robot1_sim_bridge", "robot0_reward_evaluator"]
    )
    with pytest.raises(ValueError, match=r"unknown nodes \['robot2'\]; known: .*'robot1'.*'shared'"):
        NodeSystem(None, tmp_path, labels=["robot2"], robots=2)


def test_a_joining_system_takes_the_domain_in_use_and_its_clients_the_sessions_discovery(tmp_path, monkeypatch):
    from symlearn_ros.client import _use_domain

    first = NodeSystem(None, tmp_path / "a", discovery="subnet", peers=("10.0.0.7",))
    try:
        domain = first.reserve()
        with pytest.raises(DomainInUse):
            NodeSystem(domain, tmp_path / "b").reserve()
        joined = NodeSystem(domain, tmp_path / "b", labels=["robots"], join=True, discovery="subnet")
        assert joined.reserve() == domain and joined.env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"
        first.write_session(tmp_path / "data")
    finally:
        first.stop()
    with pytest.raises(ValueError, match="joining a running system needs its domain id"):
        NodeSystem(None, tmp_path / "c", join=True)
    for name in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("FASTRTPS_DEFAULT_PROFILES_FILE", str(FASTDDS_PROFILE))  # restored after the test
    args = argparse.Namespace(data_dir=str(tmp_path / "data"), domain_id=None, discovery=None, peer=[])
    assert _use_domain(args) == domain
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET" and os.environ["ROS_STATIC_PEERS"] == "10.0.0.7"
    args.domain_id = domain + 1  # another domain than the session file's: localhost, as without one
    _use_domain(args)
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST" and "ROS_STATIC_PEERS" not in os.environ


@pytest.mark.timeout(600)
def test_robots_started_by_a_second_launcher_that_joins_take_the_learners_rollouts(tmp_path, monkeypatch):
    """Two ``symlearn up`` as on two hosts (here on one, localhost discovery): the first runs the learner, the
    recorder and robot0, the second joins its domain with robot1 only; a learning run uses both robots."""
    from symlearn_msgs.msg import LearningProgress
    from symlearn_msgs.srv import StartLearning
    from symlearn_ros.client import run_learning
    from symlearn_ros.ros_client import RosClient

    domain = pick_domain_id()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    write_teacher_demos(tmp_path / "a" / "data", "path_plane", 4)
    (tmp_path / "b").mkdir()
    first = SymlearnUp(tmp_path / "a", domain, "--robots", "2", "--nodes", "shared,robot0")
    second = None
    try:
        wait_for(lambda: read_session(first.data) is not None, 120, "the first launcher's session file")
        second = SymlearnUp(tmp_path / "b", domain, "--robots", "2", "--nodes", "robot1", "--join")
        with RosClient("test_join") as client:
            request = StartLearning.Request(
                strategy="RSL", task="path_plane", surface="plane", n_updates=1, n_rollouts=2, seed=5
            )
            final, _ = run_learning(client, request, 600, lambda _m: None, rollouts=False, robots=("robot0", "robot1"))
        assert final.state == LearningProgress.STATE_COMPLETED, final.message
        assert "joining the system running there" in second.output() and "session file none" in second.output()
        for up, robot in ((first, "robot0"), (second, "robot1")):
            assert "-i0000-r" in up.log(f"{robot}_reward_evaluator"), robot  # each scored some of the rollouts
        assert not (second.data / "session.json").exists()
    finally:
        for up in (second, first):
            if up is not None:
                up.close()

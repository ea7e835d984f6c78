"""A node system across hosts: the discovery range, the Fast DDS profile and the peers the nodes get.

``symlearn up --discovery subnet`` (README, "Robots on other hosts") gives every node subnet discovery and
the UDP profile without the loopback-only locator; ``--peer HOST`` adds unicast discovery peers for networks
without multicast. Over DDS: two processes with that environment find each other, in a network namespace
with only a loopback interface, so that no discovery traffic of a test leaves this machine; and no peer or
subnet setting leaks into a localhost session.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import pytest

from symlearn_ros.launcher import FASTDDS_PROFILE, FASTDDS_SUBNET_PROFILE, ros_environment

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

"""Test-wide environment: DDS traffic stays on this machine, on a private domain."""

import os

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
# A domain id of its own per pytest process (0..101 and 215..232 are valid
# for Fast DDS on Linux; 120..199 avoids the common defaults).
os.environ.setdefault("ROS_DOMAIN_ID", str(120 + os.getpid() % 80))
os.environ.setdefault("MPLBACKEND", "Agg")

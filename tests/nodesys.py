"""Helpers for tests that run the real node system in separate processes."""

from __future__ import annotations

import os
import random
import time
from contextlib import contextmanager
from pathlib import Path

from symlearn_ros.client import system_params
from symlearn_ros.launcher import NodeSystem


def free_domain_id() -> int:
    """A domain id for one test's node system (distinct per call in a session)."""
    return random.Random(os.getpid() * 7919 + time.monotonic_ns()).randrange(1, 100)


@contextmanager
def node_system(tmp_path: Path, labels: list[str] | None = None, params: dict | None = None, wait_services: tuple[str, ...] = ()):
    """Start nodes on a private domain; yield (system, client); stop everything after.

    The test process joins the same domain (ROS_DOMAIN_ID is set for it too).
    """
    domain = free_domain_id()
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    data = tmp_path / "data"
    merged = system_params(data)
    for label, values in (params or {}).items():
        merged[label] = {**merged.get(label, {}), **values}
    system = NodeSystem(domain, tmp_path / "logs", merged, labels)
    system.start()
    from symlearn_ros.ros_client import RosClient

    client = RosClient("test_client")
    try:
        for name in wait_services:
            deadline = time.monotonic() + 60
            while not client.node.get_service_names_and_types() or name not in dict(client.node.get_service_names_and_types()):
                if time.monotonic() > deadline:
                    raise RuntimeError(f"{name} did not come up; logs:\n" + "\n".join(system.log_tail(l) for l in system.nodes))
                dead = system.dead()
                if dead:
                    raise RuntimeError(f"{dead} died at start:\n" + "\n".join(system.log_tail(l) for l in dead))
                time.sleep(0.2)
        yield system, client
    finally:
        client.close()
        system.stop()

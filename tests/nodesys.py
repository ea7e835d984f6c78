"""Helpers for tests that run the real node system in separate processes."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

from symlearn_ros.client import system_params
from symlearn_ros.launcher import NodeSystem, read_session


@contextmanager
def node_system(
    tmp_path: Path,
    labels: list[str] | None = None,
    params: dict | None = None,
    wait_services: tuple[str, ...] = (),
    robots: int = 1,
    composed: bool = False,
):
    """Start nodes (of ``robots`` robots; ``composed``: each robot's control loop in one process) on a private
    domain; yield (system, client); stop everything after.

    The test process joins the same domain (ROS_DOMAIN_ID is set for it too).
    """
    data = tmp_path / "data"
    merged = system_params(data)
    for label, values in (params or {}).items():
        merged[label] = {**merged.get(label, {}), **values}
    system = NodeSystem(None, tmp_path / "logs", merged, labels, robots=robots, composed=composed)
    os.environ["ROS_DOMAIN_ID"] = str(system.reserve())
    system.start()
    from symlearn_ros.ros_client import RosClient

    client = RosClient("test_client")
    try:
        for name in wait_services:
            deadline = time.monotonic() + 60
            while not client.node.get_service_names_and_types() or name not in dict(
                client.node.get_service_names_and_types()
            ):
                if time.monotonic() > deadline:
                    raise RuntimeError(
                        f"{name} did not come up; logs:\n" + "\n".join(system.log_tail(label) for label in system.nodes)
                    )
                dead = system.dead()
                if dead:
                    raise RuntimeError(f"{dead} died at start:\n" + "\n".join(system.log_tail(label) for label in dead))
                time.sleep(0.2)
        yield system, client
    finally:
        client.close()
        system.stop()


ROOT = Path(__file__).resolve().parents[1]


def node_running(pid: int) -> bool:
    """Whether ``pid`` is a live (not zombie) node process of this project."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        return state != "Z" and b"symlearn_ros.nodes" in Path(f"/proc/{pid}/cmdline").read_bytes()
    except (OSError, IndexError):
        return False


class SymlearnUp:
    """``symlearn up`` in a process of its own (``python -m symlearn_ros.cli up``), as a user runs it.

    Every node pid it ever reported (its session file is rewritten on each restart) is remembered, so that
    :meth:`close` can stop whatever is left, however the launcher ended.
    """

    def __init__(self, tmp_path: Path, domain: int | None, *extra: str) -> None:
        self.data, self.logs, self.domain = tmp_path / "data", tmp_path / "logs", domain
        self.out = open(tmp_path / "up.out", "w+")
        env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
        chosen = [] if domain is None else ["--domain-id", str(domain)]
        cmd = [
            sys.executable,
            "-m",
            "symlearn_ros.cli",
            "up",
            *chosen,
            "--data-dir",
            str(self.data),
            "--log-dir",
            str(self.logs),
            *extra,
        ]
        self.process = subprocess.Popen(cmd, stdout=self.out, stderr=subprocess.STDOUT, env=env, cwd=ROOT)
        self.seen: set[int] = set()

    def pids(self) -> dict[str, int]:
        """Node pids from the session file (empty before it is written and after a clean stop)."""
        session = read_session(self.data)
        pids = {} if session is None else {label: int(pid) for label, pid in session["pids"].items()}
        self.seen |= set(pids.values())
        return pids

    def output(self) -> str:
        """What the launcher printed so far."""
        return Path(self.out.name).read_text(errors="replace")

    def wait_ready(self, timeout: float = 120.0, lines: dict[str, str] | None = None) -> dict[str, int]:
        """Wait until every node process logged that it is ready (``lines``: its line by label; default
        ``reliability_helpers.READY``); return the pids."""
        from reliability_helpers import READY, wait_for

        lines = READY if lines is None else lines

        def ready() -> bool:
            if self.process.poll() is not None:
                raise AssertionError(f"symlearn up exited ({self.process.returncode}):\n{self.output()}")
            pids = self.pids()
            return len(pids) == len(lines) and all(
                (self.logs / f"{label}.log").is_file()
                and line in (self.logs / f"{label}.log").read_text(errors="replace")
                for label, line in lines.items()
            )

        wait_for(ready, timeout, "every node of symlearn up to be ready", 0.2)
        return self.pids()

    def log(self, label: str) -> str:
        """The whole log of node ``label``."""
        return (self.logs / f"{label}.log").read_text(errors="replace")

    def close(self) -> None:
        """Stop the launcher (SIGINT, as Ctrl-C) and then any node process it left behind."""
        self.pids()
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(timeout=40)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        for pid in self.seen:
            if node_running(pid):
                os.kill(pid, signal.SIGKILL)
        self.out.close()

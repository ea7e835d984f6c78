"""Start, watch and stop the node system as separate processes.

``launch``/``launch_ros`` are not available with the ROS wheels used here, so
this module does what ``launch/symlearn.launch.py`` does on a ROS 2 install:
one process per node (the same modules ``ros2 run symlearn_ros <node>`` runs;
``composed``: each robot's sim bridge and arm executors in one process,
:func:`compose_robots`), namespaces ``left``/``right`` for the two arm executors
(robot K of several: its nodes under ``robotK``, :func:`node_specs`), and the parameters of
``config/symlearn.yaml`` (:func:`params_file`), handed to every node with
``--params-file``, followed by a second file with the session's own values
(data directory, seed, ...). On top it gives the session a private
``ROS_DOMAIN_ID`` (:mod:`symlearn_ros.ros_domain`) with localhost-only
discovery, one DDS transport profile for all, one log file per node, and a
clean stop (SIGINT, then SIGTERM, then SIGKILL). Each node is told the
launcher's pid and ends when the launcher dies
(:func:`symlearn_ros.nodes.common.die_with_launcher`), so no node outlives a
launcher killed in any way. ``symlearn up``, the main job and the end-to-end
tests all use it; :mod:`symlearn_ros.supervisor` restarts nodes that exit.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import yaml

from symlearn_ros.dds_shm import clean_stale_shm
from symlearn_ros.robot_names import remap_rules, robot_namespaces
from symlearn_ros.ros_domain import DomainReservation
from symlearn_ros.share import find_share_file


class NodeSpec(NamedTuple):
    """One node process of the system: its process label (log file, supervisor), module, ROS namespace and name;
    the namespace of the robot it belongs to ("" for a shared node or the only robot), its remapping rules, and
    the nodes it runs if it is a composed process (:func:`compose_robots`; its namespace and name are then the
    first member's)."""

    label: str
    module: str
    namespace: str
    name: str
    robot: str = ""
    remaps: tuple[str, ...] = ()
    members: tuple[NodeSpec, ...] = ()

    @property
    def kind(self) -> str:
        """The label of the node in :data:`NODES` (``robot1_sim_bridge``: ``sim_bridge``)."""
        return self.label.removeprefix(f"{self.robot}_") if self.robot else self.label

    @property
    def executable(self) -> str:
        """The name ``ros2 run symlearn_ros`` and the launch file know the node by (``scripts/nodes/``)."""
        return self.module.rsplit(".", 1)[-1].removesuffix("_node")

    @property
    def fqn(self) -> str:
        """The node's fully qualified ROS name (the key of its section in a params file)."""
        return f"/{self.namespace}/{self.name}" if self.namespace else f"/{self.name}"


#: The nodes of the system.
NODES: list[NodeSpec] = [
    NodeSpec("sim_bridge", "symlearn_ros.nodes.sim_bridge_node", "", "sim_bridge"),
    NodeSpec("robot_state_publisher", "symlearn_ros.nodes.robot_state_publisher", "", "robot_state_publisher"),
    NodeSpec("left_arm_executor", "symlearn_ros.nodes.arm_executor", "left", "arm_executor"),
    NodeSpec("right_arm_executor", "symlearn_ros.nodes.arm_executor", "right", "arm_executor"),
    NodeSpec("demo_recorder", "symlearn_ros.nodes.demo_recorder", "", "demo_recorder"),
    NodeSpec("reward_evaluator", "symlearn_ros.nodes.reward_evaluator", "", "reward_evaluator"),
    NodeSpec("learner", "symlearn_ros.nodes.learner", "", "learner"),
]

#: The labels of :data:`NODES` that every robot has one of; the others (learner, recorder) are shared.
ROBOT_NODES = ("sim_bridge", "robot_state_publisher", "left_arm_executor", "right_arm_executor", "reward_evaluator")


def node_specs(robots: int = 1) -> list[NodeSpec]:
    """The nodes of a system with ``robots`` robots (names: :mod:`symlearn_ros.robot_names`).

    One robot: :data:`NODES` as they are. More: robot K's nodes of :data:`ROBOT_NODES` labelled
    ``robotK_<label>``, under ``/robotK`` with its remapping rules; the shared nodes keep their names and get
    robot0's rules: the learner's stamps follow robot0's clock, and the names the learner and the recorder
    do not give a robot's namespace themselves (:func:`shared_params`) are robot0's.
    """
    namespaces = robot_namespaces(robots)
    if namespaces == [""]:
        return list(NODES)
    specs = []
    for robot in namespaces:
        for spec in NODES:
            if spec.label in ROBOT_NODES:
                namespace = f"{robot}/{spec.namespace}" if spec.namespace else robot
                specs.append(
                    NodeSpec(
                        f"{robot}_{spec.label}", spec.module, namespace, spec.name, robot, tuple(remap_rules(robot))
                    )
                )
    shared = tuple(remap_rules(namespaces[0]))
    return specs + [spec._replace(remaps=shared) for spec in NODES if spec.label not in ROBOT_NODES]


def shared_params(robots: int) -> dict[str, dict[str, Any]]:
    """The shared nodes' parameters for ``robots`` robots, by label (none for one robot): the learner and the
    demo recorder get the robots' namespaces (``robots``; the recorder records the one its ``robot`` names),
    and the learner resets the sim before every rollout (``reset_every_rollout``), so that a result does not
    depend on which robot ran the rollout."""
    if robots == 1:
        return {}
    return {  # a list each: one list twice would be a YAML alias in the session's params file, which rcl refuses
        "learner": {"robots": robot_namespaces(robots), "reset_every_rollout": True},
        "demo_recorder": {"robots": robot_namespaces(robots)},
    }


#: The nodes of a robot that ``symlearn up --composed`` runs in one process (the control loop's three).
COMPOSED_NODES = ("sim_bridge", "left_arm_executor", "right_arm_executor")
#: The process label (kind) of a robot's composed process (robot K of several: ``robotK_composed_robot``).
COMPOSED_LABEL = "composed_robot"
#: Its module (:mod:`symlearn_ros.nodes.composed_robot`).
COMPOSED_MODULE = "symlearn_ros.nodes.composed_robot"


def compose_robots(specs: Sequence[NodeSpec]) -> list[NodeSpec]:
    """``specs`` with each robot's :data:`COMPOSED_NODES` replaced by one composed process, where its sim bridge was.

    The composed process has the label :data:`COMPOSED_LABEL` (``robotK_`` before it for robot K of several),
    the robot's remapping rules, and the replaced nodes as its members, which keep their ROS names.
    """
    out = []
    for spec in specs:
        if spec.kind not in COMPOSED_NODES:
            out.append(spec)
        elif spec.kind == COMPOSED_NODES[0]:
            members = tuple(s for s in specs if s.robot == spec.robot and s.kind in COMPOSED_NODES)
            label = f"{spec.robot}_{COMPOSED_LABEL}" if spec.robot else COMPOSED_LABEL
            out.append(spec._replace(label=label, module=COMPOSED_MODULE, members=members))
    return out


def _names(spec: NodeSpec) -> set[str]:
    """The names that select ``spec`` (:func:`select_nodes`): its and its members' labels and kinds, its robot."""
    return {name for s in (spec, *spec.members) for name in (s.label, s.kind, s.robot) if name}


#: Groups of nodes that a selection (``NodeSystem.labels``, ``symlearn up --nodes``) may name besides labels,
#: kinds (``sim_bridge``: every robot's) and robot namespaces (``robot1``: all of robot1's nodes).
NODE_GROUPS = {
    "shared": lambda spec: spec.kind not in ROBOT_NODES and not spec.members,
    "robots": lambda spec: spec.kind in ROBOT_NODES or bool(spec.members),
}


def select_nodes(specs: Sequence[NodeSpec], wanted: Sequence[str]) -> list[NodeSpec]:
    """The nodes of ``specs`` that ``wanted`` names: labels, kinds, robot namespaces or :data:`NODE_GROUPS`.

    A composed process is selected by its own names and by those of its members.

    Raises
    ------
    ValueError
        If a name is none of these; the message lists the names there are.
    """
    known = set().union(*map(_names, specs)) | set(NODE_GROUPS)
    unknown = set(wanted) - known
    if unknown:
        raise ValueError(f"unknown nodes {sorted(unknown)}; known: {sorted(known)}")
    groups = [NODE_GROUPS[name] for name in wanted if name in NODE_GROUPS]
    return [spec for spec in specs if _names(spec) & set(wanted) or any(in_group(spec) for in_group in groups)]


SESSION_FILE = "session.json"
#: The session's own parameters (per node, over the params file's), written into the log folder.
SESSION_PARAMS_FILE = "params.yaml"
#: Environment variable that names the launcher's pid to each node it starts.
LAUNCHER_PID_ENV = "SYMLEARN_LAUNCHER_PID"

#: Fast DDS profile of the ``"udp"`` transport: user data over UDP on the loopback interface.
FASTDDS_PROFILE = Path(__file__).resolve().parent / "data" / "fastdds_udp_loopback.xml"
#: Fast DDS profile of the ``"udp"`` transport for a system across hosts: UDP on every interface, no shared memory.
FASTDDS_SUBNET_PROFILE = Path(__file__).resolve().parent / "data" / "fastdds_udp.xml"
#: DDS transports of a node system: ``"udp"`` (:data:`FASTDDS_PROFILE`, the default) or ``"shm"``
#: (what rmw_fastrtps picks for localhost discovery without a profile: shared memory, discovery over UDP).
TRANSPORTS = ("udp", "shm")
#: Discovery ranges (``ROS_AUTOMATIC_DISCOVERY_RANGE``): this machine only (the default), or its subnet, for
#: robots and learner on several hosts (README, "Robots on other hosts").
DISCOVERY = ("localhost", "subnet")


def check_network(transport: str, discovery: str, peers: Sequence[str]) -> None:
    """Refuse an unknown transport or discovery range, and peers without subnet discovery (ValueError)."""
    if transport not in TRANSPORTS:
        raise ValueError(f"unknown transport {transport!r}; known: {TRANSPORTS}")
    if discovery not in DISCOVERY:
        raise ValueError(f"unknown discovery range {discovery!r}; known: {DISCOVERY}")
    if peers and discovery != "subnet":
        raise ValueError("peers on other hosts need discovery='subnet'")


def ros_environment(
    domain_id: int, transport: str = "udp", discovery: str = "localhost", peers: Sequence[str] = ()
) -> dict[str, str]:
    """Environment for a node process: its domain, discovery range and DDS ``transport``.

    ``discovery="subnet"`` lets the nodes find participants on other hosts (multicast, and unicast to each of
    ``peers``, host names or addresses, through ``ROS_STATIC_PEERS``); the ``"udp"`` transport then uses
    :data:`FASTDDS_SUBNET_PROFILE`. The caller's own Fast DDS profile is replaced too: the node system's
    guarantees depend on it.
    """
    check_network(transport, discovery, peers)
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = discovery.upper()
    env.pop("ROS_STATIC_PEERS", None)
    if peers:
        env["ROS_STATIC_PEERS"] = ";".join(peers)
    if transport == "udp":
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(
            FASTDDS_PROFILE if discovery == "localhost" else FASTDDS_SUBNET_PROFILE
        )
    else:
        env.pop("FASTRTPS_DEFAULT_PROFILES_FILE", None)
    env.setdefault("PYTHONUNBUFFERED", "1")
    env.setdefault("MPLBACKEND", "Agg")
    return env


def use_ros_environment(domain_id: int, **kwargs: Any) -> dict[str, str]:
    """Give this process (its ROS clients) the environment of :func:`ros_environment` and return it.

    Variables that it leaves out (a caller's ``ROS_STATIC_PEERS`` in a localhost session, the profile of the
    ``shm`` transport) are removed here too, which ``os.environ.update`` alone would keep.
    """
    env = ros_environment(domain_id, **kwargs)
    for name in set(os.environ) - set(env):
        del os.environ[name]
    os.environ.update(env)
    return env


def params_file() -> Path:
    """``config/symlearn.yaml``: every node's parameters in the params-file form, as installed or in the checkout.

    The system's one set of defaults: the launch file hands the same file to each node.
    """
    return find_share_file("config/symlearn.yaml", "config/symlearn.yaml")


def session_params(
    specs: Sequence[NodeSpec], params: dict[str, dict[str, Any]], defaults: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The params-file content of a session's own values, under node names: ``params[label]`` over
    ``params[kind]`` (every robot's node of that kind) over ``params["*"]``; a composed process's members
    (``params["sim_bridge"]`` reaches the sim bridge in it) each get their own section.

    Under node names, not ``/**``: rcl lets a node's own section of an earlier file win over ``/**`` entries.
    A robot's node of a namespace the params file ``defaults`` (its loaded content) does not name
    (``/robot1/sim_bridge``) gets a copy of the section of its kind (``sim_bridge``) first.
    """
    common = params.get("*", {})
    sections = defaults or {}
    out = {}
    for spec in (node for process in specs for node in (process.members or (process,))):
        copied = {}
        if spec.robot:
            fqn = next(n.fqn for n in NODES if n.label == spec.kind)
            copied = (sections.get(fqn) or sections.get(fqn.lstrip("/")) or {}).get("ros__parameters", {})
        values = {**copied, **common, **params.get(spec.kind, {}), **params.get(spec.label, {})}
        out[spec.fqn] = {"ros__parameters": values}
    return out


def node_command(
    module: str,
    namespace: str = "",
    params_files: Sequence[Path] = (),
    remaps: Sequence[str] = (),
    args: Sequence[str] = (),
) -> list[str]:
    """The command line of one node process: the module's own ``args``, then its namespace, remapping rules
    (``from:=to``) and params files (a later one wins over an earlier one)."""
    cmd = [sys.executable, "-m", module, *args, "--ros-args"]
    if namespace:
        cmd += ["-r", f"__ns:=/{namespace}"]
    for rule in remaps:
        cmd += ["-r", rule]
    for path in params_files:
        cmd += ["--params-file", str(path)]
    return cmd


@dataclass
class NodeProcess:
    """One running node: its label, command, process and log file."""

    label: str
    command: list[str]
    log_path: Path
    process: subprocess.Popen[bytes] | None = None

    def start(self, env: dict[str, str]) -> None:
        """(Re)start the process, appending to its log.

        The node runs in a session of its own (a Ctrl-C in the launcher's terminal reaches the launcher only,
        which stops the nodes in order) and ends when the thread that started it ends (the kernel's
        parent-death signal follows the starting thread): start nodes from a thread that outlives them.
        """
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        log = open(self.log_path, "ab")
        env = {**env, LAUNCHER_PID_ENV: str(os.getpid())}
        self.process = subprocess.Popen(
            self.command, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True
        )
        log.close()

    @property
    def pid(self) -> int | None:
        """Process id, or None if never started."""
        return None if self.process is None else self.process.pid

    def alive(self) -> bool:
        """Whether the process is running."""
        return self.process is not None and self.process.poll() is None


@dataclass
class NodeSystem:
    """The node processes of one session.

    Parameters
    ----------
    domain_id : int or None
        ``ROS_DOMAIN_ID`` of every node; None: a free one, picked by :meth:`reserve`.
    log_dir : Path
        One ``<label>.log`` per node, and the session's parameters (:data:`SESSION_PARAMS_FILE`).
    params : dict
        Per-label parameters over those of :func:`params_file`, e.g. ``{"sim_bridge": {"mode": "realtime"}}``;
        the key ``"*"`` applies to every node (e.g. ``data_dir``).
    labels : list of str, optional
        Subset of the nodes to run (:func:`select_nodes`: labels, kinds, robot namespaces, ``shared``,
        ``robots``; default: all).
    transport : str
        DDS transport of every node, one of :data:`TRANSPORTS`.
    discovery : str
        Discovery range of every node, one of :data:`DISCOVERY`; ``subnet`` for a system across hosts.
    peers : tuple of str
        Other hosts' names or addresses for unicast discovery (``discovery="subnet"`` only).
    join : bool
        The nodes join the running system on ``domain_id`` (another launcher on this machine, or on another
        host) instead of reserving a domain of their own.
    robots : int
        Number of simulated robots (:func:`node_specs`); with more than one the learner and the recorder get
        their namespaces (:func:`shared_params`), unless ``params`` says otherwise.
    composed : bool
        Each robot's sim bridge and arm executors run as nodes of one process (:func:`compose_robots`,
        :mod:`symlearn_ros.nodes.composed_robot`), labelled :data:`COMPOSED_LABEL`; else each in its own.
    composed_over_dds : bool
        A composed process hands joint states and effort commands over DDS instead of in-process (its
        ``--over-dds``: the measurement of docs/nodes.md, "Composed mode (training)").
    """

    domain_id: int | None
    log_dir: Path
    params: dict[str, dict[str, Any]] = field(default_factory=dict)
    labels: list[str] | None = None
    transport: str = "udp"
    robots: int = 1
    discovery: str = "localhost"
    peers: tuple[str, ...] = ()
    join: bool = False
    composed: bool = False
    composed_over_dds: bool = False
    nodes: dict[str, NodeProcess] = field(default_factory=dict)
    _reservation: DomainReservation | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        check_network(self.transport, self.discovery, self.peers)
        if self.join and self.domain_id is None:
            raise ValueError("joining a running system needs its domain id")
        specs = compose_robots(node_specs(self.robots)) if self.composed else node_specs(self.robots)
        self.specs = select_nodes(specs, self.labels) if self.labels else specs
        for label, values in shared_params(self.robots).items():
            self.params = {**self.params, label: {**values, **self.params.get(label, {})}}
        files = [params_file(), self.session_params_file]
        for spec in self.specs:
            if spec.members:  # its members' namespaces are set by the process, not by a __ns remapping
                args = ("--robot", spec.robot) if spec.robot else ()
                args += ("--over-dds",) if self.composed_over_dds else ()
                command = node_command(spec.module, "", files, spec.remaps, args)
            else:
                command = node_command(spec.module, spec.namespace, files, spec.remaps)
            self.nodes[spec.label] = NodeProcess(spec.label, command, Path(self.log_dir) / f"{spec.label}.log")

    @property
    def session_params_file(self) -> Path:
        """The session's own parameters (written by :meth:`start`)."""
        return Path(self.log_dir) / SESSION_PARAMS_FILE

    @property
    def env(self) -> dict[str, str]:
        """The environment the nodes run in (once :meth:`reserve` chose the domain)."""
        if self.domain_id is None:
            raise RuntimeError("no domain yet: reserve() or start() first")
        return ros_environment(self.domain_id, self.transport, self.discovery, self.peers)

    def reserve(self) -> int:
        """Reserve the session's domain until :meth:`stop`: ``domain_id``, or a free one; returns it. A system that
        joins another one reserves nothing (its domain is that system's).

        Raises
        ------
        symlearn_ros.ros_domain.DomainInUse
            If ``domain_id`` is in use or reserved on this machine, or no id is free.
        """
        if self._reservation is None and not self.join:
            self._reservation = DomainReservation(self.domain_id)
            self.domain_id = self._reservation.domain_id
        return self.domain_id

    def start(self) -> int:
        """Reserve the domain, write the session's parameters, remove stale Fast DDS shared-memory files, start
        every node; returns how many files were removed."""
        self.reserve()
        self.session_params_file.parent.mkdir(parents=True, exist_ok=True)
        defaults = yaml.safe_load(params_file().read_text()) if self.robots > 1 else None
        content = session_params(self.specs, self.params, defaults)
        self.session_params_file.write_text(yaml.safe_dump(content, sort_keys=False))
        removed = clean_stale_shm()
        for node in self.nodes.values():
            node.start(self.env)
        return removed

    def restart(self, label: str) -> int:
        """Start ``label`` again (after it died or was killed), first removing stale Fast DDS shared-memory files
        (a killed participant leaves its segment behind); returns how many files were removed."""
        node = self.nodes[label]
        if node.alive():
            raise RuntimeError(f"{label} is still running (pid {node.pid})")
        removed = clean_stale_shm()
        node.start(self.env)
        return removed

    def kill(self, label: str, sig: int = signal.SIGKILL) -> None:
        """Send ``sig`` to one node and wait for it to exit."""
        node = self.nodes[label]
        if node.alive():
            os.kill(node.pid, sig)  # type: ignore[arg-type]
            node.process.wait(timeout=30)  # type: ignore[union-attr]

    def dead(self) -> list[str]:
        """Labels of nodes that have exited."""
        return [label for label, node in self.nodes.items() if not node.alive()]

    def stop(self, timeout: float = 10.0) -> dict[str, int | None]:
        """Stop every node: SIGINT, then SIGTERM, then SIGKILL, and give the domain back; return exit codes."""
        for sig, wait in ((signal.SIGINT, timeout), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
            running = [n for n in self.nodes.values() if n.alive()]
            for node in running:
                try:
                    os.killpg(node.pid, sig)  # type: ignore[arg-type]
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + wait
            for node in running:
                try:
                    node.process.wait(timeout=max(0.0, deadline - time.monotonic()))  # type: ignore[union-attr]
                except subprocess.TimeoutExpired:
                    pass  # still running: the next signal follows (past SIGKILL, its exit code is None)
        if self._reservation is not None:
            self._reservation.release()
            self._reservation = None
        return {label: (n.process.returncode if n.process else None) for label, n in self.nodes.items()}

    def write_session(self, data_dir: Path) -> Path:
        """Record domain id, pids and logs so other commands find this session."""
        path = Path(data_dir) / SESSION_FILE
        path.parent.mkdir(parents=True, exist_ok=True)
        info = {
            "domain_id": self.domain_id,
            "log_dir": str(Path(self.log_dir).resolve()),
            "pids": {label: n.pid for label, n in self.nodes.items()},
            "robots": robot_namespaces(self.robots),
            "discovery": self.discovery,
            "peers": list(self.peers),
            "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
        }
        path.write_text(json.dumps(info, indent=2) + "\n")
        return path

    def log_tail(self, label: str, lines: int = 30) -> str:
        """Last lines of a node's log (for error messages)."""
        try:
            return "\n".join(Path(self.nodes[label].log_path).read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""


class StopRequested(Exception):
    """SIGTERM or SIGHUP reached the launcher: stop the node system as Ctrl-C does."""


def _raise_stop(signum: int, _frame: object) -> None:
    raise StopRequested(signal.Signals(signum).name)


def stop_on_signals() -> None:
    """Raise :class:`StopRequested` in the main thread on SIGTERM and SIGHUP, KeyboardInterrupt on SIGINT.

    Python turns only SIGINT into an exception, and not even that when it started with SIGINT ignored (a
    background job of a script): the nodes would then inherit the ignored SIGINT and miss the first step
    of :meth:`NodeSystem.stop` while they start.
    """
    signal.signal(signal.SIGINT, signal.default_int_handler)
    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, _raise_stop)


def read_session(data_dir: Path) -> dict[str, Any] | None:
    """The session written by ``symlearn up`` in ``data_dir``, if any."""
    path = Path(data_dir) / SESSION_FILE
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None

"""The ``symlearn`` command line (docs/design.md section 7).

Subcommands::

    symlearn main [--quick] [--robots N] [--composed]  README's main job (the towel scenario end to end)
    symlearn up [--domain-id N] [--log-dir DIR] [--realtime] [--robots N] [--composed] [--no-respawn]
                [--nodes LIST] [--join] [--discovery {localhost,subnet}] [--peer HOST ...]
    symlearn demo record --task TASK --count K [--seed S] [--robot K]
    symlearn demo list [--task TASK]
    symlearn demo delete NAME
    symlearn demo import BAG --task TASK [--params FILE]
    symlearn learn --strategy {DL,SL,RSL} --task TASK [--surface KIND] --updates N --rollouts R
                   [--reuse R] [--epsilon E] [--seed S] [--resume RUN_ID]
    symlearn status [--run-id RUN_ID]
    symlearn stop
    symlearn experiment table1 [...] --out DIR
    symlearn experiment table2 [...] --out DIR

Commands that talk to a running system find it by ``--domain-id``, else
``ROS_DOMAIN_ID``, else the session file ``symlearn up`` wrote in the data
directory, with that file's discovery range unless ``--discovery`` says
otherwise (``--peer`` for hosts beyond multicast). Modules are imported lazily so that the ROS-free commands never
import rclpy. The commands that need the simulator (``main``, ``experiment
table2``) are entry points of the group :data:`COMMAND_GROUP` that the
project's packaging registers for ``sim_bridge``: the library never imports
the simulator.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import sys
from collections.abc import Sequence
from types import ModuleType

from symlearn_ros.launcher import DISCOVERY

TASKS = ["path_plane", "path_sphere", "path_cylinder", "valve", "towel_fold"]
STRATEGIES = ["DL", "SL", "RSL"]
SURFACES = ["auto", "plane", "sphere", "cylinder", "composed"]
#: ``--composed`` of ``symlearn up`` and ``symlearn main`` (:mod:`symlearn_ros.nodes.composed_robot`).
COMPOSED_HELP = (
    "run each robot's sim bridge and arm executors as nodes of one process, with the control-rate hand-off "
    "in-process (composition, faster lockstep for training; default: one process per node, as on a robot)"
)
#: Entry-point group of the command modules (``main``, ``experiment.table1``, ``experiment.table2``).
COMMAND_GROUP = "symlearn_ros.commands"


def command_module(name: str) -> ModuleType:
    """The module of the registered command ``name`` (an entry point of :data:`COMMAND_GROUP`).

    Raises
    ------
    SystemExit
        If no installed package registers ``name`` (the project is not installed).
    """
    found = {ep.name: ep for ep in importlib.metadata.entry_points(group=COMMAND_GROUP)}
    if name not in found:
        raise SystemExit(
            f"symlearn: no command {name!r} is registered under the entry points {COMMAND_GROUP!r}; "
            "install the project (make setup, or pip install .), which registers it"
        )
    return found[name].load()


def _robot_count(text: str) -> int:
    """``--robots``: a number of robots, at least 1."""
    count = int(text)
    if count < 1:
        raise argparse.ArgumentTypeError(f"at least 1 robot, got {count}")
    return count


def _add_discovery_options(p: argparse.ArgumentParser, default: str | None) -> None:
    p.add_argument(
        "--discovery",
        choices=DISCOVERY,
        default=default,
        help="DDS discovery range: this machine only, or its subnet for a system across hosts "
        f"(default: {default or 'the session file, else localhost'})",
    )
    p.add_argument(
        "--peer",
        action="append",
        default=[],
        metavar="HOST",
        help="another host of the system, for unicast discovery where multicast does not pass (repeatable; "
        "with --discovery subnet)",
    )


def _add_session_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--domain-id", type=int, default=None, help="ROS_DOMAIN_ID of the running system (default: env or session file)"
    )
    p.add_argument("--data-dir", default=None, help="data directory (default: $SYMLEARN_DATA_DIR or ./symlearn_data)")
    p.add_argument("--timeout", type=float, default=60.0, help="seconds to wait for the system to answer")
    _add_discovery_options(p, None)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``symlearn``."""
    parser = argparse.ArgumentParser(
        prog="symlearn", description="Symmetry-exploiting RL of bimanual tasks (ProMPs + REPS) on ROS 2."
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser(
        "main", help="README's main job: bring up the nodes, demonstrate, learn (RSL and DL), write a report"
    )
    p.add_argument("--out", default=None, help="report folder (default: symlearn_data/main-<timestamp>)")
    p.add_argument("--quick", action="store_true", help="fewer rollouts, for a smoke run")
    p.add_argument("--seed", type=int, default=0, help="seed of the demonstrations, the learning and the simulation")
    p.add_argument("--robots", type=_robot_count, default=1, help="simulated robots the rollouts run on (default 1)")
    p.add_argument("--composed", action="store_true", help=COMPOSED_HELP)
    p.set_defaults(command_name="main")

    p = sub.add_parser("up", help="start every node; Ctrl-C stops all")
    p.add_argument(
        "--domain-id",
        type=int,
        default=None,
        help="ROS_DOMAIN_ID (default: a random free one in 1-101); one in use or reserved on this machine is refused",
    )
    p.add_argument("--log-dir", default=None, help="one log file per node (default: <data-dir>/logs/<timestamp>)")
    p.add_argument(
        "--data-dir", default=None, help="demos, runs and reports (default: $SYMLEARN_DATA_DIR or ./symlearn_data)"
    )
    p.add_argument(
        "--realtime", action="store_true", help="run the simulation in real time instead of lockstep on sim time"
    )
    p.add_argument("--seed", type=int, default=0, help="simulation seed")
    p.add_argument(
        "--robots",
        type=_robot_count,
        default=1,
        help="simulated robots, each its own sim bridge, executors and reward evaluator under /robot0, /robot1, ... "
        "(default 1: no namespace)",
    )
    p.add_argument("--composed", action="store_true", help=COMPOSED_HELP)
    p.add_argument(
        "--no-respawn", action="store_true", help="do not restart a node that exits: stop every node instead"
    )
    p.add_argument(
        "--nodes",
        type=lambda text: [name for name in text.split(",") if name],
        default=None,
        metavar="LIST",
        help="start only these nodes (comma-separated labels, kinds such as sim_bridge, robot namespaces such as "
        "robot1, or the groups shared and robots; default: all)",
    )
    p.add_argument(
        "--join",
        action="store_true",
        help="add the nodes to the system already running on --domain-id (here or on another host) instead of "
        "reserving a domain",
    )
    _add_discovery_options(p, "localhost")
    p.set_defaults(module="symlearn_ros.client", func_name="cmd_up")

    p = sub.add_parser("demo", help="kinesthetic demonstrations")
    dsub = p.add_subparsers(dest="demo_command", required=True)
    d = dsub.add_parser("record", help="the scripted teacher demonstrates K times while the recorder records")
    d.add_argument("--task", required=True, choices=TASKS)
    d.add_argument("--count", type=int, required=True, help="number of demonstrations (>= 2 for learning)")
    d.add_argument("--seed", type=int, default=0, help="seed of the first demonstration (then seed+1, ...)")
    d.add_argument(
        "--robot",
        type=int,
        default=0,
        help="the robot that demonstrates and is recorded, 0 to N-1 of symlearn up --robots N (default 0)",
    )
    _add_session_options(d)
    d.set_defaults(module="symlearn_ros.client", func_name="cmd_demo_record")
    d = dsub.add_parser("list", help="list recorded demonstrations")
    d.add_argument("--task", default="", help="only this task")
    _add_session_options(d)
    d.set_defaults(module="symlearn_ros.client", func_name="cmd_demo_list")
    d = dsub.add_parser("delete", help="delete one demonstration")
    d.add_argument("name")
    _add_session_options(d)
    d.set_defaults(module="symlearn_ros.client", func_name="cmd_demo_delete")
    d = dsub.add_parser(
        "import", help="a demonstration from a rosbag2 bag recorded elsewhere (joint states, gripper poses or TF)"
    )
    d.add_argument("bag", help="rosbag2 bag folder (MCAP or sqlite3), or its .mcap / .db3 file")
    d.add_argument("--task", required=True, choices=TASKS)
    d.add_argument(
        "--params",
        default=None,
        help="ROS 2 parameter file (demo_import: ros__parameters:): source, topics, joint_map, frames, motion",
    )
    d.add_argument("--data-dir", default=None, help="data directory (default: $SYMLEARN_DATA_DIR or ./symlearn_data)")
    d.add_argument(
        "--robot-dir", default=None, help="folder with baxter_dual_arm.urdf/.yaml (default: the installed one)"
    )
    d.set_defaults(module="symlearn_ros.demo_import_cli", func_name="cmd_demo_import")

    p = sub.add_parser("learn", help="start learning on the running system and follow its progress")
    p.add_argument("--strategy", required=True, choices=STRATEGIES)
    p.add_argument("--task", required=True, choices=TASKS)
    p.add_argument("--surface", default="auto", choices=SURFACES)
    p.add_argument("--updates", type=int, required=True, help="policy updates")
    p.add_argument("--rollouts", type=int, required=True, help="rollouts per update")
    p.add_argument("--reuse", type=int, default=0, help="rollouts of the previous update reused by REPS")
    p.add_argument("--epsilon", type=float, default=0.0, help="REPS KL bound (0: the task's default)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--resume", default="", metavar="RUN_ID", help="resume this run from its last checkpoint")
    _add_session_options(p)
    p.set_defaults(module="symlearn_ros.client", func_name="cmd_learn")

    p = sub.add_parser("status", help="state of a learning run")
    p.add_argument("--run-id", default="")
    _add_session_options(p)
    p.set_defaults(module="symlearn_ros.client", func_name="cmd_status")

    p = sub.add_parser("stop", help="stop the current learning run (it can be resumed)")
    _add_session_options(p)
    p.set_defaults(module="symlearn_ros.client", func_name="cmd_stop")

    p = sub.add_parser("experiment", help="the paper's studies (ROS-free)")
    esub = p.add_subparsers(dest="experiment", required=True)
    # Their options belong to the experiment modules; main() hands over the arguments.
    esub.add_parser("table1", help="the simulation study of Table I (path following, DL vs SL/RSL)")
    esub.add_parser("table2", help="the towel-folding study of Table II (DL vs RSL)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``symlearn`` console script."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    # Experiment modules own their options: parse in two passes.
    if len(args_list) >= 2 and args_list[0] == "experiment" and args_list[1] in ("table1", "table2"):
        module = command_module(f"experiment.{args_list[1]}")
        sub = argparse.ArgumentParser(prog=f"symlearn experiment {args_list[1]}")
        module.add_arguments(sub)
        return int(module.run(sub.parse_args(args_list[2:])) or 0)
    args = parser.parse_args(args_list)
    module = (
        command_module(args.command_name) if hasattr(args, "command_name") else importlib.import_module(args.module)
    )
    func = getattr(module, getattr(args, "func_name", "run"))
    try:
        return int(func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

"""The ``symlearn`` subcommands that run or talk to the node system.

``up`` starts every node (see :mod:`symlearn_ros.launcher`); the others are
thin clients of the running nodes' services, actions and topics, used the way
``ros2 service call`` / ``ros2 action send_goal`` would be.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from threading import Event

from symlearn_ros.launcher import NodeSystem, StopRequested, read_session, stop_on_signals, use_ros_environment
from symlearn_ros.robot_names import robot_name
from symlearn_ros.ros_domain import DomainInUse
from symlearn_ros.supervisor import NO_RESPAWN, RespawnPolicy, Supervisor

DEFAULT_DATA_DIR = "symlearn_data"


def data_dir_of(args: argparse.Namespace) -> Path:
    """``--data-dir``, else ``$SYMLEARN_DATA_DIR``, else ``./symlearn_data``."""
    return Path(getattr(args, "data_dir", None) or os.environ.get("SYMLEARN_DATA_DIR") or DEFAULT_DATA_DIR)


def _use_domain(args: argparse.Namespace) -> int:
    """Select the ROS domain of the running system for this process, and its discovery range and peers: the
    options', else those of the session file if it is of that domain, else localhost."""
    session = read_session(data_dir_of(args)) or {}
    domain = getattr(args, "domain_id", None)
    if domain is None and os.environ.get("ROS_DOMAIN_ID"):
        domain = int(os.environ["ROS_DOMAIN_ID"])
    if domain is None:
        if not session:
            raise SystemExit(
                "no running system found: pass --domain-id, set ROS_DOMAIN_ID, or start one with `symlearn up` "
                f"(session file in {data_dir_of(args)})"
            )
        domain = int(session["domain_id"])
    ours = session if session.get("domain_id") == domain else {}
    discovery = getattr(args, "discovery", None) or ours.get("discovery", "localhost")
    peers = getattr(args, "peer", None) or ours.get("peers", [])
    try:
        use_ros_environment(domain, discovery=discovery, peers=peers)  # as the nodes have it
    except ValueError as exc:
        raise SystemExit(f"symlearn: {exc}") from exc
    return domain


def session_robots(args: argparse.Namespace) -> list[str]:
    """The robots' namespaces of the session ``symlearn up`` wrote in the data directory (``[""]``: one robot, or
    no session file)."""
    return list((read_session(data_dir_of(args)) or {}).get("robots") or [""])


def _client():
    from symlearn_ros.ros_client import RosClient

    return RosClient()


def system_params(data_dir: Path, realtime: bool = False, seed: int = 0) -> dict[str, dict[str, object]]:
    """Parameters of every node for a session on ``data_dir``."""
    sim = {"seed": seed}
    if realtime:
        sim["mode"] = "realtime"
    return {"*": {"data_dir": str(data_dir.resolve())}, "sim_bridge": sim}


def cmd_up(args: argparse.Namespace) -> int:
    """``symlearn up``: start every node, restart those that exit (unless ``--no-respawn``), stop all on Ctrl-C,
    SIGTERM or SIGHUP, or when a node exits more often than the respawn policy allows (exit code 1).
    A ``--domain-id`` in use or reserved on this machine is refused (exit code 1), unless ``--join`` adds the nodes
    to the system running on it; bad node names or discovery settings too (exit code 2)."""
    data = data_dir_of(args)
    log_dir = Path(args.log_dir) if args.log_dir else data / "logs" / time.strftime("%Y%m%d-%H%M%S")
    params = system_params(data, args.realtime, args.seed)
    params["learner"] = {"resume_interrupted": not args.no_respawn}  # a restarted learner goes on with its run
    try:
        system = NodeSystem(
            args.domain_id,
            log_dir,
            params,
            args.nodes,
            robots=args.robots,
            composed=args.composed,
            discovery=args.discovery,
            peers=tuple(args.peer),
            join=args.join,
        )
    except ValueError as exc:
        print(f"symlearn: {exc}", file=sys.stderr)
        return 2
    try:
        domain = system.reserve()
    except DomainInUse as exc:
        print(f"symlearn: {exc}; choose another --domain-id, or leave it out for a free one", file=sys.stderr)
        return 1
    policy = NO_RESPAWN if args.no_respawn else RespawnPolicy()

    def report(message: str) -> None:
        print(f"symlearn: {message}", file=sys.stderr, flush=True)

    def write_session(_label: str = "") -> Path | None:  # a joining system's clients use the joined one's file
        return None if args.join else system.write_session(data)

    supervisor = Supervisor(system, policy, report, on_restart=write_session)
    stop_on_signals()
    session: Path | None = None  # written once the nodes are started
    try:
        removed = system.start()
        session = write_session()
        reach = "localhost only" if args.discovery == "localhost" else "subnet discovery"
        reach += f", peers {', '.join(args.peer)}" if args.peer else ""
        joined = ", joining the system running there" if args.join else ""
        robots = "1 robot" if args.robots == 1 else f"{args.robots} robots"
        robots += ", composed (sim bridge and arm executors in one process per robot)" if args.composed else ""
        print(
            f"symlearn: {len(system.nodes)} nodes up on ROS_DOMAIN_ID={domain} ({reach}{joined}); {robots}; "
            f"logs in {log_dir}"
        )
        print(f"  session file {session or 'none (joined)'}; in another shell: export ROS_DOMAIN_ID={domain}")
        if removed:
            print(f"  removed {removed} stale Fast DDS shared-memory files of processes that no longer exist")
        respawn = (
            "off"
            if args.no_respawn
            else f"at most {policy.max_restarts} restarts per node within {policy.window:.0f} s"
        )
        print(f"  a node that exits is restarted ({respawn}); Ctrl-C stops every node", flush=True)
        report(supervisor.run())  # returns when a node exited once more than the policy allows
        return 1
    except KeyboardInterrupt:
        print("symlearn: stopping")
        return 0
    except StopRequested as exc:
        print(f"symlearn: {exc}: stopping")
        return 0
    finally:
        for sig in (signal.SIGTERM, signal.SIGHUP):  # a second one ends the launcher, and the nodes with it
            signal.signal(sig, signal.SIG_DFL)
        codes = system.stop()
        if session is not None:
            session.unlink(missing_ok=True)
        print("symlearn: stopped " + ", ".join(f"{k} ({v})" for k, v in codes.items()), flush=True)


def record_demos(
    client, task: str, count: int, seed: int, timeout: float = 120.0, log=print, robot: str = ""
) -> list[str]:
    """Reset, record and demonstrate ``count`` times on the robot in namespace ``robot`` ("": the only one),
    which the recorder records; returns the saved demo messages.

    Raises
    ------
    RosError
        If a step fails (the message says which).
    """
    from std_srvs.srv import Trigger

    from symlearn_msgs.action import Demonstrate
    from symlearn_msgs.srv import ResetSim
    from symlearn_ros.ros_client import RosError

    client.set_parameters("/demo_recorder", {"task": task, "robot": robot}, timeout)
    saved = []
    for i in range(count):
        reset = client.call(
            ResetSim,
            robot_name(robot, "/sim_bridge/reset"),
            ResetSim.Request(task=task, seed=seed, demo_index=i, demo_count=count),
            timeout,
        )
        if not reset.success:
            raise RosError(reset.message)
        time.sleep(0.2)  # let the hold re-latch at the new pose before recording
        start = client.call(Trigger, "/demo_recorder/start", Trigger.Request(), timeout)
        if not start.success:
            raise RosError(start.message)
        status, result = client.send_goal(
            Demonstrate,
            robot_name(robot, "/sim_bridge/demonstrate"),
            Demonstrate.Goal(task=task, seed=seed, index=i, count=count),
            timeout,
        )
        stop = client.call(Trigger, "/demo_recorder/stop", Trigger.Request(), timeout)
        if not result.success:
            raise RosError(f"demonstration {i} failed: {result.message}")
        if not stop.success:
            raise RosError(stop.message)
        log(f"  demo {i + 1}/{count}: {stop.message}")
        saved.append(stop.message)
    return saved


def session_robot(args: argparse.Namespace) -> str:
    """The namespace of robot ``args.robot`` of the session (``--robot K``).

    Raises
    ------
    SystemExit
        If the session has no robot K.
    """
    robots = session_robots(args)
    if not 0 <= args.robot < len(robots):
        count = f"{len(robots)} robots, 0 to {len(robots) - 1}" if len(robots) > 1 else "one robot, 0"
        raise SystemExit(f"error: no robot {args.robot} in this session: it has {count} (symlearn up --robots N)")
    return robots[args.robot]


def cmd_demo_record(args: argparse.Namespace) -> int:
    """``symlearn demo record``."""
    if args.count < 1:
        raise SystemExit("--count must be at least 1")
    robot = session_robot(args)
    _use_domain(args)
    from symlearn_ros.ros_client import RosError

    with _client() as client:
        on = f" on {robot}" if robot else ""
        print(f"recording {args.count} demonstration(s) of {args.task} with the scripted teacher{on}")
        try:
            record_demos(client, args.task, args.count, args.seed, args.timeout, robot=robot)
        except RosError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
    return 0


def cmd_demo_list(args: argparse.Namespace) -> int:
    """``symlearn demo list``."""
    _use_domain(args)
    from symlearn_msgs.srv import ListDemos

    with _client() as client:
        r = client.call(ListDemos, "/demo_recorder/list", ListDemos.Request(task=args.task), args.timeout)
    if not r.names:
        print("no demonstrations")
    for name, task, n, d, bag in zip(r.names, r.tasks, r.n_samples, r.durations, r.bag_paths):
        print(f"{name:24s} {task:16s} {n:6d} samples {d:7.2f} s  {bag}")
    return 0


def cmd_demo_delete(args: argparse.Namespace) -> int:
    """``symlearn demo delete NAME``."""
    _use_domain(args)
    from symlearn_msgs.srv import DeleteDemo

    with _client() as client:
        r = client.call(DeleteDemo, "/demo_recorder/delete", DeleteDemo.Request(name=args.name), args.timeout)
    print(r.message)
    return 0 if r.success else 1


STATE_NAMES = {0: "idle", 1: "starting", 2: "running", 3: "completed", 4: "stopped", 5: "failed"}


def format_progress(msg) -> str:
    """One line per update of a LearningProgress message."""
    return (
        f"[{msg.run_id}] update {msg.update_index}/{msg.n_updates} {STATE_NAMES.get(msg.state, msg.state)}: "
        f"mean reward {msg.mean_reward:.4g} (95% CI {msg.ci95_low:.4g} .. {msg.ci95_high:.4g}), "
        f"{len(msg.rewards)} rollouts, KL {msg.kl:.3g}" + (f" - {msg.message}" if msg.message else "")
    )


def format_rollout_reward(msg, run_id: str) -> str:
    """One line per scored rollout of a RolloutReward message (its id without the run id prefix)."""
    name = msg.rollout_id[len(run_id) + 1 :] if msg.rollout_id.startswith(run_id + "-") else msg.rollout_id
    if not msg.success:
        return f"  rollout {name}: not scored ({msg.message})"
    terms = ", ".join(f"{n} {v:.3g}" for n, v in zip(msg.term_names, msg.term_values))
    return f"  rollout {name}: reward {msg.reward:.4g}" + (f" ({terms})" if terms else "")


def _learner_gids(client) -> set[bytes]:
    """Endpoint ids of the ``/learner/progress`` publishers the client knows: one per learner process seen."""
    return {bytes(info.endpoint_gid) for info in client.node.get_publishers_info_by_topic("/learner/progress")}


def _resume_after_restart(client, run_id: str, log):
    """After a learner restart: resume ``run_id`` unless the new learner already did.

    Returns
    -------
    (bool, LearningProgress or None)
        False while the new learner does not answer yet; True once it did, with the run's final progress
        if the run has ended meanwhile.

    Raises
    ------
    RosError
        If the learner refuses to resume a run that has not ended.
    """
    from symlearn_msgs.srv import LearningStatus, StartLearning
    from symlearn_ros.ros_client import RosError

    try:
        response = client.call(
            StartLearning, "/learner/start_learning", StartLearning.Request(resume_run_id=run_id), 10.0
        )
        if response.accepted:
            log(f"the learner was restarted; run {run_id} resumed: {response.message}")
            return True, None
        if f"run {run_id} is still running" in response.message:  # the new learner resumed it on its own
            log(f"the learner was restarted and resumed run {run_id} on its own")
            return True, None
        status = client.call(LearningStatus, "/learner/status", LearningStatus.Request(run_id=run_id), 10.0)
    except RosError:
        return False, None
    if status.found and status.progress.state != status.progress.STATE_RUNNING:
        return True, status.progress
    raise RosError(f"the learner was restarted and does not resume run {run_id}: {response.message}")


def run_learning(client, request, timeout: float, log=print, rollouts: bool = True, robots: Sequence[str] = ("",)):
    """Start a run, print its progress until it ends; returns the final LearningProgress.

    One line per update (``/learner/progress``) and, with ``rollouts``, one per
    scored rollout (``/reward_evaluator/rewards`` of each robot of ``robots``, their namespaces). A learner restarted
    meanwhile (by the supervisor of ``symlearn up``; its ``/learner/progress``
    publisher is a new one) is asked to resume the run, which goes on at its
    last checkpoint.

    Raises
    ------
    RosError
        If the learner refuses the request or the run does not end within ``timeout``.
    """
    from symlearn_msgs.msg import LearningProgress, RolloutReward
    from symlearn_msgs.srv import StartLearning
    from symlearn_ros.nodes.common import LATCHED_QOS
    from symlearn_ros.ros_client import RosError

    done = Event()
    box: dict[str, object] = {}

    def on_progress(msg: LearningProgress) -> None:
        run_id = box.get("run_id")
        if run_id is None or msg.run_id != run_id or box.get("last") == (msg.update_index, msg.state):
            return
        box["last"] = (msg.update_index, msg.state)
        log(format_progress(msg))
        if msg.state in (
            LearningProgress.STATE_COMPLETED,
            LearningProgress.STATE_STOPPED,
            LearningProgress.STATE_FAILED,
        ):
            box["final"] = msg
            done.set()

    def on_reward(msg: RolloutReward) -> None:
        run_id = box.get("run_id")
        if run_id is not None and msg.rollout_id.startswith(f"{run_id}-"):
            log(format_rollout_reward(msg, run_id))

    subs = [client.subscribe(LearningProgress, "/learner/progress", on_progress, LATCHED_QOS)]
    if rollouts:
        subs += [
            client.subscribe(RolloutReward, robot_name(robot, "/reward_evaluator/rewards"), on_reward, 10)
            for robot in robots
        ]
    try:
        response = client.call(StartLearning, "/learner/start_learning", request, 60.0)
        if not response.accepted:
            raise RosError(f"learner refused: {response.message}")
        box["run_id"] = response.run_id
        log(f"run {response.run_id} started: {response.message}")
        deadline = time.monotonic() + timeout
        seen = _learner_gids(client)
        while (
            not seen and not done.wait(0.1) and time.monotonic() < deadline
        ):  # the learner's publisher, discovered with its service
            seen = _learner_gids(client)
        restarted = False
        while not done.wait(1.0):
            if time.monotonic() > deadline:
                raise RosError(f"run {response.run_id} did not finish within {timeout:.0f} s")
            current = _learner_gids(client)
            restarted |= bool(current - seen)
            seen |= current
            if restarted:
                answered, final = _resume_after_restart(client, response.run_id, log)
                restarted = not answered
                if final is not None:
                    box["final"] = final
                    break
    finally:
        for sub in subs:
            client.node.destroy_subscription(sub)
    return box["final"], response


def cmd_learn(args: argparse.Namespace) -> int:
    """``symlearn learn``: start learning and follow it; exit 0 when the run completes."""
    _use_domain(args)
    from symlearn_msgs.msg import LearningProgress
    from symlearn_msgs.srv import LearningStatus, StartLearning
    from symlearn_ros.ros_client import RosError

    request = StartLearning.Request(
        strategy=args.strategy,
        surface=args.surface,
        task=args.task,
        n_updates=max(args.updates, 0),
        n_rollouts=max(args.rollouts, 0),
        n_reuse=max(args.reuse, 0),
        epsilon=args.epsilon,
        seed=args.seed,
        resume_run_id=args.resume,
    )
    with _client() as client:
        try:
            final, response = run_learning(
                client, request, timeout=max(args.timeout, 24 * 3600.0), robots=session_robots(args)
            )
        except RosError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
        status = client.call(LearningStatus, "/learner/status", LearningStatus.Request(run_id=response.run_id), 30.0)
    print(f"run {response.run_id} {STATE_NAMES.get(final.state)}; report folder: {status.run_dir}")
    return 0 if final.state == LearningProgress.STATE_COMPLETED else 1


def cmd_status(args: argparse.Namespace) -> int:
    """``symlearn status``."""
    _use_domain(args)
    from symlearn_msgs.srv import LearningStatus

    with _client() as client:
        r = client.call(LearningStatus, "/learner/status", LearningStatus.Request(run_id=args.run_id), args.timeout)
    if not r.found:
        print(r.message or "no such run")
        return 1
    print(format_progress(r.progress))
    if r.message:
        print(r.message)
    print(f"run folder: {r.run_dir}")
    return 0


def cmd_stop(args: argparse.Namespace) -> int:
    """``symlearn stop``."""
    _use_domain(args)
    from std_srvs.srv import Trigger

    with _client() as client:
        r = client.call(Trigger, "/learner/stop", Trigger.Request(), args.timeout)
    print(r.message)
    return 0 if r.success else 1

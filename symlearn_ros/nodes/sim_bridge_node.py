"""sim_bridge: the simulated dual-arm Baxter that stands in for the hardware.

Integrates both arms with Pinocchio forward dynamics under effort commands
(ros2_control forward-command convention: ``std_msgs/Float64MultiArray`` of 7
torques on ``/left_effort_controller/commands`` and
``/right_effort_controller/commands``), holds the towel and renders the roof
Kinect; publishes ``/joint_states``, ``/clock`` and ``/robot_description``; the
camera topics come from the node ``sim_camera`` in the same process (on a DDS
participant of its own, see :class:`SimCamera`). Resets, demonstration starts
and gripper commands (timed, :mod:`~symlearn_ros.nodes.gripper`) take effect at
a step boundary (:class:`StepEvents`), each logged with its step.

Modes (parameter ``mode``):

* ``lockstep`` (default, deterministic): after publishing the joint state of
  step k the bridge waits until both arms' commands for that state arrived,
  then integrates. An arm whose command does not come within
  ``command_timeout`` seconds (wall time) gets its last command held (logged)
  and is not waited for again until it sends (a dead or hung executor does not
  stall the clock and the other arm); an arm with no executor running is not
  waited for. A run is deterministic as long as no such hold happens (a
  hold needs a lost sample or a process stalled for ``command_timeout``;
  each is logged; so is a gripper command that came after its time).
* ``realtime``: steps on a wall-clock timer and uses the newest commands.

In both modes a watchdog holds the arms (gravity compensation plus damping,
so they come to rest instead of falling) when an arm's commands are older
than ``watchdog_timeout`` seconds of sim time; torque saturation and joint
limits are enforced on every step whatever arrives. With nothing to do, the
lockstep slows to ``idle_rate`` steps per wall second (:mod:`~symlearn_ros.nodes.idle`).
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from rclpy.action import ActionServer, CancelResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.time_source import USE_SIM_TIME_NAME
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Float64MultiArray, String
from trajectory_msgs.msg import JointTrajectory

from sim_bridge.world import SimWorld
from symlearn_msgs.action import Demonstrate
from symlearn_msgs.srv import ResetSim
from symlearn_ros.nodes.cdr import EffortCommandCodec, JointStateCodec
from symlearn_ros.nodes.common import (
    CONTROL_QOS,
    CONTROL_SUB_QOS,
    IMAGE_QOS,
    LATCHED_QOS,
    Param,
    declare_parameters,
    run_node,
    sec_to_time,
    time_to_ns,
)
from symlearn_ros.nodes.gripper import read_gripper_command
from symlearn_ros.nodes.idle import RESET_HOLD, IdlePacer, watch_arm_goals
from symlearn_ros.nodes.rt_loop import FastTake, RtLoopNode
from symlearn_ros.robot.model import ARMS, DualArmModel, find_robot_dir

PARAMS = [
    Param(
        "mode",
        "lockstep",
        "lockstep (advance when both arms' commands arrived; deterministic) or realtime",
        choices=("lockstep", "realtime"),
    ),
    Param(
        "control_rate",
        500.0,
        "control rate [Hz]: one joint state out, one effort command per arm in",
        range=(10.0, 10000.0),
    ),
    Param(
        "physics_substeps",
        1,
        "physics steps per control period (1: the 2 ms control period; the integrator is stable there, see "
        "sim_bridge.dynamics)",
        range=(1, 100),
    ),
    Param(
        "command_timeout",
        0.5,
        "lockstep: wall seconds to wait for an arm's command before holding its last one",
        range=(0.001, 60.0),
    ),
    Param(
        "watchdog_timeout",
        0.1,
        "sim seconds without a new command after which an arm is held (damped to rest)",
        range=(0.001, 10.0),
    ),
    Param("clock_rate", 100.0, "rate of /clock messages [Hz of sim time]", range=(1.0, 1000.0)),
    Param(
        "joint_state_rate",
        100.0,
        "rate of /joint_states [Hz of sim time] while the arm executors take every state in-process "
        "(composed_robot) and no demonstration plays (then: every control step); the recorder keeps 100 Hz, TF "
        "50 Hz. Executors over DDS need every state: it is then published at the control rate whatever this says",
        range=(1.0, 10000.0),
    ),
    Param(
        "camera_rate",
        5.0,
        "rate of the Kinect images [Hz of sim time] while a towel scene is loaded",
        range=(0.1, 100.0),
    ),
    Param("camera_noise", True, "Kinect-like depth noise and dropouts"),
    Param("seed", 0, "seed of the cloth and the camera noise", range=(0, 2**31 - 1)),
    Param("task", "", "task whose scene is loaded at start (e.g. towel_fold)"),
    Param("robot_dir", "", "folder with baxter_dual_arm.urdf/.yaml (default: installed share/symlearn_ros/urdf)"),
    Param(
        "idle_rate",
        10.0,
        "lockstep, with no arm goal, demonstration, reset or gripper command: at most this many control steps per "
        "wall second (default 10: ~3 % of a core for the bridge and both executors; joint states 0.1 s apart, half "
        "the executors' 0.2 s fresh-state window; /clock every 5 steps = 0.5 s at the default rates, half the "
        "learner's 1 s silent-clock limit; 100000: no pacing)",
        range=(10.0, 100000.0),
    ),
    Param(
        "idle_after",
        2.0,
        "lockstep: seconds of full speed, of wall time and of sim time both, after the last activity before idle "
        "pacing starts (the sim time covers a towel rollout's scoring frame, reward_evaluator's settle_time after it)",
        range=(0.0, 3600.0),
    ),
]
#: An arm executor's in-process answer to a joint state (``SimBridge(arm_controllers=...)``): (stamp [ns], joint
#: names, positions [rad], velocities [rad/s]) -> torques (7,) [N m] or None.
ArmController = Callable[[int, list[str], np.ndarray, np.ndarray], np.ndarray | None]
#: Wall time [s] between two feedback messages of a demonstration (and two looks for a cancel request).
FEEDBACK_PERIOD = 0.05


class SimCamera:
    """The roof Kinect's node ``sim_camera``: colour and depth images (REP 118) with their camera info.

    Like a real Kinect's driver it is a node of its own, on a DDS participant of its own: the megabyte
    images then fill their own shared-memory segment, not the one ``/joint_states`` goes through (sharing
    it, a joint state published right after an image was now and then lost, and only repaired after the
    lockstep had waited ``command_timeout``). The process's ROS arguments apply to it too (topic
    remappings of the camera streams). Nothing spins it, and its stamps are the bridge's sim time: it
    takes no ``/clock`` (``use_sim_time`` false).

    Parameters
    ----------
    namespace : str
        The simulator node's namespace.
    domain_id : int
        The simulator node's ROS domain.
    """

    def __init__(self, namespace: str, domain_id: int) -> None:
        self.context = Context()
        rclpy.init(args=sys.argv, context=self.context, domain_id=domain_id)
        self.node = Node(
            "sim_camera",
            namespace=namespace,
            context=self.context,
            parameter_overrides=[Parameter(USE_SIM_TIME_NAME, value=False)],
        )
        self.streams = [  # (image, camera info) publishers of the colour and the depth stream
            (
                self.node.create_publisher(Image, f"/camera/{kind}/image_raw", IMAGE_QOS),
                self.node.create_publisher(CameraInfo, f"/camera/{kind}/camera_info", IMAGE_QOS),
            )
            for kind in ("color", "depth")
        ]

    def publish(self, stamp: Time, rgb: np.ndarray, depth: np.ndarray, K: np.ndarray) -> None:
        """Publish one frame: colour (H, W, 3) uint8 as rgb8, depth (H, W) [m] as 32FC1, intrinsics K (3, 3)."""
        for (pub, info_pub), arr, encoding, step in zip(
            self.streams, (rgb, depth.astype(np.float32)), ("rgb8", "32FC1"), (3 * rgb.shape[1], 4 * depth.shape[1])
        ):
            img = Image(height=arr.shape[0], width=arr.shape[1], encoding=encoding, is_bigendian=0, step=step)
            img.header.stamp = stamp
            img.header.frame_id = "camera_optical_frame"
            img.data.frombytes(np.ascontiguousarray(arr).tobytes())
            pub.publish(img)
            info = CameraInfo(height=arr.shape[0], width=arr.shape[1], distortion_model="plumb_bob")
            info.header = img.header
            info.k = K.reshape(-1).tolist()
            info.d = [0.0] * 5
            info.r = np.eye(3).reshape(-1).tolist()
            info.p = np.hstack([K, np.zeros((3, 1))]).reshape(-1).tolist()
            info_pub.publish(info)

    def close(self) -> None:
        """Destroy the node and shut its context down."""
        self.node.destroy_node()
        self.context.try_shutdown()


class StepEvents:
    """World changes the simulation loop applies at a step boundary, never when their request arrives.

    A reset, a demonstration's start and a gripper's opening or closing change what every later step
    computes. Applied when a service call or a message comes (wall time), one would land while the loop
    waits for the commands answering a state, the next while it integrates, and two runs of one seed would
    differ by a step there. The loop therefore applies them all at one point, :meth:`apply`, just before it
    publishes a state (the last step integrated): that state is the first to show the change, and the
    commands the lockstep then waits for answer it. A service call waits until its change is applied and
    answers with its result. A gripper command carries the sim time it takes effect at (the executors send
    a rollout's close and open when they plan it, ahead of time) and is applied at the first boundary whose
    state is that late, in time order; an arm's newer command drops its pending ones due after it, and a
    change (each one resets the world) drops them all: they were meant for the scene it replaced.

    Parameters
    ----------
    sim : SimBridge
        The simulator node: its world, log and step count.
    """

    def __init__(self, sim: SimBridge) -> None:
        self.sim = sim
        self._lock = threading.Lock()
        self._changes: list[tuple[Callable[[], tuple[Any, str]], list, threading.Event]] = []
        self._grippers: list[tuple[int, int, str, bool]] = []  # (due [ns], arrival, arm, open), due order
        self._arrivals = 0

    def call(self, change: Callable[[], tuple[Any, str]]) -> Any:
        """Have the loop apply ``change`` (it returns its result and a log line); wait, return the result.

        Raises
        ------
        ValueError
            What ``change`` raised (the world is left as it was), or the simulation stopped first.
        """
        box: list = []
        done = threading.Event()
        self.sim.pacer.touch("world change")
        with self._lock:
            self._changes.append((change, box, done))
        while not done.wait(0.1):
            if not self.sim.running:
                raise ValueError("the simulation stopped")
        if isinstance(box[0], ValueError):
            raise box[0]
        return box[0]

    def schedule_gripper(self, arm: str, msg: JointTrajectory) -> None:
        """Queue a gripper command taken by the loop (a malformed or late one is logged)."""
        try:
            open_, due = read_gripper_command(arm, msg)
        except ValueError as exc:
            self.sim.get_logger().warning(f"ignored a gripper command: {exc}", throttle_duration_sec=5.0)
            return
        now = int(round(self.sim.world.time * 1e9))
        if 0 < due <= now + 1:  # its step is past: applied late, at the next one (a run then depends on the load)
            self.sim.get_logger().warning(
                f"{arm} gripper command for t = {due * 1e-9:.3f} s came late (t = {now * 1e-9:.3f} s)"
            )
        with self._lock:
            self._arrivals += 1
            self._grippers = [g for g in self._grippers if g[2] != arm or g[0] <= due]
            self._grippers.append((due, self._arrivals, arm, open_))
            self._grippers.sort()
        self.sim.pacer.touch("gripper command")

    def apply(self) -> None:
        """Apply the queued changes, then the gripper commands due by the current state (loop thread)."""
        sim, world = self.sim, self.sim.world
        now = int(round(world.time * 1e9))
        lines = []
        with self._lock, sim.lock:
            changes, self._changes = self._changes, []
            for change, box, done in changes:
                try:
                    result, line = change()
                    self._grippers = []
                    lines.append(line)
                except ValueError as exc:
                    result = exc
                box.append(result)
                done.set()
            while self._grippers and self._grippers[0][0] <= now + 1:  # stamps are rounded to the ns
                _, _, arm, open_ = self._grippers.pop(0)
                if open_:
                    world.open_gripper(arm)
                    lines.append(f"{arm} gripper opened")
                else:
                    lines.append(f"{arm} gripper closed on {world.close_gripper(arm)} cloth particles")
        for line in lines:
            sim.get_logger().info(
                f"{line} at step {sim.steps} (t = {world.time:.3f} s, {world.steps_since_reset} steps after the reset)"
            )


class Demonstrations:
    """The simulator's action ``~/demonstrate``: the scripted teacher moves the arms through one demonstration.

    Parameters
    ----------
    sim : SimBridge
        The simulator node: its world, lock and callback group.

    Attributes
    ----------
    ended : threading.Event
        Clear while a demonstration runs; the simulation loop sets it at the step the demonstration ends
        (or a reset ends it), and the goal returns at once.
    """

    def __init__(self, sim: SimBridge) -> None:
        self.sim = sim
        self.ended = threading.Event()
        self.ended.set()
        self.server = ActionServer(
            sim,
            Demonstrate,
            "~/demonstrate",
            self._execute,
            callback_group=sim.group,
            cancel_callback=lambda _g: CancelResponse.ACCEPT,
        )

    def _execute(self, goal_handle) -> Demonstrate.Result:
        sim, g = self.sim, goal_handle.request
        result = Demonstrate.Result()

        def begin() -> tuple[float, str]:
            duration = sim.world.begin_demonstration(g.task, g.seed, g.index, g.count)
            self.ended.clear()  # applied by the loop under its lock, before the step that starts teaching
            return duration, f"teacher demonstrates {g.task} #{g.index} of {g.count} (seed {g.seed}), {duration:.1f} s,"

        try:
            duration = sim.events.call(begin)
        except ValueError as exc:
            result.success, result.message = False, f"demonstration refused: {exc}"
            goal_handle.abort()
            return result
        feedback = Demonstrate.Feedback()
        while sim.running:
            if goal_handle.is_cancel_requested:
                with sim.lock:
                    sim.world.end_demonstration()  # the arms take the executors' commands again from the next step
                goal_handle.canceled()
                result.message = "canceled"
                return result
            feedback.progress = sim.world.teaching_progress
            goal_handle.publish_feedback(feedback)
            if self.ended.wait(FEEDBACK_PERIOD):
                break
        goal_handle.succeed()
        slipped = sim.world.scene is not None and bool(sim.world.scene.towel.slipped.any())
        result.success, result.duration = True, duration
        result.message = "done, but the cloth slid in a grip" if slipped else "done"
        if slipped:
            sim.get_logger().warning(f"demonstration {g.index} of {g.count}: the cloth slid in a grip")
        return result

    def destroy(self) -> None:
        """Wake a goal in progress (the simulation has stopped) and destroy the action server."""
        self.ended.set()
        self.server.destroy()


class SimBridge(RtLoopNode):
    """The simulated robot (see module docstring).

    Parameters
    ----------
    namespace : str
        The node's namespace (a robot's of several; a ``__ns`` remapping of the command line wins).
    arm_controllers : sequence of callable, optional
        The in-process hand-off of a composed robot (:mod:`~symlearn_ros.nodes.composed_robot`): one per arm of
        ``ARMS``, the arm executor's ``control(stamp_ns, names, positions, velocities)`` of this process, called
        by the loop with every joint state (after it is published) and returning the arm's torques (7,) [N m]
        (None: no command), which answer the state as its effort command would. The sim then takes no effort
        commands over DDS. Empty (the default): the lockstep waits for the effort command topics.
    """

    def __init__(self, namespace: str = "", arm_controllers: Sequence[ArmController] = ()) -> None:
        super().__init__("sim_bridge", namespace=namespace)
        p = declare_parameters(self, PARAMS)
        self.p = p
        robot_dir = find_robot_dir(p["robot_dir"] or None)
        self.model = DualArmModel(robot_dir)
        self.world = SimWorld(self.model, 1.0 / p["control_rate"], p["physics_substeps"], p["seed"], p["camera_noise"])
        self.world.reset(p["task"])
        self.lock = threading.Lock()
        self.group = ReentrantCallbackGroup()

        self.pub_joints = self.create_publisher(JointState, "/joint_states", CONTROL_QOS)
        self.pub_clock = self.create_publisher(Clock, "/clock", CONTROL_QOS)
        self.pub_description = self.create_publisher(String, "/robot_description", LATCHED_QOS)
        self.pub_description.publish(String(data=(Path(robot_dir) / "baxter_dual_arm.urdf").read_text()))
        self.camera = SimCamera(self.get_namespace(), self.context.get_domain_id())
        self.create_service(ResetSim, "~/reset", self._on_reset, callback_group=self.group)
        self.pacer = IdlePacer(p["idle_rate"], p["idle_after"], RESET_HOLD, self.get_logger().info)
        watch_arm_goals(self, self.pacer, callback_group=self.group)
        self.events = StepEvents(self)
        self.demonstrations = Demonstrations(self)

        # The control path lives on a hidden node that no executor spins (see rt_loop).
        self._create_rt_node()
        self.arm_controllers = list(arm_controllers)
        self.cmd_subs = [
            self.rt_node.create_subscription(
                Float64MultiArray, f"/{arm}_effort_controller/commands", lambda _m: None, CONTROL_SUB_QOS, raw=True
            )
            for arm in ([] if self.arm_controllers else ARMS)
        ]
        # The gripper commands are taken by the loop too (not an executor thread), beside the effort commands.
        grippers = [
            self.rt_node.create_subscription(JointTrajectory, f"/{arm}/gripper_command", lambda _m: None, 10)
            for arm in ARMS
        ]
        self.effort_codec = EffortCommandCodec(7)
        self.state_codec = JointStateCodec(self.model.joint_names)
        # The in-process hand-off gives the executors every state; outside subscribers get them as ros2_control's
        # joint_state_broadcaster publishes them, at a rate of their own. Over DDS the lockstep needs every state.
        self.state_period = (
            max(1, round(1.0 / (p["joint_state_rate"] * self.world.control_dt))) if self.arm_controllers else 1
        )
        self.fast = FastTake(self.rt_node, self.cmd_subs + grippers)
        self.commands = [np.zeros(7), np.zeros(7)]
        self.command_time = [-np.inf, -np.inf]
        self.applied = [np.zeros(7), np.zeros(7)]
        self.steps = 0
        self.state_ns = 0  # stamp [ns] of the joint state published last (the one the commands answer)
        self.holds = 0
        self._start_loop("sim_loop")
        self.get_logger().info(
            f"simulating both arms at {p['control_rate']:.0f} Hz ({p['mode']}), "
            f"{len(self.model.joint_names)} joints, scene: {p['task'] or 'arms only'}; /joint_states "
            + (
                f"every {self.state_period} steps (in-process hand-off), every step in a demonstration"
                if self.state_period > 1
                else "every step"
            )
        )

    # ------------------------------------------------------------------ loop
    def _publish_state(self) -> None:
        """Joint states (every step, or at ``joint_state_rate`` with the in-process hand-off), /clock and the
        Kinect images (at their rates) of the current step.

        The cloth is stepped to the arms' state right after it is published, while the executors compute
        their commands, and before the images of that step are rendered.
        """
        w = self.world
        stamp = sec_to_time(w.time)
        self.state_ns = time_to_ns(stamp)
        if self.state_period == 1 or w.teaching or self.steps % self.state_period == 0:
            self.pub_joints.publish(
                self.state_codec.encode(stamp.sec, stamp.nanosec, w.arms.q, w.arms.dq, np.concatenate(self.applied))
            )
        period = max(1, round(1.0 / (self.p["clock_rate"] * w.control_dt)))
        if self.steps % period == 0:
            self.pub_clock.publish(Clock(clock=stamp))
        with self.lock:
            w.step_scene()
        if w.scene is not None:
            cam_period = max(1, round(1.0 / (self.p["camera_rate"] * w.control_dt)))
            if w.steps_since_reset % cam_period == 0:  # the frames (and their noise) follow the scene's reset
                self._publish_images(stamp)

    def _publish_images(self, stamp: Time) -> None:
        images = self.world.render()
        if images is not None:
            self.camera.publish(stamp, *images, self.world.scene.camera.K)

    def _take_commands(self, timeout: float | None) -> list[bool]:
        """Take queued commands, waiting up to ``timeout`` [s] for one (None: no wait, :meth:`FastTake.poll`);
        returns which arms answered the current state (or sent an untagged one).

        An answer to an older state (see :class:`~symlearn_ros.nodes.cdr.EffortCommandCodec`) becomes the
        arm's last command but is not the answer waited for.
        """
        got = [False, False]
        for index, raw in self.fast.take(timeout) if timeout is not None else self.fast.poll():
            if index >= len(self.cmd_subs):
                self.events.schedule_gripper(ARMS[index - len(self.cmd_subs)], raw)
                continue
            data, answers = self.effort_codec.decode(raw)
            if self._accept_command(index, data):
                got[index] = got[index] or answers is None or answers == self.state_ns
                self._late[index] = False
        return got

    def _accept_command(self, index: int, data: np.ndarray) -> bool:
        """Make ``data`` arm ``index``'s last command if it is 7 finite torques [N m] (else log it); whether it was."""
        if data.shape != (7,) or not np.all(np.isfinite(data)):
            self.get_logger().warning(
                f"ignored a {ARMS[index]} effort command with {data.size} values (need 7 finite torques)",
                throttle_duration_sec=5.0,
            )
            return False
        self.commands[index] = data
        self.command_time[index] = self.world.time
        return True

    def _answer_in_process(self) -> None:
        """The arm executors' answers to the state just published, in-process (:attr:`arm_controllers`)."""
        arms = self.world.arms
        for index, control in enumerate(self.arm_controllers):
            tau = control(self.state_ns, self.state_codec.names, arms.q, arms.dq)
            if tau is not None:
                self._accept_command(index, np.array(tau, dtype=np.float64))

    def _wait_lockstep(self) -> None:
        waiting = (
            [self.rt_node.count_publishers(sub.topic_name) > 0 for sub in self.cmd_subs]
            if self.steps % 50 == 0
            else self._waiting
        )
        self._waiting = waiting
        got = [False, False]
        deadline = time.monotonic() + self.p["command_timeout"]
        while self.running:
            # An arm that missed a deadline is not waited for again until it sends (its executor died or
            # hangs but is still discovered): the other arm and the clock go on, the watchdog holds it.
            pending = [w and not g and not x for w, g, x in zip(waiting, got, self._late)]
            if not any(pending):
                if any(self._late):
                    self._take_commands(0.0)  # a late arm's command clears its flag
                return
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                late = [ARMS[i] for i, x in enumerate(pending) if x]
                self._late = [a or b for a, b in zip(self._late, pending)]
                self.holds += 1
                self.get_logger().warning(
                    f"no command from {', '.join(late)} within {self.p['command_timeout']} s: holding the last one, "
                    "not waiting for it until it sends again",
                )  # not throttled: logged once per arm going late (at most every command_timeout), never per step
                return
            got = [a or b for a, b in zip(got, self._take_commands(min(remaining, 0.1)))]

    def _run_loop(self) -> None:
        lockstep = self.p["mode"] == "lockstep"
        period = self.world.control_dt
        next_tick = time.monotonic()
        self._waiting = [True, True]
        self._late = [False, False]
        while self.running:
            self.events.apply()
            self._publish_state()
            if lockstep:
                # Idle, the pause comes while the executors answer: both answers are then taken in one wake-up.
                self.pacer.set_active("demonstration", self.world.teaching)
                self.pacer.pace(self.world.time)
                if self.arm_controllers:  # both answers in hand: only the gripper commands queued meanwhile
                    self._answer_in_process()
                    self._take_commands(None)
                else:
                    self._wait_lockstep()
            else:
                self._answer_in_process()
                next_tick += period
                delay = next_tick - time.monotonic()
                if delay < -0.1:
                    next_tick = time.monotonic()  # fell behind: do not try to catch up
                self._take_commands(max(delay, 0.0))
            with self.lock:
                stale = [self.world.time - self.command_time[i] > self.p["watchdog_timeout"] for i in range(2)]
                hold = self.world.hold_torques() if any(stale) else None
                taus = [hold[i] if stale[i] else self.commands[i] for i in range(2)]
                self.applied = list(self.world.step_arms(taus[0], taus[1]))  # the cloth: in _publish_state
                if not self.world.teaching and not self.demonstrations.ended.is_set():
                    self.demonstrations.ended.set()  # the demonstration's goal returns at once
            self.steps += 1

    # ------------------------------------------------------------ services
    def _on_reset(self, request: ResetSim.Request, response: ResetSim.Response) -> ResetSim.Response:
        """Reset the world at the loop's next step boundary (:class:`StepEvents`); answer once it is done."""
        q = list(request.joint_positions) or None
        self.pacer.reset()

        def reset() -> tuple[tuple[str, float], str]:
            what = self.world.reset(request.task, request.seed, request.demo_index, request.demo_count, q)
            self.command_time = [-np.inf, -np.inf]  # hold until fresh commands for the new state arrive
            return (what, self.world.time), f"reset ({request.task or 'no task'}): {what},"

        try:
            response.message, reset_time = self.events.call(reset)
        except ValueError as exc:
            response.success, response.message = False, f"reset refused: {exc}"
            self.get_logger().warning(response.message)
            return response
        response.success, response.stamp = True, sec_to_time(reset_time)
        return response

    def close(self) -> None:
        """Stop the simulation thread and the demonstration action server."""
        super().close()
        self.demonstrations.destroy()
        self.camera.close()


def main(argv: list[str] | None = None) -> int:
    """Entry point (``ros2 run symlearn_ros sim_bridge``)."""
    return run_node(SimBridge, "sim_bridge", __doc__, PARAMS, argv)


if __name__ == "__main__":
    raise SystemExit(main())

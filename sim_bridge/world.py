"""The simulated world behind the ``sim_bridge`` node (ROS-free).

:class:`SimWorld` owns the arm dynamics (:class:`~sim_bridge.dynamics.DualArmSim`),
the optional towel scene with its roof camera
(:class:`~sim_bridge.towel_scene.TowelScene`), the grippers and the scripted
teacher. One control period is :meth:`SimWorld.step_arms` (the arm dynamics
run ``substeps`` physics steps under the (zero-order-held) joint torques) and
then :meth:`SimWorld.step_scene` (the cloth advances whenever a full cloth
period has elapsed, the cloth a gripper holds following its forward
kinematics). The cloth pulls back: the force it exerts on each gripper over a
cloth period acts on that arm as the external torque ``J^T F`` during the
next one (an explicit coupling, one cloth period late), so an arm under
computed-torque control yields to the towel's tension. A gripper closes on
the towel where it is (:meth:`SimWorld.close_gripper`). Time is a single
monotonic sim clock that resets never rewind (``/clock`` must not jump back).
"""

from __future__ import annotations

import numpy as np

from sim_bridge.camera import KINECT_DEPTH_NOISE, KINECT_DROPOUT, VirtualKinect
from sim_bridge.dynamics import DualArmSim
from sim_bridge.teacher import Teacher, TeachPlan
from sim_bridge.towel_scene import TowelScene
from symlearn_ros.robot.model import ARMS, DualArmModel
from symlearn_ros.tasks import task_spec
from symlearn_ros.validation import finite_array, positive_float, positive_int, rng_or_error

#: Period of the cloth simulation [s] (the towel scene's control step).
CLOTH_DT = 0.01
#: Velocity gain of the watchdog hold [1/s]: torques = gravity - HOLD_DAMPING * M_jj * dq.
HOLD_DAMPING = 20.0


class SimWorld:
    """Arms, towel, camera, grippers and teacher on one sim clock.

    Parameters
    ----------
    model : DualArmModel, optional
    control_dt : float
        Control period [s] (one :meth:`step`), e.g. 0.002 for 500 Hz.
    substeps : int
        Physics steps per control period.
    seed : int
        Seeds the cloth (grip strengths) and the camera noise.
    camera_noise : bool
        Kinect-like depth noise and dropouts in rendered images.
    """

    def __init__(
        self,
        model: DualArmModel | None = None,
        control_dt: float = 0.002,
        substeps: int = 2,
        seed: int = 0,
        camera_noise: bool = True,
    ) -> None:
        self.model = DualArmModel() if model is None else model
        self.control_dt = positive_float(control_dt, "control_dt")
        self.substeps = positive_int(substeps, "substeps")
        if CLOTH_DT / self.control_dt < 1.0 - 1e-9:
            raise ValueError(f"control_dt must be at most the cloth period {CLOTH_DT} s, got {control_dt}")
        self.arms = DualArmSim(self.model)
        self.teacher = Teacher(self.model)
        self.seed = int(seed)
        self.camera_noise = bool(camera_noise)
        self._clock_steps = 0  # control periods since the clock's start: time = steps * dt, never a running sum
        #: Control periods since the last reset: the scene's own clock (its camera frames follow it).
        self.steps_since_reset = 0
        self.task = ""
        self.scene: TowelScene | None = None
        self._plan: TeachPlan | None = None
        self._tau_external = np.zeros(14)
        self._plan_steps = (
            0  # physics steps since the demonstration began (its clock: no rounding of the absolute time)
        )
        self._cloth_clock = 0.0
        self._home_inertia = np.concatenate(
            [np.diag(self.model.mass_matrix(a, self.model.config(a).home)) for a in ARMS]
        )

    @property
    def time(self) -> float:
        """Sim time [s]: the control periods since the clock's start times ``control_dt``.

        A product, not a running sum: a sum of 2 ms steps drifts by tens of nanoseconds over an hour, so the
        stamps of the same step after a reset, and the executors' commands, would depend on when it came.
        """
        return self._clock_steps * self.control_dt

    def restart_clock(self) -> None:
        """Start the sim clock again from 0 (ROS-free rollouts; a node's clock only goes forward)."""
        self._clock_steps = 0

    # ------------------------------------------------------------------ reset
    def reset(
        self,
        task: str = "",
        seed: int = 0,
        demo_index: int = 0,
        demo_count: int = 0,
        q: object | None = None,
        rng: np.random.Generator | None = None,
    ) -> str:
        """Put the world in the initial state of a task (see ResetSim.srv).

        Parameters
        ----------
        task : str
            ``""`` (arms at home, no scene) or a task name.
        seed, demo_index, demo_count : int
            With ``demo_count >= 2``: arms at the start of that teacher
            demonstration. Otherwise the task's default start (towel: the
            grippers on the near corners; path tasks: home).
        q : array_like, shape (14,), optional
            Explicit joint positions (left then right) overriding the above.
        rng : numpy.random.Generator, optional
            Seeds the towel and the camera noise of a towel scene (default:
            the world's ``seed`` and ``seed``).

        Returns
        -------
        str
            What was done, for logs and the service response.

        Raises
        ------
        ValueError
            Unknown task, bad indices, unreachable start or joint limits.
        """
        # Everything is checked and built before anything changes: a refused reset leaves the world as it was.
        spec = task_spec(task) if task else None
        scene = None
        if spec is not None and spec.scene == "towel":
            if rng is None:
                towel_rng, camera_rng = (
                    np.random.default_rng([self.seed, int(seed) & 0xFFFFFFFF]),
                    np.random.default_rng(self.seed + 1),
                )
            else:
                towel_rng, camera_rng = rng_or_error(rng).spawn(2)
            camera = VirtualKinect(
                rng=camera_rng,
                depth_noise=KINECT_DEPTH_NOISE if self.camera_noise else 0.0,
                dropout=KINECT_DROPOUT if self.camera_noise else 0.0,
            )
            scene = TowelScene(towel_rng, camera=camera, control_dt=CLOTH_DT)
        if q is not None:
            q_left, q_right = self.model.split(finite_array(q, "joint_positions", shape=(14,)))
            what = "arms at the given joint positions"
        elif spec is not None and demo_count >= 2:
            plan = self.teacher.plan(task, seed, demo_index, demo_count)
            q_left, q_right = plan.q_left[0], plan.q_right[0]
            what = f"arms at the start of demonstration {demo_index} of {demo_count} (seed {seed})"
        elif scene is not None:
            corners = scene.towel.positions[scene.towel.corner_indices]
            grasp = self.teacher.grasp_configuration({"left": corners[0], "right": corners[1]})
            q_left, q_right = grasp["left"], grasp["right"]
            what = "grippers on the towel's near corners"
        else:
            q_left, q_right = self.model.split(self.model.home())
            what = "arms at home"
        self.arms.reset(q_left, q_right)  # checks the joint limits before it changes the arms
        self._plan = None
        self._tau_external = np.zeros(14)
        self.scene = scene
        self.task = task
        self._cloth_clock = 0.0
        self.steps_since_reset = 0
        if self.scene is not None:
            self.scene.reset()
            what += ", towel flat, grippers open"
        return what

    # -------------------------------------------------------------- teaching
    def begin_demonstration(self, task: str, seed: int, index: int, count: int) -> float:
        """Start guiding the arms through a teacher demonstration; returns its duration [s].

        A demonstration starts from its own initial state, the one :meth:`reset` with the same
        arguments makes (arms at rest at the first targets, towel flat): the world waiting between
        that reset and the demonstration changes it at rounding level only (an arm held by its
        executor, a towel settling on the table), but the motion would carry that on, and the same
        demonstration would not be recorded the same twice. The teacher then closes both grippers
        where they are (on the corners).

        Raises
        ------
        ValueError
            As :meth:`reset` and :meth:`sim_bridge.teacher.Teacher.plan` (``count`` must be >= 2).
        """
        if int(count) < 2:
            raise ValueError(f"a demonstration is drawn from a set of at least 2, got count {count}")
        self.reset(task, seed, index, count)
        self._plan = self.teacher.plan(task, seed, index, count)
        self._plan_steps = 0
        for arm in ARMS:
            if self.scene is not None and not self.gripper_closed(arm):
                self.close_gripper(arm)
        return self._plan.duration

    @property
    def teaching(self) -> bool:
        """Whether a demonstration is in progress."""
        return self._plan is not None

    @property
    def teaching_progress(self) -> float:
        """Fraction of the current demonstration done, in [0, 1] (1 when none)."""
        if self._plan is None:
            return 1.0
        return min(1.0, self._plan_steps * self.control_dt / self.substeps / self._plan.duration)

    def end_demonstration(self) -> None:
        """Stop guiding (the arms are then held by the effort commands again)."""
        self._plan = None

    # ------------------------------------------------------------------ step
    def hold_torques(self) -> tuple[np.ndarray, np.ndarray]:
        """Torques that bring the arms to rest where they are (watchdog).

        Gravity compensation plus a velocity damping ``HOLD_DAMPING * M_jj * q̇``:
        the arms neither fall nor keep moving when commands stop arriving.
        """
        g_left, g_right = self.arms.gravity_compensation()
        brake = HOLD_DAMPING * self._home_inertia * self.arms.dq
        return g_left - brake[:7], g_right - brake[7:]

    def step_arms(self, tau_left: object, tau_right: object) -> tuple[np.ndarray, np.ndarray]:
        """Advance the arms one control period under effort commands (ignored while teaching).

        One control period is this, then :meth:`step_scene`. The towel's pull acts one cloth period late
        (the torque of the last cloth step), so the arms' new state is known (and can be published) before
        the cloth is stepped to it.

        Returns
        -------
        applied_left, applied_right : numpy.ndarray, shape (7,)
            Motor torques after saturation [N·m] (gravity compensation while teaching).
        """
        dt = self.control_dt / self.substeps
        if self._plan is not None:
            for _ in range(self.substeps):
                self._plan_steps += 1
                t = self._plan_steps * dt
                q_l, q_r = self._plan.targets(t)
                self.arms.kinesthetic_step(q_l, q_r, dt, self._tau_external)
            applied = self.arms.gravity_compensation()
            if self._plan_steps * dt >= self._plan.duration + 0.5:
                self._plan = None  # the teacher lets go half a second after the end
        else:
            for _ in range(self.substeps):
                applied = self.arms.step(tau_left, tau_right, dt, self._tau_external)
        self._clock_steps += 1
        self.steps_since_reset += 1
        self._cloth_clock += self.control_dt
        return applied

    def step_scene(self) -> None:
        """Step the cloth to the grippers' current positions when a cloth period (``CLOTH_DT``) has passed.

        Then the cloth's pull on each gripper becomes that arm's external
        torque ``J^T F`` until the next cloth step.
        """
        if self.scene is not None and self._cloth_clock >= CLOTH_DT - 1e-9:
            self._cloth_clock -= CLOTH_DT
            q = {arm: self.arms.arm_state(arm)[0] for arm in ARMS}
            self.scene.step(*(self.model.fk(arm, q[arm])[0] for arm in ARMS))
            forces = self.scene.towel.gripper_forces
            self._tau_external = np.concatenate(
                [self.model.ee_jacobian(arm, q[arm])[:3].T @ forces[k] for k, arm in enumerate(ARMS)]
            )

    def gripper_position(self, arm: str) -> np.ndarray:
        """Current gripper position (3,) [m] from forward kinematics."""
        q, _ = self.arms.arm_state(arm)
        return self.model.fk(arm, q)[0]

    def gripper_closed(self, arm: str) -> bool:
        """Whether ``arm``'s gripper is closed (always False without a towel scene)."""
        return self.scene is not None and bool(self.scene.towel.closed[ARMS.index(arm)])

    def close_gripper(self, arm: str) -> int:
        """Close the gripper where it is, pinching the cloth under it; the particles pinched (0 without a scene)."""
        if self.scene is None or self.gripper_closed(arm):
            return 0
        return self.scene.towel.grasp(ARMS.index(arm), self.gripper_position(arm))

    def open_gripper(self, arm: str) -> None:
        """Release what the gripper holds."""
        if self.scene is not None:
            self.scene.towel.release(ARMS.index(arm))

    def render(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Colour (H, W, 3) uint8 and depth (H, W) float32 [m] images, or None without a scene."""
        return None if self.scene is None else self.scene.render()

"""Execution of one Cartesian rollout or one joint trajectory by one arm (ROS-free core of arm_executor).

An arm is always in one of these phases, and :meth:`ArmRolloutExecutor.command`
returns the computed-torque command of the current one for every measured
joint state:

* **hold**: keep the joints where they are. If the arm is displaced by more
  than :data:`RELATCH_TOLERANCE` (the simulator was reset, a teacher moved
  it), the hold point re-latches to where the arm now is instead of pulling
  it back.
* **approach**: a quintic joint motion
  (:class:`~symlearn_ros.robot.computed_torque.QuinticSegment`) from the
  measured state when the rollout arrived (or from the hold point at a given
  later time, see :attr:`ArmRolloutExecutor.hold_position`) to the reference's state at the
  rollout's first point, arriving exactly at the common start time (so both
  arms start together) with the rollout's own velocity and acceleration;
* **track**: the cubic spline through the IK solution of every point, with
  the path's own end velocities (``bc_type="not-a-knot"``, see
  :class:`~symlearn_ros.robot.computed_torque.JointReference`);
* **stop**: a quintic blend from the state at the last point to rest over
  :data:`STOP_TIME` (twice that if the first is too abrupt), then hold;
* **joint trajectory**: a FollowJointTrajectory goal
  (:class:`~symlearn_ros.robot.joint_trajectory.JointTrajectoryRun`) until it
  is judged, then hold (at its last waypoint if it succeeded, where the arm is
  if it failed).

One motion at a time: :attr:`ArmRolloutExecutor.active` is true from the
start of a rollout or joint trajectory until it ends, whichever action
started it. :meth:`ArmRolloutExecutor.outcome` gives what was recorded while
tracking.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from symlearn_ros.robot.computed_torque import ComputedTorqueController, JointReference, QuinticSegment
from symlearn_ros.robot.ik import ArmIK
from symlearn_ros.robot.joint_trajectory import PATH_TOLERANCE_VIOLATED, SUCCESSFUL, JointTrajectoryRun
from symlearn_ros.robot.model import DualArmModel, check_arm
from symlearn_ros.validation import finite_array, positive_float

#: Joint displacement [rad] beyond which a hold re-latches to the measured pose
#: (computed-torque hold errors are ~1e-4 rad, far below it).
RELATCH_TOLERANCE = 0.005
#: Joint jump [rad] between two consecutive states that no motion can make
#: (15 rad/s at 500 Hz): the arm was teleported (a simulator reset); a
#: rollout in progress is aborted.
TELEPORT_TOLERANCE = 0.03
#: Joint speed [rad/s] no motion reaches: between states further apart in time
#: (this executor stalled and the lockstep sim went on holding its last command),
#: a jump is a teleport only beyond this speed times the time between them.
TELEPORT_SPEED = 15.0
#: Duration [s] of the blend to rest after the last point.
STOP_TIME = 0.5


def _rest_after(
    state: tuple[np.ndarray, np.ndarray, np.ndarray], duration: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where a joint state (q, dq, ddq) comes to rest when braked over ``duration``: ``q + dq T / 2``, at rest."""
    q, dq, _ = state
    zero = np.zeros_like(q)
    return q + 0.5 * duration * dq, zero, zero.copy()


class StartTooSoon(ValueError):
    """The start time leaves too little time to reach the first point; a later start may succeed.

    Every other ``ValueError`` of :meth:`ArmRolloutExecutor.plan` refuses the path itself.
    """


@dataclass
class RolloutOutcome:
    """What one arm did during a rollout.

    Attributes
    ----------
    executed : numpy.ndarray, shape (N, 3)
        End-effector positions at the rollout's sample times [m].
    errors : numpy.ndarray, shape (N,)
        Distance to the commanded positions [m].
    joint_positions : numpy.ndarray, shape (N, 7)
        Measured joint positions [rad].
    joint_accelerations : numpy.ndarray, shape (N, 7)
        Joint accelerations the tracked trajectory commands, ``q̈_ref`` at the
        sample times [rad/s²] (for ``R_acc``). Not the controller's
        ``a_cmd``: its feedback terms answer disturbances (the towel's pull on
        the light wrist joints), which are no sudden movements of the policy.
    """

    executed: np.ndarray
    errors: np.ndarray
    joint_positions: np.ndarray
    joint_accelerations: np.ndarray

    @property
    def rms_error(self) -> float:
        """RMS tracking error [m]."""
        return float(np.sqrt(np.mean(self.errors**2)))

    @property
    def max_error(self) -> float:
        """Largest tracking error [m]."""
        return float(np.max(self.errors))


@dataclass(frozen=True)
class RolloutPlan:
    """The controllers of one planned rollout (see :meth:`ArmRolloutExecutor.plan`)."""

    approach: ComputedTorqueController
    track: ComputedTorqueController
    stop: ComputedTorqueController
    targets: np.ndarray
    sample_times: np.ndarray


class ArmRolloutExecutor:
    """Hold / approach / track state machine of one arm (see module docstring).

    Parameters
    ----------
    model : DualArmModel
    arm : {"left", "right"}
    ik_tolerance : float
        Largest accepted IK position error [m].
    """

    def __init__(self, model: DualArmModel, arm: str, ik_tolerance: float = 1e-3) -> None:
        self.model = model
        self.arm = check_arm(arm)
        self.config = model.config(arm)
        self.ik = ArmIK(model, arm, tolerance=ik_tolerance)
        self._hold_q: np.ndarray | None = None
        self._hold_ctrl: ComputedTorqueController | None = None
        self._approach: ComputedTorqueController | None = None
        self._track: ComputedTorqueController | None = None
        self._stop: ComputedTorqueController | None = None
        self._targets = np.zeros((0, 3))
        self._last_q: np.ndarray | None = None
        self._last_t = 0.0
        #: Why the last rollout was aborted (None while it runs or after success).
        self.failure: str | None = None
        self._started = False
        self._finished = False  # every sample recorded, outcome not yet taken
        self._sample_times = np.zeros(0)
        self._recorded: list[tuple[np.ndarray, np.ndarray]] = []
        self._joint_run: JointTrajectoryRun | None = None
        self._fk_data = model.arm_model(arm).createData()  # tracking_error's own buffers

    # --------------------------------------------------------------- status
    @property
    def active(self) -> bool:
        """Whether a motion runs: a rollout approaching, tracking or with its outcome not yet taken, or a joint
        trajectory not yet judged."""
        return self._track is not None or self._finished or self._joint_run is not None

    @property
    def hold_position(self) -> np.ndarray | None:
        """Joint positions (7,) [rad] the arm holds, or None (a motion runs, coming to rest, or not latched yet).

        An approach planned from here at a time still to come is the same plan whenever it is made: until
        its first instant it commands exactly this hold.
        """
        if self.active or self._stop is not None or self._hold_q is None:
            return None
        return self._hold_q.copy()

    def tracking_error(self) -> float:
        """End-effector distance [m] from the commanded point at the rollout's latest sample time (0 before it)."""
        if (self._track is None and not self._finished) or not self._recorded:
            return 0.0
        k = len(self._recorded) - 1
        arm_model = self.model.arm_model(self.arm)
        pin.forwardKinematics(arm_model, self._fk_data, self._recorded[k][0])
        position = pin.updateFramePlacement(arm_model, self._fk_data, self.model.ee_frame_id(self.arm)).translation
        return float(np.linalg.norm(position - self._targets[k]))

    @property
    def start_time(self) -> float:
        """Start time of the current rollout [s]."""
        return self._track.reference.t0 if self._track else float("nan")

    @property
    def end_time(self) -> float:
        """End time of the current rollout [s]."""
        return self._track.reference.t_end if self._track else float("nan")

    def progress(self, t: float) -> float:
        """Fraction of the current rollout executed at time ``t``, in [0, 1]."""
        if self._track is None:
            return 1.0 if self._finished else 0.0
        ref = self._track.reference
        return float(np.clip((t - ref.t0) / max(ref.t_end - ref.t0, 1e-9), 0.0, 1.0))

    @property
    def done(self) -> bool:
        """Whether every sample of the current rollout has been recorded (until :meth:`outcome` takes it)."""
        return self._finished

    # ----------------------------------------------------------------- plan
    def begin(self, plan: RolloutPlan) -> None:
        """Switch to a planned rollout (cheap: the control loop may hold a lock around it)."""
        self._approach, self._track, self._stop = plan.approach, plan.track, plan.stop
        self._targets = plan.targets
        self._sample_times = plan.sample_times
        self._recorded = []
        self.failure = None
        self._started = False
        self._finished = False

    def take_start(self) -> bool:
        """True once, at the first command of the current rollout's tracking (its start time has come).

        The moment a gripper closes on what it is to carry: where the rollout starts.
        """
        if self._track is None or not self._recorded or self._started:
            return False
        self._started = True
        return True

    def plan(
        self,
        positions: object,
        dt: float,
        start_time: float,
        now: float,
        q_now: object,
        rotation: object | None = None,
        dq_now: object | None = None,
    ) -> RolloutPlan:
        """Plan a rollout: IK, approach, reference, limit checks; changes nothing.

        Planning takes tens of milliseconds (IK of every point); it reads no
        state the control loop writes, so it can run beside the loop.

        Parameters
        ----------
        positions : array_like, shape (N, 3)
            Commanded end-effector positions [m], one every ``dt`` from ``start_time``.
        dt : float
            Sample period [s].
        start_time, now : float
            Common start time and current time [s] (sim time); ``start_time > now``.
        q_now : array_like, shape (7,)
            Measured joint positions [rad].
        rotation : array_like, shape (3, 3), optional
            Gripper rotation to hold (default: the current one).
        dq_now : array_like, shape (7,), optional
            Measured joint velocities [rad/s] (default: at rest).

        Raises
        ------
        StartTooSoon
            A start time not far enough in the future to reach the first point.
        ValueError
            Bad arguments, an unreachable point
            (:class:`~symlearn_ros.robot.ik.IKError`), or a reference above a
            joint velocity/acceleration limit
            (:class:`~symlearn_ros.robot.computed_torque.TrajectoryLimitError`).
            The executor keeps holding; nothing changes.

        Returns
        -------
        RolloutPlan
        """
        targets = finite_array(positions, "positions", shape=(None, 3), min_len=2)
        step = positive_float(dt, "dt")
        q0 = finite_array(q_now, "q_now", shape=(7,))
        dq0 = np.zeros(7) if dq_now is None else finite_array(dq_now, "dq_now", shape=(7,))
        t_start = float(finite_array(start_time, "start_time", shape=()))
        t_now = float(finite_array(now, "now", shape=()))
        if t_start <= t_now + 2 * step:
            raise StartTooSoon(f"start_time {t_start:.3f} s is not far enough in the future (now {t_now:.3f} s)")
        inside = self.model.workspace.contains(targets)
        if not np.all(inside):
            i = int(np.argmin(inside))
            raise ValueError(f"point {i} {np.round(targets[i], 3).tolist()} m is outside the configured workspace")
        rot = None if rotation is None else finite_array(rotation, "rotation", shape=(3, 3))
        q_path = self.ik.solve(targets, q0, rot).q
        track_ref = JointReference(q_path, step, t_start, bc_type="not-a-knot")
        track = ComputedTorqueController(self.model, self.arm, track_ref)
        try:
            approach = ComputedTorqueController(
                self.model,
                self.arm,
                QuinticSegment(t_now, t_start, (q0, dq0, np.zeros(7)), track_ref.evaluate(t_start)),
            )
        except ValueError as exc:
            raise StartTooSoon(
                f"approach to the first point is too fast for a start in {t_start - t_now:.2f} s: {exc}"
            ) from exc
        end_state = track_ref.evaluate(track_ref.t_end)
        stop = None
        for duration in (STOP_TIME, 2 * STOP_TIME, 4 * STOP_TIME):
            try:
                segment = QuinticSegment(
                    track_ref.t_end, track_ref.t_end + duration, end_state, _rest_after(end_state, duration)
                )
                stop = ComputedTorqueController(self.model, self.arm, segment, record=False)
                break
            except ValueError as exc:
                reason = exc
        if stop is None:
            raise ValueError(f"the arm cannot come to rest after the last point: {reason}")
        return RolloutPlan(approach, track, stop, targets, t_start + step * np.arange(targets.shape[0]))

    def begin_joint_trajectory(self, run: JointTrajectoryRun) -> None:
        """Switch to a planned joint trajectory (cheap, like :meth:`begin`); it runs until ``run.code`` is set."""
        self._joint_run = run

    def rebase(self, shift: float) -> None:
        """Count time from ``shift`` [s] later: every later time passed in is ``shift`` smaller.

        Only while holding (:attr:`hold_position`): a hold commands the same at any time, so only the last
        state's time moves.

        Raises
        ------
        RuntimeError
            If a motion runs or the arm is still coming to rest.
        """
        if self.hold_position is None:
            raise RuntimeError("the time base can change only while the arm holds")
        self._last_t -= shift

    def cancel(self) -> None:
        """Abandon the current rollout (a finished one's outcome too) or joint trajectory; hold where the arm is."""
        self._drop_motion()
        self._finished = False

    def _drop_motion(self) -> None:
        self._approach = self._track = self._stop = self._joint_run = None
        self._hold_q = None

    # -------------------------------------------------------------- control
    def command(self, t: float, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """Torques (7,) [N·m] for the measured state ``q``, ``dq`` at time ``t`` [s]."""
        jumped = self._last_q is not None and float(np.max(np.abs(np.asarray(q) - self._last_q))) > max(
            TELEPORT_TOLERANCE, TELEPORT_SPEED * (t - self._last_t)
        )
        self._last_q, self._last_t = np.array(q, dtype=float), t
        if jumped and (self._track is not None or self._stop is not None or self._joint_run is not None):
            if self._track is not None:
                self.failure = "the arm was moved to another configuration (simulator reset) during the rollout"
            if self._joint_run is not None:  # its client learns it from the run's verdict
                self._joint_run.code = PATH_TOLERANCE_VIOLATED
                self._joint_run.message = "the arm was moved to another configuration (simulator reset)"
            self._drop_motion()  # a rollout whose samples were all recorded keeps its outcome
        if self._joint_run is not None:
            run = self._joint_run
            tau = run.command(t, q, dq)
            if run.code is not None:  # judged: hold the goal if it was reached, else where the arm is
                self._joint_run = None
                self._hold(
                    run.reference.evaluate(run.reference.t_end)[0]
                    if run.code == SUCCESSFUL
                    else np.asarray(q, dtype=float)
                )
            return tau
        if self._track is not None:
            if t < self._track.reference.t0:
                return self._approach.command(t, q, dq)  # type: ignore[union-attr]
            tau = self._track.command(t, q, dq)
            k = len(self._recorded)
            if k < self._sample_times.size and t >= self._sample_times[k] - 1e-9:
                self._recorded.append(
                    (np.asarray(q, dtype=float).copy(), self._track.reference.evaluate(self._sample_times[k])[2])
                )
            if len(self._recorded) == self._sample_times.size:  # the last point: come to rest from the next step
                self._approach = self._track = None
                self._finished = True
            return tau
        if self._stop is not None:
            if t <= self._stop.reference.t_end:
                return self._stop.command(t, q, dq)
            self._hold(self._stop.reference.evaluate(self._stop.reference.t_end)[0])
            self._stop = None
        if self._hold_q is None or np.max(np.abs(np.asarray(q) - self._hold_q)) > RELATCH_TOLERANCE:
            self._hold(np.asarray(q, dtype=float))
        return self._hold_ctrl.command(t, q, dq)  # type: ignore[union-attr]

    def _hold(self, q: np.ndarray) -> None:
        self._hold_q = q.copy()
        self._hold_ctrl = ComputedTorqueController(
            self.model, self.arm, JointReference(np.stack([q, q]), 1.0), record=False
        )

    def outcome(self) -> RolloutOutcome:
        """The finished rollout's outcome (taken once; the arm comes to rest from the step after the last point,
        whenever this is called, so that the motion does not depend on when its outcome is read).

        While tracking, the state at every rollout sample time ``start + i dt`` is
        recorded; the outcome is the executed end-effector path, the tracking
        error against the commanded path and the trajectory's joint
        accelerations at the sample times (for R_acc).

        Raises
        ------
        RuntimeError
            If no rollout has finished.
        """
        if not self.done:
            raise RuntimeError("no finished rollout")
        q = np.stack([r[0] for r in self._recorded])
        acc = np.stack([r[1] for r in self._recorded])
        executed, _ = self.model.fk_path(self.arm, q)
        errors = np.linalg.norm(executed - self._targets, axis=1)
        self._finished = False
        return RolloutOutcome(executed, errors, q, acc)

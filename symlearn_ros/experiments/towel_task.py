"""The towel-folding task of Section V-B, scored without ROS as the node system scores it.

Task constants
--------------
ProMPs of :data:`N_BASIS` = 15 basis functions per axis with width
:data:`WIDTH` = 0.0167 (the paper's); trajectories of :data:`N_STEPS` samples
over :data:`DURATION` seconds; the paper's protocol of :data:`UPDATES` = 5
updates of :data:`ROLLOUTS` = 12 rollouts, reusing the previous
:data:`REUSE` = 12. The paper gives no KL bound; :data:`EPSILON` is the
learner's default. :data:`EXPLORATION` is the variance added to the weight
covariance of the ProMPs fitted to the demonstrations (the initial
exploration, chosen on the Table II study, see
:mod:`symlearn_ros.experiments.table2`).

Demonstrations
--------------
:func:`demos` draws a person's kinesthetic folds with
:func:`sim_bridge.towel_scene.demonstration_fold_paths` (roughly symmetric,
not perfect). The scripted teacher of the simulated robot uses the same
function, through :func:`symlearn_ros.tasks.task_demos`.

Scoring a rollout (:meth:`TowelTask.evaluate`)
----------------------------------------------
1. IK of both arms' paths (:class:`~symlearn_ros.robot.ik.ArmIK`), the
   gripper held at its home rotation (pointing down), seeded from the
   configuration that grasps the towel's near corner (the IK of the corner
   from the home pose: where the arm is when the rollout starts).
2. Joint references (:class:`~symlearn_ros.robot.computed_torque.JointReference`,
   the rollout's samples ``DURATION / (N_STEPS - 1)`` apart) and their check
   against the joint velocity and acceleration limits; then every point of
   both paths must lie in the robot configuration's workspace box
   (``DualArmModel.workspace``, see "Workspace" below), as the arm executor
   demands (it checks the box first; the outcome, a failed rollout, is the
   same, only the reason named differs when both checks fail).
3. ``R_acc`` from the references' accelerations at the rollout's sample
   times, left arm then right arm (N, 14): what the arm executor records
   (``a_cmd`` at every sample time) but for the feedback terms of its
   sampled loop (see below).
4. The cloth fold (:class:`~sim_bridge.towel_scene.TowelScene`, 10 ms steps)
   with each held corner following the forward kinematics of its arm's joint
   reference, so the towel sees what the robot does, not the commanded
   Cartesian path. The corners start where the towel lies; a rollout that
   starts away from them drags them there in the first cloth step (a
   demonstration starts on them, DL's rollouts within millimetres; RSL's
   right gripper, mirrored through a sampled plane, starts a median 24 mm
   away on the Table II study, see :mod:`symlearn_ros.experiments.table2`).
5. Both grippers open at the end, the towel settles for :data:`SETTLE_TIME`,
   the roof Kinect (with depth noise and dropouts) renders it, and
   :func:`~symlearn_ros.perception.towel_reward.towel_reward` scores it.

A rollout with a point outside the workspace, whose IK fails, whose
reference exceeds a joint limit, or whose towel the camera does not find is
*failed*: it is not executed (or cannot be
scored) and gets :data:`FAILURE_REWARD` with the reason, no exception.

Why the reference and not a simulated execution
-----------------------------------------------
Measured by ``benchmarks/bench_towel.py`` on the reference fold: executed
with computed torque at 500 Hz in :class:`~sim_bridge.dynamics.DualArmSim`
(1 ms physics steps, as the simulated world runs it), the grippers track the
reference's forward kinematics within 0.020 mm RMS (0.056 mm at most), no
control step saturates (peak |tau_s1| 44.3 of 50 N·m), and the towel folded
by the executed grippers scores -1.382 against -1.390 for the reference's
(the cloth's response to 0.06 mm is of the size of the camera-noise spread
between seeds). The recorded ``a_cmd`` has ``mean(q̈²)`` 0.357 rad²/s⁴
against the reference's 0.317 (R_acc -0.36 / -0.32): the feedback terms of
the sampled loop act on the light wrist joints (up to 0.3 rad/s² on w0 and
w2, which barely move the gripper), a discretization effect that shrinks
with the steps (0.336 at 1 kHz control and 0.5 ms physics). The execution
would add 0.3 s to the 0.7 s of a rollout; scoring the reference keeps a
rollout cheaper and free of integrator details, at the price of an R_acc
about 11 % smaller in magnitude than the node system's.

Workspace
---------
The robot configuration's workspace box has its floor at z >= -0.205 m, 5 mm
under the table top (z = -0.200 m): the grasped corners (z = -0.198 m, the
particle centres of the towel on the table) are inside it, and a rollout
whose gripper would dip more than 5 mm into the table is failed, as the node
system's arm executor refuses it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from sim_bridge.camera import KINECT_DEPTH_NOISE, KINECT_DROPOUT, VirtualKinect
from sim_bridge.cloth import Towel, TowelConfig
from sim_bridge.towel_scene import FoldResult, TowelScene, demonstration_fold_paths
from symlearn_ros.perception.towel_reward import (
    TowelRewardConfig,
    fit_rectangle,
    r_wrinkle,
    reference_sides,
    segment_towel,
    towel_reward,
)
from symlearn_ros.robot.computed_torque import JointReference, TrajectoryLimitError
from symlearn_ros.robot.ik import ArmIK, IKError
from symlearn_ros.robot.model import ARMS, DualArmModel, check_arm
from symlearn_ros.validation import finite_array, positive_float, positive_int, rng_or_error

#: ProMP basis functions per axis ``M`` and their width ``h`` (paper, Section V-B).
N_BASIS = 15
WIDTH = 0.0167
#: Samples of a trajectory, uniform in time over :data:`DURATION`.
N_STEPS = 100
#: Movement duration [s].
DURATION = 4.0
#: Time the towel settles after the grippers open, before the final image [s].
SETTLE_TIME = 1.0
#: Period of the cloth simulation [s].
CLOTH_DT = 0.01
#: Learning protocol of Table II: updates, rollouts per update, reused rollouts.
UPDATES = 5
ROLLOUTS = 12
REUSE = 12
#: REPS KL bound (not given in the paper; the learner's default).
EPSILON = 1.0
#: Variance added to the ProMP weight covariance fitted to the demonstrations
#: (``ProMP(min_variance=...)``) [m²]: the initial exploration of every
#: strategy beyond the teacher's own variability (1 mm per weight, 0.4 mm per
#: trajectory point). The teacher's variability alone already loses the towel
#: (18 % of the demonstrations slip a grip). Measured on the Table II study
#: (3 seeds, START rollouts, DL / RSL): 1e-6: 17 % / 44 % slipped, 0 % / 17 %
#: failed; 1e-5: 28 % / 42 % slipped, 0 % / 19 % failed; 1e-4: 19 % / 36 %
#: slipped and 17 % / 36 % failed (joint limits, gripper into the table), DL's
#: failures rising to 42 % while learning. More exploration only costs rollouts.
EXPLORATION = 1e-6
#: Variance floor of RSL's surface parameters (see :class:`~symlearn_ros.learning.RSL`):
#: small, because the right gripper starts where the mirrored left start lands and it
#: holds the towel's corner there (the Table I value, 1e-4, puts it 16 mm off on average).
SURFACE_MIN_VARIANCE = 1e-6
#: Deviation scale of the teacher's demonstrations (``demonstration_fold_paths``).
DEMO_SPREAD = 1.0
#: Reward of a failed rollout (outside the workspace, IK failure, joint limit, towel not seen): below
#: every executed fold measured (the worst, crumpled folds with a slipped grip,
#: score -11 to -15.5).
FAILURE_REWARD = -20.0


def demos(k: int, rng: np.random.Generator, *, n_steps: int = N_STEPS, spread: float = DEMO_SPREAD,
          config: TowelConfig | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A person's kinesthetic towel folds (see :func:`~sim_bridge.towel_scene.demonstration_fold_paths`).

    Parameters
    ----------
    k : int
        Number of demonstrations (>= 2).
    rng : numpy.random.Generator
        Source of every random draw.
    n_steps : int
        Samples per demonstration ``N_t``.
    spread : float
        Deviation scale (1: a teacher's demonstrations).
    config : TowelConfig, optional
        The towel (default ``TowelConfig()``).

    Returns
    -------
    left, right : numpy.ndarray, shape (k, n_steps, 3)
        Gripper positions [m] of the left (first) and right arm, base frame.
    """
    count = positive_int(k, "k", minimum=2)
    gen = rng_or_error(rng)
    pairs = [demonstration_fold_paths(gen, n_steps, spread, config) for _ in range(count)]
    return np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs])


@dataclass(frozen=True)
class TowelRollout:
    """The outcome of one scored towel rollout.

    Attributes
    ----------
    reward : float
        ``R_acc + R_shape + R_wrinkle`` (eq. 11), or :data:`FAILURE_REWARD`.
    failure : str
        Why the rollout failed (``""`` if it did not).
    terms : dict of str to float
        ``{"acc", "shape", "wrinkle"}`` terms (empty if the rollout failed
        before the towel was seen).
    grasped : numpy.ndarray, shape (2,), bool
        Whether the left and right corners were still held at the end of the
        motion (False, False if the rollout was not executed).
    fold : FoldResult or None
        Final towel state and images (None if not executed).
    """

    reward: float
    failure: str = ""
    terms: dict[str, float] = field(default_factory=dict)
    grasped: np.ndarray = field(default_factory=lambda: np.zeros(2, dtype=bool))
    fold: FoldResult | None = None

    @property
    def ok(self) -> bool:
        """Whether the rollout was executed and scored."""
        return not self.failure


@dataclass(frozen=True)
class FoldShape:
    """What the roof camera sees of a towel: its bounding rectangle and wrinkles.

    Attributes
    ----------
    a, b : float
        Long and short side of the towel's minimum-area bounding rectangle [m]
        (``a >= b``), as eq. (12) measures them.
    ratio : float
        ``#rectangle pixels / #towel pixels`` (>= 1; 1.02-1.03 for a rectangle).
    slope : float
        The wrinkle indicator: the mean depth slope on the towel
        (dimensionless; ``R_wrinkle = -wrinkle_weight * slope``).
    """

    a: float
    b: float
    ratio: float
    slope: float


class TowelTask:
    """Scores towel-fold rollouts like the node system (see the module docstring).

    Parameters
    ----------
    model : DualArmModel, optional
        Robot model (default: loaded from the default location).
    towel : TowelConfig, optional
        The towel (default ``TowelConfig()``).
    reward : TowelRewardConfig, optional
        Reward references and weights (default: the default weights with the
        references of ``towel`` folded in half, :func:`reference_sides`).
    n_steps : int
        Samples of every rollout path.
    duration : float
        Duration of the motion [s].
    settle_time : float
        Time between opening the grippers and the final image [s].
    camera_noise : bool
        Kinect-like depth noise and dropouts (the reward's calibration).

    Attributes
    ----------
    model : DualArmModel
    towel : TowelConfig
    reward : TowelRewardConfig
    n_steps : int
    duration, settle_time, dt : float
        ``dt`` is the rollout's sample period ``duration / (n_steps - 1)`` [s].
    K : numpy.ndarray, shape (3, 3)
        Intrinsics of the roof camera (:meth:`camera`).
    grasp : dict of str to numpy.ndarray, shape (7,)
        Joint positions [rad] of each arm with its gripper on its towel corner.
    rotation : dict of str to numpy.ndarray, shape (3, 3)
        Gripper rotation held by the IK (the home rotation, pointing down).
    cloth_times : numpy.ndarray, shape (duration / CLOTH_DT + 1,)
        Times [s] of the gripper positions handed to the cloth, one per cloth step.
    """

    def __init__(self, model: DualArmModel | None = None, towel: TowelConfig | None = None,
                 reward: TowelRewardConfig | None = None, *, n_steps: int = N_STEPS,
                 duration: float = DURATION, settle_time: float = SETTLE_TIME, camera_noise: bool = True) -> None:
        self.model = DualArmModel() if model is None else model
        self.towel = TowelConfig() if towel is None else towel
        if not isinstance(self.towel, TowelConfig):
            raise ValueError(f"towel must be a TowelConfig, got {type(self.towel).__name__}")
        if reward is None:
            a_ref, b_ref = reference_sides(self.towel)
            reward = TowelRewardConfig(a_ref=a_ref, b_ref=b_ref)
        if not isinstance(reward, TowelRewardConfig):
            raise ValueError(f"reward must be a TowelRewardConfig, got {type(reward).__name__}")
        self.reward = reward
        self.n_steps = positive_int(n_steps, "n_steps", minimum=2)
        self.duration = positive_float(duration, "duration")
        self.settle_time = positive_float(settle_time, "settle_time", allow_zero=True)
        self.dt = self.duration / (self.n_steps - 1)
        self.camera_noise = bool(camera_noise)
        self.K = VirtualKinect().K
        self._ik = {arm: ArmIK(self.model, arm) for arm in ARMS}
        self.rotation = {arm: self.model.fk(arm, self.model.config(arm).home)[1] for arm in ARMS}
        flat = Towel(self.towel, np.random.default_rng(0))
        corners = flat.positions[flat.corner_indices]  # left, right
        self.grasp = {arm: self._ik[arm].solve(corner[None], self.model.config(arm).home, self.rotation[arm]).q[0]
                      for arm, corner in zip(ARMS, corners)}
        self.cloth_times = np.linspace(0.0, self.duration, round(self.duration / CLOTH_DT) + 1)

    # ---------------------------------------------------------------- parts
    def camera(self, rng: np.random.Generator) -> VirtualKinect:
        """The roof Kinect that scores a rollout, its depth noise and dropouts (if ``camera_noise``) drawn from ``rng``."""
        noise = {"depth_noise": KINECT_DEPTH_NOISE, "dropout": KINECT_DROPOUT} if self.camera_noise else {}
        return VirtualKinect(rng=rng_or_error(rng), **noise)

    def measure(self, rgb: np.ndarray, depth: np.ndarray) -> FoldShape:
        """The towel's bounding rectangle and wrinkle indicator in a camera image.

        Parameters
        ----------
        rgb : numpy.ndarray, shape (H, W, 3), uint8
            Colour image.
        depth : numpy.ndarray, shape (H, W)
            Depth [m], NaN where invalid.

        Returns
        -------
        FoldShape
            Measured with the reward's segmentation, rectangle fit and
            smoothing (:attr:`reward`), through the intrinsics :attr:`K`.

        Raises
        ------
        ValueError
            If no towel is seen or an image is malformed.
        """
        mask = segment_towel(rgb)
        fit = fit_rectangle(mask, depth, self.K)
        slope = -r_wrinkle(depth, mask, self.K, wrinkle_weight=1.0, smoothing=self.reward.smoothing,
                           edge_margin=self.reward.edge_margin)
        return FoldShape(fit.a, fit.b, fit.ratio, slope)

    def flat_shape(self, rng: np.random.Generator | int) -> FoldShape:
        """:meth:`measure` of the untouched towel lying flat (no motion), seen by :meth:`camera`.

        Parameters
        ----------
        rng : numpy.random.Generator or int
            Seeds the towel and the camera noise like :meth:`score`.

        Returns
        -------
        FoldShape
            The unfolded towel's sides (``size_x`` by ``size_y``) and the
            wrinkle indicator of a flat towel under this camera's noise.
        """
        towel_rng, camera_rng = _generator(rng).spawn(2)
        rgb, depth = TowelScene(towel_rng, self.towel, camera=self.camera(camera_rng), control_dt=CLOTH_DT).render()
        return self.measure(rgb, depth)

    def plan(self, arm: str, path: object) -> JointReference:
        """Joint reference of one arm for its rollout path.

        Parameters
        ----------
        arm : {"left", "right"}
        path : array_like, shape (n_steps, 3)
            Gripper positions [m], base frame, uniform in time over ``duration``.

        Returns
        -------
        JointReference
            Starting at time 0, sample period :attr:`dt`, within the joint limits.

        Raises
        ------
        IKError
            If a point of the path cannot be reached.
        TrajectoryLimitError
            If the reference exceeds a joint velocity or acceleration limit.
        ValueError
            If the path is malformed.
        """
        points = finite_array(path, f"{check_arm(arm)}_path", shape=(self.n_steps, 3))
        q_path = self._ik[arm].solve(points, self.grasp[arm], self.rotation[arm]).q
        reference = JointReference(q_path, self.dt)
        config = self.model.config(arm)
        reference.check_limits(config.velocity_limit, config.acceleration_limit, config.joint_names)
        return reference

    def joint_accelerations(self, references: dict[str, JointReference]) -> np.ndarray:
        """Reference accelerations at the rollout's sample times, shape (n_steps, 14) [rad/s²], left then right."""
        times = np.arange(self.n_steps) * self.dt
        return np.hstack([np.array([references[arm].evaluate(t)[2] for t in times]) for arm in ARMS])

    def gripper_paths(self, references: dict[str, JointReference]) -> tuple[np.ndarray, np.ndarray]:
        """Forward kinematics of the references at :attr:`cloth_times`: left, right, each (n, 3) [m]."""
        out = []
        for arm in ARMS:
            q = np.array([references[arm].evaluate(t)[0] for t in self.cloth_times])
            out.append(self.model.fk_path(arm, q)[0])
        return out[0], out[1]

    def score(self, grippers_left: object, grippers_right: object, joint_accelerations: object,
              rng: np.random.Generator | int, snapshot_times: Sequence[float] = ()) -> TowelRollout:
        """Fold the towel with the grippers on the given paths and score the result.

        Parameters
        ----------
        grippers_left, grippers_right : array_like, shape (n, 3)
            Gripper positions [m] at :attr:`cloth_times` (``n`` of them).
        joint_accelerations : array_like, shape (n_samples, 14)
            Joint accelerations of the rollout for ``R_acc`` [rad/s²].
        rng : numpy.random.Generator or int
            Seeds the towel's grip strengths and the camera noise (an int is
            a seed; a Generator is advanced).
        snapshot_times : sequence of float
            Extra images [s from the start], see :meth:`TowelScene.run_fold`
            (they draw camera noise too, see :meth:`evaluate`).

        Returns
        -------
        TowelRollout
        """
        n = self.cloth_times.size
        grip_l = finite_array(grippers_left, "grippers_left", shape=(n, 3))
        grip_r = finite_array(grippers_right, "grippers_right", shape=(n, 3))
        towel_rng, camera_rng = _generator(rng).spawn(2)
        camera = self.camera(camera_rng)
        scene = TowelScene(towel_rng, self.towel, camera=camera, control_dt=CLOTH_DT)
        fold = scene.run_fold(grip_l, grip_r, self.duration, self.settle_time, snapshot_times)
        try:
            total, terms = towel_reward(fold.rgb, fold.depth, camera.K, joint_accelerations, self.reward)
        except ValueError as exc:  # the images are well formed: the towel was not found
            return TowelRollout(FAILURE_REWARD, f"towel not scored: {exc}", grasped=fold.grasped, fold=fold)
        return TowelRollout(total, terms=terms, grasped=fold.grasped, fold=fold)

    # ------------------------------------------------------------ rollouts
    def evaluate(self, left: object, right: object, rng: np.random.Generator | int,
                 snapshot_times: Sequence[float] = ()) -> TowelRollout:
        """Score one rollout: workspace, IK, references, limits, cloth fold, images, reward.

        Parameters
        ----------
        left, right : array_like, shape (n_steps, 3)
            Gripper paths [m], base frame, uniform in time over ``duration``.
        rng : numpy.random.Generator or int
            Seeds the towel's grip strengths and the camera noise; the same
            seed and paths give the same outcome.
        snapshot_times : sequence of float
            Extra images [s from the start] kept in ``fold.snapshots``. They
            draw camera noise too, so the final image's noise, and the reward
            (by a few hundredths), differ from a rollout without them.

        Returns
        -------
        TowelRollout
            With ``failure`` set and :data:`FAILURE_REWARD` if a point is
            outside the workspace or out of reach, a joint limit is exceeded
            or the towel is not found.

        Raises
        ------
        ValueError
            If the paths are malformed (wrong shape, NaN) or ``rng`` is neither
            a Generator nor an int.
        """
        paths = {"left": finite_array(left, "left", shape=(self.n_steps, 3)),
                 "right": finite_array(right, "right", shape=(self.n_steps, 3))}
        references = {}
        for arm in ARMS:
            try:
                references[arm] = self.plan(arm, paths[arm])
            except (IKError, TrajectoryLimitError) as exc:
                return TowelRollout(FAILURE_REWARD, f"{arm} arm: {exc}")
        for arm in ARMS:
            inside = self.model.workspace.contains(paths[arm])
            if not inside.all():
                i = int(np.argmin(inside))
                return TowelRollout(FAILURE_REWARD, f"{arm} arm: point {i} {np.round(paths[arm][i], 3).tolist()} m "
                                                    "is outside the configured workspace")
        return self.score(*self.gripper_paths(references), self.joint_accelerations(references), rng,
                          snapshot_times)


def _generator(rng: object) -> np.random.Generator:
    """``rng`` itself if a Generator, a new one seeded with it if an int; else ValueError naming ``rng``."""
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
        return np.random.default_rng(int(rng))
    return rng_or_error(rng)

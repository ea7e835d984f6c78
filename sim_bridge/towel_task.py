"""The towel-folding task of Section V-B, scored without ROS as the node system scores it.

Task constants: ProMPs of :data:`N_BASIS` = 15 basis functions per axis with
width :data:`WIDTH` = 0.0167 (the paper's); trajectories of :data:`N_STEPS`
samples over :data:`DURATION` seconds; the paper's protocol of
:data:`UPDATES` = 5 updates of :data:`ROLLOUTS` = 12 rollouts reusing the
previous :data:`REUSE` = 12, with the paper's REPS (:data:`M_STEP`,
``"weighted_ml"``). :func:`demos` draws a person's kinesthetic folds (the
scripted teacher of the simulated robot uses the same function through
:func:`sim_bridge.teacher.task_demos`).

Scoring a rollout (:meth:`TowelTask.evaluate`): the simulated world is reset
to the towel scene (flat towel, grippers open on the near corners), both arm
executors' control cores execute the paths on it
(:func:`sim_bridge.rollout.run_rollout`: IK, approach, computed torque at
:data:`CONTROL_RATE`, grippers closing where each rollout starts, the cloth
pulling on the compliant arms, release at the end), the towel settles for
:data:`SETTLE_TIME`, the roof Kinect (with depth noise and dropouts) renders
it and :func:`~symlearn_ros.perception.towel_reward.towel_reward` scores it
with the executors' commanded joint accelerations for ``R_acc``. A rollout
with a point outside the workspace, whose IK fails, whose reference exceeds a
joint limit, or whose towel the camera does not find is *failed*: it is not
executed (or cannot be scored) and gets :data:`FAILURE_REWARD` with the
reason, no exception. As the learner does, the paths are first kept
inside the workspace box (``COMMAND_MARGIN`` within it): a sample below the
table top is pressed onto it. ``docs/towel.md`` holds the measurements behind the
constants.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from sim_bridge.camera import KINECT_DEPTH_NOISE, KINECT_DROPOUT, VirtualKinect
from sim_bridge.cloth import TowelConfig
from sim_bridge.rollout import plan_rollout, run_rollout
from sim_bridge.towel_scene import TowelScene, demonstration_fold_paths, fold_slips
from sim_bridge.world import SimWorld
from symlearn_ros.perception.towel_reward import (
    TowelRewardConfig,
    fit_rectangle,
    r_wrinkle,
    reference_sides,
    segment_towel,
    towel_reward,
)
from symlearn_ros.robot.model import ARMS, COMMAND_MARGIN, DualArmModel
from symlearn_ros.robot.rollout_execution import ArmRolloutExecutor
from symlearn_ros.towel_fold import (
    APPROACH_TIME,
    CONTROL_RATE,
    DURATION,
    N_STEPS,
    PHYSICS_SUBSTEPS,
    SETTLE_TIME,
)
from symlearn_ros.validation import finite_array, positive_float, positive_int, rng_or_error

#: Deviation scale of the teacher's demonstrations (``demonstration_fold_paths``).
DEMO_SPREAD = 1.0
#: Attempts at one demonstration before the teacher gives up (a slipped one is redone).
MAX_DEMO_ATTEMPTS = 20
#: Reward of a failed rollout (outside the workspace, IK failure, joint limit, towel not seen): below
#: every executed fold (crumpled folds that lost the towel score about -11 to -16).
FAILURE_REWARD = -20.0


def demos(
    k: int,
    rng: np.random.Generator,
    *,
    n_steps: int = N_STEPS,
    spread: float = DEMO_SPREAD,
    config: TowelConfig | None = None,
    on_redo: Callable[[int], None] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """A person's kinesthetic towel folds (see :func:`~sim_bridge.towel_scene.demonstration_fold_paths`).

    A person whose grip slips during a demonstration lets go and does it
    again: each drawn fold is checked on the towel
    (:func:`~sim_bridge.towel_scene.fold_slips`) and drawn anew while a grip
    slips, up to :data:`MAX_DEMO_ATTEMPTS` times.

    Parameters
    ----------
    k : int
        Number of demonstrations (>= 2).
    rng : numpy.random.Generator
        Source of every random draw (the folds and the towels they are checked on).
    n_steps : int
        Samples per demonstration ``N_t``.
    spread : float
        Deviation scale (1: a teacher's demonstrations).
    config : TowelConfig, optional
        The towel (default ``TowelConfig()``).
    on_redo : callable, optional
        Called with the demonstration's index each time one is redone.

    Returns
    -------
    left, right : numpy.ndarray, shape (k, n_steps, 3)
        Gripper positions [m] of the left (first) and right arm, base frame.

    Raises
    ------
    RuntimeError
        If a demonstration slips :data:`MAX_DEMO_ATTEMPTS` times in a row.
    """
    count = positive_int(k, "k", minimum=2)
    gen = rng_or_error(rng)
    pairs = []
    for i in range(count):
        for _ in range(MAX_DEMO_ATTEMPTS):
            left, right = demonstration_fold_paths(gen, n_steps, spread, config)
            if not fold_slips(left, right, gen.spawn(1)[0], DURATION, config):
                break
            if on_redo is not None:
                on_redo(i)
        else:
            raise RuntimeError(f"demonstration {i} slipped {MAX_DEMO_ATTEMPTS} times in a row (spread {spread})")
        pairs.append((left, right))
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
    grasped, slipped : numpy.ndarray, shape (2,), bool
        Whether the left and right grippers still held cloth at the end of
        their trajectories, and whether it slid in them (False, False if the
        rollout was not executed).
    pinched : numpy.ndarray, shape (2,), int
        Particles each gripper closed on where the rollout started.
    executed : dict of str to numpy.ndarray, shape (n_steps, 3)
        Each arm's gripper positions at the sample times [m] (empty if not executed).
    rgb : numpy.ndarray, shape (H, W, 3), uint8, or None
    depth : numpy.ndarray, shape (H, W), float32, or None
        Final images (None if not executed).
    snapshots : dict of float to (rgb, depth)
        Images at the requested times [s from the start].
    """

    reward: float
    failure: str = ""
    terms: dict[str, float] = field(default_factory=dict)
    grasped: np.ndarray = field(default_factory=lambda: np.zeros(2, dtype=bool))
    slipped: np.ndarray = field(default_factory=lambda: np.zeros(2, dtype=bool))
    pinched: np.ndarray = field(default_factory=lambda: np.zeros(2, dtype=int))
    executed: dict[str, np.ndarray] = field(default_factory=dict)
    rgb: np.ndarray | None = None
    depth: np.ndarray | None = None
    snapshots: dict[float, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """Whether the rollout was executed and scored."""
        return not self.failure

    @property
    def lost(self) -> bool:
        """Whether the rollout was executed and a gripper ended holding no cloth."""
        return self.rgb is not None and not bool(self.grasped.all())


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
    reward : TowelRewardConfig, optional
        Reward references and weights (default: the default weights with the
        references of the default towel folded in half, :func:`reference_sides`).
    n_steps : int
        Samples of every rollout path.
    duration : float
        Duration of the motion [s].
    settle_time : float
        Time between the end of the trajectories and the final image [s].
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
    world : SimWorld
        The simulated robot and towel the rollouts run on.
    """

    def __init__(
        self,
        model: DualArmModel | None = None,
        reward: TowelRewardConfig | None = None,
        *,
        n_steps: int = N_STEPS,
        duration: float = DURATION,
        settle_time: float = SETTLE_TIME,
        camera_noise: bool = True,
    ) -> None:
        self.model = DualArmModel() if model is None else model
        self.towel = TowelConfig()
        if reward is None:
            a_ref, b_ref = reference_sides(self.towel.size_x, self.towel.size_y)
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
        self.world = SimWorld(self.model, 1.0 / CONTROL_RATE, PHYSICS_SUBSTEPS, camera_noise=self.camera_noise)
        self._executors = {arm: ArmRolloutExecutor(self.model, arm) for arm in ARMS}
        self._rotations = {arm: self.model.fk(arm, self.model.config(arm).home)[1] for arm in ARMS}
        self._box = self.model.workspace.shrunk(COMMAND_MARGIN)

    # ---------------------------------------------------------------- parts
    def camera(self, rng: np.random.Generator) -> VirtualKinect:
        """The roof Kinect that scores a rollout; depth noise and dropouts (if ``camera_noise``) drawn from ``rng``."""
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
        slope = -r_wrinkle(
            depth,
            mask,
            self.K,
            wrinkle_weight=1.0,
            smoothing=self.reward.smoothing,
            edge_margin=self.reward.edge_margin,
        )
        return FoldShape(fit.a, fit.b, fit.ratio, slope)

    def flat_shape(self, rng: np.random.Generator | int) -> FoldShape:
        """:meth:`measure` of the untouched towel lying flat (no motion), seen by :meth:`camera`.

        Parameters
        ----------
        rng : numpy.random.Generator or int
            Seeds the towel and the camera noise like :meth:`evaluate`.

        Returns
        -------
        FoldShape
            The unfolded towel's sides (``size_x`` by ``size_y``) and the
            wrinkle indicator of a flat towel under this camera's noise.
        """
        towel_rng, camera_rng = _generator(rng).spawn(2)
        rgb, depth = TowelScene(towel_rng, self.towel, camera=self.camera(camera_rng)).render()
        return self.measure(rgb, depth)

    # ------------------------------------------------------------ rollouts
    def _reset(self, rng: np.random.Generator | None) -> None:
        """The towel scene at sim time 0: a rollout's outcome must not depend on the rollouts scored before it
        (the executors' references are evaluated at ``t - t0``, which rounds differently at other times)."""
        self.world.reset("towel_fold", rng=rng)
        self.world.restart_clock()

    def plan(self, left: object, right: object) -> None:
        """Check that the robot would execute a rollout (workspace, IK, joint limits) without executing it.

        Raises
        ------
        ValueError
            Naming the arm and the reason, as :meth:`evaluate`'s failure does.
        """
        paths = {
            "left": finite_array(left, "left", shape=(self.n_steps, 3)),
            "right": finite_array(right, "right", shape=(self.n_steps, 3)),
        }
        self._reset(None)
        plan_rollout(self.world, self._executors, paths, self.dt, APPROACH_TIME, self._rotations)
        for executor in self._executors.values():
            executor.cancel()

    def evaluate(
        self, left: object, right: object, rng: np.random.Generator | int, snapshot_times: Sequence[float] = ()
    ) -> TowelRollout:
        """Execute one rollout on the simulated robot and score the fold.

        Parameters
        ----------
        left, right : array_like, shape (n_steps, 3)
            Gripper paths [m], base frame, uniform in time over ``duration``.
        rng : numpy.random.Generator or int
            Seeds the towel's grip friction and the camera noise; the same
            seed and paths give the same outcome.
        snapshot_times : sequence of float
            Extra images [s from the start] kept in ``snapshots``.

        Returns
        -------
        TowelRollout
            With ``failure`` set and :data:`FAILURE_REWARD` if an executor
            refuses a path (workspace, IK, joint limits) or the towel is not found.

        Raises
        ------
        ValueError
            If the paths are malformed (wrong shape, NaN) or ``rng`` is neither
            a Generator nor an int.
        """
        # Kept inside the executors' workspace box, as the learner commands them (a sample below the table top
        # is pressed onto it).
        paths = {
            "left": self._box.clip(finite_array(left, "left", shape=(self.n_steps, 3))),
            "right": self._box.clip(finite_array(right, "right", shape=(self.n_steps, 3))),
        }
        self._reset(_generator(rng))
        try:
            done = run_rollout(
                self.world,
                self._executors,
                paths,
                self.dt,
                APPROACH_TIME,
                self._rotations,
                self.settle_time,
                snapshot_times,
            )
        except ValueError as exc:  # an executor refused a path: it is not executed
            return TowelRollout(FAILURE_REWARD, str(exc))
        assert done.rgb is not None and done.depth is not None
        seen = {
            "grasped": done.grasped,
            "slipped": done.slipped,
            "pinched": done.pinched,
            "rgb": done.rgb,
            "depth": done.depth,
            "snapshots": done.snapshots,
            "executed": {arm: out.executed for arm, out in done.outcomes.items()},
        }
        try:
            total, terms = towel_reward(done.rgb, done.depth, self.K, done.joint_accelerations, self.reward)
        except ValueError as exc:  # the images are well formed: the towel was not found
            return TowelRollout(FAILURE_REWARD, f"towel not scored: {exc}", **seen)
        return TowelRollout(total, terms=terms, **seen)


def _generator(rng: object) -> np.random.Generator:
    """``rng`` itself if a Generator, a new one seeded with it if an int; else ValueError naming ``rng``."""
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
        return np.random.default_rng(int(rng))
    return rng_or_error(rng)

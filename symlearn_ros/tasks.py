"""The bimanual tasks by name: demonstrations, ProMP settings, execution settings.

One registry for the learner (which ProMP basis, duration, surface kind and
REPS defaults to use) and the reward evaluator (how to score); the simulated
teacher's demonstrations are ``sim_bridge.teacher.task_demos``. Task names follow docs/design.md section 7:
``path_plane``, ``path_sphere``, ``path_cylinder``, ``valve`` (the simulation
study of Table I and its anti-symmetric extension) and ``towel_fold``
(Table II).
"""

from __future__ import annotations

from dataclasses import dataclass

from symlearn_ros import towel_fold
from symlearn_ros.experiments import path_tasks
from symlearn_ros.learning import DEFAULT_EPSILON, DEFAULT_REUSE, SURFACE_MIN_VARIANCE
from symlearn_ros.reps import DEFAULT_M_STEP

TASK_NAMES = (*path_tasks.TASK_NAMES, "towel_fold")


@dataclass(frozen=True)
class TaskSpec:
    """Settings of one task.

    Attributes
    ----------
    name : str
    n_basis, width : int, float
        ProMP basis (paper: 10 / 0.02 in simulation, 15 / 0.0167 for the towel).
    exploration : float
        Variance [m²] added to the weight covariance fitted to the demonstrations
        (the initial exploration).
    surface_min_variance : float
        RSL's variance floor of the surface parameters.
    n_steps : int
        Samples of a trajectory (uniform in phase).
    duration : float
        Movement duration on the robot [s].
    surface : str
        The task's natural symmetry kind (``auto`` selects among all).
    epsilon : float
        Default REPS KL bound.
    m_step : str
        REPS M-step (:data:`symlearn_ros.reps.M_STEPS`).
    reuse : int
        Default number of previous rollouts reused in a REPS update.
    scene : str
        ``""`` (arms only) or ``"towel"`` (the cloth, reset before every rollout).
    release_at_end : bool
        Open the grippers when the trajectory ends.
    grasp_start : bool
        Every rollout starts where the demonstrations start
        (:func:`~symlearn_ros.learning.demonstrated_start`, applied by
        :func:`~symlearn_ros.learning.pin_start`): the grippers close on an
        object there, as the towel's corners are held in the paper's
        experiment from the start of every rollout.
    """

    name: str
    n_basis: int
    width: float
    exploration: float
    surface_min_variance: float
    n_steps: int
    duration: float
    surface: str
    epsilon: float
    m_step: str
    reuse: int
    scene: str
    release_at_end: bool
    grasp_start: bool


def check_task(name: str) -> str:
    """Return ``name`` if it is a known task, else raise ValueError."""
    if name not in TASK_NAMES:
        raise ValueError(f"unknown task {name!r}; known tasks: {', '.join(TASK_NAMES)}")
    return name


def task_spec(name: str) -> TaskSpec:
    """The settings of a task."""
    check_task(name)
    if name == "towel_fold":
        return TaskSpec(
            name,
            towel_fold.N_BASIS,
            towel_fold.WIDTH,
            towel_fold.EXPLORATION,
            towel_fold.SURFACE_MIN_VARIANCE,
            towel_fold.N_STEPS,
            towel_fold.DURATION,
            "plane",
            towel_fold.EPSILON,
            towel_fold.M_STEP,
            towel_fold.REUSE,
            "towel",
            True,
            True,
        )
    task = path_tasks.make_path_task(name)
    return TaskSpec(
        name,
        10,
        0.02,
        path_tasks.EXPLORATION,
        SURFACE_MIN_VARIANCE,
        task.n_steps,
        task.duration,
        task.surface_kind,
        DEFAULT_EPSILON,
        DEFAULT_M_STEP,
        DEFAULT_REUSE,
        "",
        False,
        False,
    )

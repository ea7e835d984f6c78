"""The towel-folding task of Section V-B as the library knows it: the towel, its fold, the protocol.

What the learner, the reward evaluator and any robot (simulated or real) share
about the task: the towel's size (:data:`TOWEL_SIZE`, folded in half along x
by the task), the ProMP settings, the trajectory's sampling and the learning
protocol of Table II. The simulated scene that executes and scores the task
lives in ``sim_bridge`` (``sim_bridge.towel_task``), which depends on this
module, never the reverse.
"""

from __future__ import annotations

#: Side lengths of the towel along x (folded in half by the task) and y [m].
TOWEL_SIZE = (0.32, 0.30)
#: ProMP basis functions per axis ``M`` and their width ``h`` (paper, Section V-B).
N_BASIS = 15
WIDTH = 0.0167
#: Samples of a trajectory, uniform in time over :data:`DURATION`.
N_STEPS = 100
#: Movement duration [s].
DURATION = 4.0
#: Time the towel settles after the grippers open, before the final image [s].
SETTLE_TIME = 1.0
#: Control rate of the simulated robot [Hz] and physics steps per control period (2 ms physics), as the
#: main job runs it (``symlearn main``).
CONTROL_RATE, PHYSICS_SUBSTEPS = 250.0, 2
#: Time from a rollout's arrival to its common start time [s]: the learner's ``approach_time_after_reset``
#: (after the reset the arms are at the demonstrations' start, where every rollout starts: ``TaskSpec.grasp_start``).
APPROACH_TIME = 0.5
#: Learning protocol of Table II: updates, rollouts per update, reused rollouts.
UPDATES = 5
ROLLOUTS = 12
REUSE = 12
#: REPS KL bound of the sample weights (not given in the paper; the learner's default) and the M-step:
#: the paper's episodic REPS (weighted maximum likelihood, see :mod:`symlearn_ros.reps`).
EPSILON = 1.0
M_STEP = "weighted_ml"
#: Variance floor of the ProMP weight covariance fitted to the demonstrations
#: (``ProMP(min_variance=...)``) [m²], also the floor of the weighted-ML M-step.
#: A regularizer, not extra exploration: the demonstrations' own variability
#: is the initial exploration (the paper's maximum-likelihood fit); 5
#: demonstrations give a 45-dimensional covariance of rank 4, and 1 mm per
#: weight makes it positive definite well under the demonstrations'
#: centimetre spread.
EXPLORATION = 1e-6
#: Variance floor of RSL's surface parameters (see :class:`~symlearn_ros.learning.RSL`): the same
#: regularizer as the weights' (1 mm on the plane's offset, 1 mrad on its normal); the surface's
#: exploration is the per-demonstration covariance of its estimate.
SURFACE_MIN_VARIANCE = 1e-6

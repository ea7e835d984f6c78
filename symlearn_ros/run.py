"""One learning run on a robot, with checkpoints (ROS-free core of the learner node).

A run goes: demonstrations → two ProMPs (Section II) → the symmetry surface
(estimated, or selected among plane/sphere/cylinder by the smallest
KL(ProMP₂‖ProMP₁ˢ), Section IV-B; then refined by minimizing that KL within
the estimate's trust region, Section III-C.3, unless ``RunConfig.refine`` is
off) → a strategy (DL, SL or RSL) → iterations.
Iteration ``k = 0 .. n_updates`` proposes ``n_rollouts`` rollouts, has them
executed and scored by the caller, and (for ``k < n_updates``) updates the
policy with REPS; iteration ``n_updates`` scores the final policy.

Files in the run folder (every write atomic: temporary file, fsync, rename)::

    state.json                   configuration, history, next iteration, checkpoint name
    checkpoints/update_NNNN.npz  the strategy after NNNN updates, with the Generator state
    promp_left.npz, promp_right.npz   the ProMPs fitted to the demonstrations
    demos/<name>.npz             the arrays of each demonstration used (as demo.npz): the report's, on resume too

``state.json`` is written after the checkpoint it names, so a crash at any
point leaves a consistent pair: :meth:`LearningRun.resume` continues with
the next iteration, neither losing nor repeating a completed update, and
proposes exactly the rollouts an uninterrupted run would have.

Failed rollouts: a rollout whose execution or scoring failed (after the
caller's retry) has reward NaN. It is given the lowest reward among the
iteration's scored rollouts (it cannot be better than any of them) so that
REPS moves away from it; if no rollout of an iteration was scored, the
iteration is not counted and is proposed again.
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from symlearn_ros.demos import TaskDemos, save_demo_copies
from symlearn_ros.estimation import (
    ESTIMATORS,
    RECOMMENDED_PARSIMONY,
    describe_refinement,
    estimate_surface,
    refine_estimate,
    select_surface,
)
from symlearn_ros.learning import STRATEGIES, Proposal, Strategy, demonstrated_start, make_strategy
from symlearn_ros.promp import ProMP
from symlearn_ros.reps import load_kernels
from symlearn_ros.storage import confined_path, safe_name, write_json_atomic
from symlearn_ros.surfaces import Surface, surface_from_params
from symlearn_ros.tasks import TaskSpec, check_task, task_spec

RUN_FORMAT = "symlearn_ros.run"
RUN_VERSION = 1
SURFACES = ("auto", "plane", "sphere", "cylinder", "composed")
#: Bounds on what a request may ask for (larger values are refused as absurd).
MAX_UPDATES = 10_000
MAX_ROLLOUTS = 1_000
MAX_EPSILON = 100.0
#: What a readable state.json must hold.
_STATE_KEYS = (
    "run_id",
    "config",
    "demos",
    "surface",
    "n_params",
    "history",
    "next_index",
    "status",
    "checkpoint",
    "orientation_left",
    "orientation_right",
)


@dataclass(frozen=True)
class RunConfig:
    """What a user asks for with the start-learning service."""

    strategy: str
    task: str
    surface: str = "auto"
    n_updates: int = 5
    n_rollouts: int = 10
    n_reuse: int = 0
    epsilon: float = 0.0
    seed: int = 0
    refine: bool = True

    def validated(self) -> RunConfig:
        """This configuration with defaults filled in (epsilon 0 → the task's).

        Raises
        ------
        ValueError
            Naming the first bad field: unknown strategy/task/surface, counts
            out of range, a negative seed, epsilon not in (0, 100], a
            composed surface for a task it cannot describe, ``refine`` not a bool.
        """
        if self.strategy not in STRATEGIES:
            raise ValueError(f"strategy must be one of {', '.join(STRATEGIES)}, got {self.strategy!r}")
        check_task(self.task)
        if self.surface not in SURFACES:
            raise ValueError(f"surface must be one of {', '.join(SURFACES)}, got {self.surface!r}")
        for name, value, low, high in (
            ("n_updates", self.n_updates, 1, MAX_UPDATES),
            ("n_rollouts", self.n_rollouts, 2, MAX_ROLLOUTS),
            ("n_reuse", self.n_reuse, 0, 10 * MAX_ROLLOUTS),
        ):
            if not isinstance(value, (int, np.integer)) or not low <= value <= high:
                raise ValueError(f"{name} must be an integer in [{low}, {high}], got {value!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or not 0 <= self.seed < 2**63:
            raise ValueError(f"seed must be an integer in [0, 2^63), got {self.seed!r}")
        eps = float(self.epsilon)
        if not np.isfinite(eps) or eps < 0 or eps > MAX_EPSILON:
            raise ValueError(
                f"epsilon must be in (0, {MAX_EPSILON}] (0 selects the task default), got {self.epsilon!r}"
            )
        if not isinstance(self.refine, (bool, np.bool_)):
            raise ValueError(f"refine must be a bool, got {self.refine!r}")
        spec = task_spec(self.task)
        return RunConfig(
            self.strategy,
            self.task,
            self.surface,
            int(self.n_updates),
            int(self.n_rollouts),
            int(self.n_reuse),
            eps if eps > 0 else spec.epsilon,
            int(self.seed),
            bool(self.refine),
        )


@dataclass
class IterationRecord:
    """What one iteration did (one entry of the run history)."""

    update_index: int
    rewards: list[float]
    failed: list[int]
    mean_reward: float
    ci95_low: float
    ci95_high: float
    kl: float = float("nan")
    eta: float = float("nan")
    surface: list[float] = field(default_factory=list)


def mean_ci95(values: np.ndarray) -> tuple[float, float, float]:
    """Mean and Student-t 95 % confidence interval of the mean of ``values``."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return float("nan"), float("nan"), float("nan")
    m = float(v.mean())
    if v.size < 2:
        return m, m, m
    half = float(stats.t.ppf(0.975, v.size - 1) * v.std(ddof=1) / np.sqrt(v.size))
    return m, m - half, m + half


def average_quaternion(quats: np.ndarray) -> np.ndarray:
    """Mean of unit quaternions (K, 4) (x, y, z, w) with their signs aligned to the first."""
    q = np.asarray(quats, dtype=float)
    q = q * np.sign(np.sum(q * q[:1], axis=1, keepdims=True) + 1e-300)
    mean = q.sum(axis=0)
    return mean / np.linalg.norm(mean)


def _choose_surface(
    kind: str, promp_left: ProMP, promp_right: ProMP, demos: TaskDemos, spec: TaskSpec, refine: bool
) -> tuple[Surface, np.ndarray, dict[str, Any]]:
    """The symmetry of the demonstrations: estimated (a given kind) or selected by KL (auto), then refined.

    Returns
    -------
    surface : Surface
        The refined estimate (the estimate if ``refine`` is off).
    param_cov : numpy.ndarray, shape (P, P)
        The estimate's parameter covariance (what RSL explores with).
    info : dict
        The ``surface`` entry of state.json: ``kind``, ``how``, ``kl`` (auto:
        every candidate's), ``estimated_params``, ``params`` (the surface
        learned from) and ``refinement`` (:meth:`Refinement.record`, None if
        not refined).
    """
    if kind != "auto":
        surface, cov = estimate_surface(kind, demos.left, demos.right)
        how = "estimated (Appendix: composition of two planes)" if kind == "composed" else "estimated (Section III-C)"
        info: dict[str, Any] = {"kind": kind, "how": how}
    else:
        selection = select_surface(
            promp_left,
            promp_right,
            left=demos.left,
            right=demos.right,
            parsimony=RECOMMENDED_PARSIMONY,
            n_steps=spec.n_steps,
        )
        surface, cov = ESTIMATORS[selection.kind](demos.left, demos.right)
        info = {
            "kind": selection.kind,
            "how": f"selected by the smallest KL(ProMP2 || ProMP1^s) (parsimony {RECOMMENDED_PARSIMONY})",
            "kl": {k: float(v) for k, v in selection.kls.items()},
        }
    info["estimated_params"] = surface.params.tolist()
    info["refinement"] = None
    if refine:
        refinement = refine_estimate(promp_left, promp_right, surface, cov, demos.left.shape[0], n_steps=spec.n_steps)
        info["refinement"] = refinement.record()
        surface = refinement.surface
    info["params"] = surface.params.tolist()
    return surface, cov, info


class LearningRun:
    """A learning run and its folder (see module docstring).

    Use :meth:`create` or :meth:`resume`; then, while not :attr:`finished`,
    ``proposal = run.propose()``, execute and score its rollouts, and
    ``run.complete(proposal, rewards)``.
    """

    def __init__(self, run_dir: Path, state: dict[str, Any], strategy: Strategy, rng: np.random.Generator) -> None:
        self.run_dir = Path(run_dir)
        self.state = state
        self.strategy = strategy
        self.rng = rng
        self.config = RunConfig(**state["config"])
        self.spec = task_spec(self.config.task)
        load_kernels()  # the M-step kernels now: a resumed run's first update takes as long as the next ones

    # ------------------------------------------------------------ create
    @classmethod
    def create(cls, run_dir: Path, config: RunConfig, demos: TaskDemos, run_id: str) -> LearningRun:
        """Fit the ProMPs, choose the surface, build the strategy, write a copy of the demos and checkpoint 0.

        Raises
        ------
        ValueError
            Bad configuration, or demonstrations the ProMPs or estimators reject.
        """
        cfg = config.validated()
        spec = task_spec(cfg.task)
        if demos.left.shape[1] != spec.n_steps:
            raise ValueError(f"demos must be resampled to {spec.n_steps} steps, got {demos.left.shape[1]}")
        promp_left = ProMP(spec.n_basis, spec.width, min_variance=spec.exploration).fit(demos.left)
        promp_right = ProMP(spec.n_basis, spec.width, min_variance=spec.exploration).fit(demos.right)
        surface, surface_cov, surface_info = None, None, {"kind": "none", "how": "DL learns both arms independently"}
        if cfg.strategy != "DL":
            kind = spec.surface if cfg.surface == "auto" and spec.surface == "composed" else cfg.surface
            surface, surface_cov, surface_info = _choose_surface(kind, promp_left, promp_right, demos, spec, cfg.refine)
        strategy = make_strategy(
            cfg.strategy,
            promp_left,
            promp_right,
            surface,
            surface_cov,
            epsilon=cfg.epsilon,
            reuse=cfg.n_reuse,
            m_step=spec.m_step,
            n_steps=spec.n_steps,
            surface_min_variance=spec.surface_min_variance,
            start=demonstrated_start(demos.left, demos.right) if spec.grasp_start else None,
        )
        run_dir = Path(run_dir)
        (run_dir / "checkpoints").mkdir(parents=True, exist_ok=True)
        promp_left.save(run_dir / "promp_left.npz")
        promp_right.save(run_dir / "promp_right.npz")
        save_demo_copies(run_dir / "demos", demos)  # before state.json, which makes the folder a run
        state = _initial_state(run_id, cfg, demos, surface_info, strategy.n_params)
        run = cls(run_dir, state, strategy, np.random.default_rng(cfg.seed))
        run._checkpoint()
        return run

    @classmethod
    def resume(cls, run_dir: Path) -> LearningRun:
        """Reopen a run from its last checkpoint.

        Raises
        ------
        ValueError
            If the folder holds no readable run.
        """
        state = read_state(run_dir)
        path = Path(run_dir) / "state.json"
        try:
            # The checkpoint named in the file must be a plain name inside the run's checkpoints folder.
            checkpoint = confined_path(Path(run_dir) / "checkpoints", state["checkpoint"])
            strategy = Strategy.load(checkpoint)
            rng = Strategy.load_rng(checkpoint)
            if rng is None:
                raise ValueError(f"{checkpoint} holds no generator state")
            run = cls(Path(run_dir), state, strategy, rng)
            run.next_index, run.history  # noqa: B018 - malformed entries fail here, not in the worker
        except (KeyError, TypeError, AttributeError) as exc:
            raise ValueError(f"{path} is malformed: {type(exc).__name__}: {exc}") from exc
        return run

    # -------------------------------------------------------------- state
    @property
    def run_id(self) -> str:
        """The run's id."""
        return self.state["run_id"]

    @property
    def next_index(self) -> int:
        """Index of the next iteration (0 = the initial policy)."""
        return int(self.state["next_index"])

    @property
    def finished(self) -> bool:
        """Whether the final policy has been scored."""
        return self.next_index > self.config.n_updates

    @property
    def history(self) -> list[IterationRecord]:
        """Every completed iteration."""
        return [IterationRecord(**h) for h in self.state["history"]]

    def orientation(self, arm: str) -> np.ndarray:
        """Mean demonstrated gripper orientation (x, y, z, w) of an arm."""
        return np.asarray(self.state[f"orientation_{arm}"])

    def surface(self) -> Surface | None:
        """The current mean symmetry surface (None for DL)."""
        if self.config.strategy == "DL":
            return None
        params = self.state["history"][-1]["surface"] if self.state["history"] else self.state["surface"]["params"]
        return surface_from_params(self.state["surface"]["kind"], params)

    def surface_summary(self) -> str:
        """One line naming the symmetry surface before and after its refinement (:func:`surface_summary`)."""
        return surface_summary(self.state)

    def record_final_mean(self, outcome: dict[str, Any]) -> None:
        """Keep the score of the final mean policy's rollout (reward, terms, metrics) in the state."""
        self.state["final_mean"] = outcome
        write_json_atomic(self.run_dir / "state.json", self.state)

    def set_status(self, status: str, message: str = "") -> None:
        """Record ``running``, ``completed``, ``stopped`` or ``failed`` (persisted)."""
        self.state["status"], self.state["message"] = status, message
        write_json_atomic(self.run_dir / "state.json", self.state)

    # ------------------------------------------------------------- iterate
    def propose(self) -> Proposal:
        """The rollouts of the next iteration (deterministic given the seed)."""
        if self.finished:
            raise ValueError(f"run {self.run_id} is finished")
        return self.strategy.propose(self.config.n_rollouts, self.rng)

    def complete(self, proposal: Proposal, rewards: object) -> IterationRecord | None:
        """Record an iteration's rewards (NaN = failed), update, checkpoint.

        Returns
        -------
        IterationRecord or None
            None if no rollout was scored (the iteration will be proposed again
            from the same checkpoint state).

        Raises
        ------
        ValueError
            Wrong number of rewards or a proposal of another iteration.
        """
        rew = np.asarray(rewards, dtype=float)
        if rew.shape != (proposal.params.shape[0],):
            raise ValueError(
                f"rewards must have one value per rollout ({proposal.params.shape[0]}), got shape {rew.shape}"
            )
        if proposal.update != self.strategy.n_updates:
            raise ValueError("proposal belongs to another iteration")
        failed = np.flatnonzero(~np.isfinite(rew))
        if failed.size == rew.size:
            self._restore_rng()
            return None
        filled = rew.copy()
        filled[failed] = np.min(rew[np.isfinite(rew)])
        mean, low, high = mean_ci95(rew)
        record = IterationRecord(self.next_index, [float(x) for x in rew], failed.tolist(), mean, low, high)
        if self.next_index < self.config.n_updates:
            info = self.strategy.update(proposal, filled)
            record.kl, record.eta = float(info.kl), float(info.eta)
        surface = self.strategy.surface(0)
        if surface is not None:
            record.surface = surface.params.tolist()
        self.state["history"].append(asdict(record))
        self.state["next_index"] = self.next_index + 1
        if self.finished:
            self.state["status"] = "completed"
        self._checkpoint()
        return record

    def _checkpoint(self) -> None:
        name = f"update_{self.strategy.n_updates:04d}.npz"
        if self.finished:
            name = f"final_{self.strategy.n_updates:04d}.npz"
        self.strategy.save(self.run_dir / "checkpoints" / name, self.rng)
        self.state["checkpoint"] = name
        write_json_atomic(self.run_dir / "state.json", self.state)

    def _restore_rng(self) -> None:
        """Rewind the generator to the last checkpoint (an iteration is proposed again)."""
        rng = Strategy.load_rng(self.run_dir / "checkpoints" / self.state["checkpoint"])
        if rng is None:
            raise ValueError(f"checkpoint {self.state['checkpoint']} holds no generator state")
        self.rng = rng

    def rollout_times(self) -> tuple[float, int]:
        """Sample period [s] and number of samples of a rollout on the robot."""
        return self.spec.duration / (self.spec.n_steps - 1), self.spec.n_steps

    def promps(self) -> tuple[ProMP, ProMP]:
        """The ProMPs fitted to the demonstrations."""
        return ProMP.load(self.run_dir / "promp_left.npz"), ProMP.load(self.run_dir / "promp_right.npz")


def read_state(run_dir: Path) -> dict[str, Any]:
    """The contents of a run folder's ``state.json``, checked for format, version and keys.

    Raises
    ------
    ValueError
        If the folder holds no readable run.
    """
    path = Path(run_dir) / "state.json"
    try:
        state = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"no readable run in {run_dir}: {exc}") from exc
    if not isinstance(state, dict) or state.get("format") != RUN_FORMAT or state.get("version") != RUN_VERSION:
        raise ValueError(f"{path} is not a {RUN_FORMAT} v{RUN_VERSION} file")
    missing = [k for k in _STATE_KEYS if k not in state]
    if missing:
        raise ValueError(f"{path} is incomplete: no {', '.join(missing)}")
    return state


def surface_summary(state: dict[str, Any]) -> str:
    """One line naming a run's symmetry surface before and after its refinement (for ``~/status`` and the report).

    E.g. ``"sphere c=(0.594, -0.649, -0.117) r=0.685 -> refined sphere c=(...) r=0.867 (KL(ProMP2 || ProMP1^s)
    107.5 -> 87.28 nats)"``; ``"none (DL learns both arms independently)"`` for DL; runs made before the
    refinement existed, or with it off, name the estimate and say it was not refined.

    Parameters
    ----------
    state : dict
        The run's state (:func:`read_state`).
    """
    info = state["surface"]
    if info["kind"] == "none":
        return f"none ({info['how']})"
    estimated = surface_from_params(info["kind"], info.get("estimated_params", info["params"]))
    record = info.get("refinement")
    if record is None:
        return f"{estimated.describe()} (not refined)"
    refined = surface_from_params(info["kind"], record["params_after"])
    return describe_refinement(estimated, refined, record["kl_before"], record["kl_after"])


def _initial_state(
    run_id: str, cfg: RunConfig, demos: TaskDemos, surface: dict[str, Any], n_params: int
) -> dict[str, Any]:
    """The ``state.json`` of a new run before its first iteration (``surface``: how it was chosen)."""
    return {
        "format": RUN_FORMAT,
        "version": RUN_VERSION,
        "run_id": run_id,
        "config": asdict(cfg),
        "demos": demos.names,
        "demo_problems": demos.problems,
        "orientation_left": average_quaternion(demos.quat_left).tolist(),
        "orientation_right": average_quaternion(demos.quat_right).tolist(),
        "surface": surface,
        "n_params": n_params,
        "history": [],
        "next_index": 0,
        "status": "running",
        "message": "",
    }


def interrupted_runs(runs_dir: Path) -> list[str]:
    """Ids of the runs in ``runs_dir`` whose state says running (their learner was killed); others are skipped."""
    found = []
    for folder in sorted(Path(runs_dir).iterdir()):
        try:
            state = read_state(confined_path(runs_dir, folder.name))
        except ValueError:
            continue  # not a run, unreadable, or a link out of the folder
        if state["status"] == "running":
            found.append(folder.name)
    return found


def start_run(runs_dir: Path, config: RunConfig, demos: TaskDemos) -> LearningRun:
    """A new run in ``runs_dir``, named after its task, strategy, seed and the time.

    Raises
    ------
    ValueError
        Bad configuration or demonstrations, or a run of that name exists; nothing is left behind.
    """
    run_id = safe_name(f"{config.task}-{config.strategy}-s{config.seed}-{time.strftime('%Y%m%d-%H%M%S')}", "run id")
    run_dir = confined_path(runs_dir, run_id)
    if run_dir.exists():
        raise ValueError(f"run {run_id} exists already; wait a second or resume it")
    try:
        return LearningRun.create(run_dir, config, demos, run_id)
    except BaseException:
        shutil.rmtree(run_dir, ignore_errors=True)  # a refused request leaves no half-made run behind
        raise


def resume_run(runs_dir: Path, run_id: str) -> LearningRun:
    """The run ``run_id`` of ``runs_dir`` from its last checkpoint, unless it is complete.

    A finished run without its report (killed at the end) is resumed: it gets its final rollout and report.

    Raises
    ------
    ValueError
        A bad id, no readable run, or a complete run.
    """
    run_dir = confined_path(runs_dir, run_id)
    run = LearningRun.resume(run_dir)
    if run.finished and (run_dir / "report.md").is_file():
        raise ValueError(f"run {run_id} is already complete")
    return run


def load_history_arrays(run_dir: Path) -> dict[str, np.ndarray]:
    """Per-iteration mean reward and CI bounds of a run folder, as arrays (n,)."""
    state = json.loads((Path(run_dir) / "state.json").read_text())
    h = state["history"]
    return {
        "update": np.array([r["update_index"] for r in h]),
        "mean": np.array([r["mean_reward"] for r in h]),
        "low": np.array([r["ci95_low"] for r in h]),
        "high": np.array([r["ci95_high"] for r in h]),
    }

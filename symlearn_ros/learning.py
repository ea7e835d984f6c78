"""Learning strategies for bimanual tasks (Section IV-B): DL, SL and RSL.

All three search the policy with episodic REPS (:mod:`symlearn_ros.reps`)
and share one interface, :class:`Strategy`: ``propose(n_rollouts, rng)``
samples rollouts (:class:`Proposal`: both end-effector trajectories and the
sampled parameters), ``update(proposal, rewards)`` makes one REPS update
(:class:`UpdateInfo`), ``mean_trajectories()`` gives the mean policy's,
``surface(run)`` its symmetry surface (None for DL), and ``save`` /
``Strategy.load`` write and restore exact checkpoints (npz, no pickle, with
the caller's generator so that a restored run continues bit-for-bit).

- :class:`DL` (Double Learning): two ProMPs and two REPS with the same
  rewards, parameters ``[w_1, w_2]``.
- :class:`SL` (Symmetric Learning): one ProMP for the left arm; the right
  arm executes its mirror image through a fixed surface (half the parameters).
- :class:`RSL` (Robust Symmetric Learning): REPS over ``[w_1, rho]``
  (off-diagonal blocks start at zero); every rollout mirrors its left
  trajectory through its own sampled surface.

Surfaces may be planes, spheres, cylinders or compositions of planes.
Strategies run ``n_runs`` independent runs at once (a leading batch axis,
used by the studies to vectorize over seeds). The M-step is a setting
(``m_step``); ``"weighted_ml"`` floors each variance at the floor the initial
distribution was built with (the ProMP's ``min_variance``, RSL's
``surface_min_variance``).
"""

from __future__ import annotations

import json
import os
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from symlearn_ros.promp import ProMP
from symlearn_ros.reps import (
    DEFAULT_COV_SHARE,
    DEFAULT_M_STEP,
    BatchREPS,
    BatchREPSUpdate,
    check_m_step,
    update_validated,
)
from symlearn_ros.storage import read_tagged_npz, write_npz_atomic
from symlearn_ros.surfaces import SURFACE_KINDS, Surface, surface_from_params
from symlearn_ros.symmetrize import symmetrize_promp
from symlearn_ros.validation import covariance, finite_array, finite_rewards, positive_float, positive_int, rng_or_error

#: Strategy names.
STRATEGIES = ("DL", "SL", "RSL")
#: Default KL bound per update [nats] and number of reused rollouts, chosen on
#: the Table I study (``benchmarks/bench_table1.py --mstep``, docs/learning.md).
DEFAULT_EPSILON = 1.0
DEFAULT_REUSE = 10
#: Format tag and version of :meth:`Strategy.save` files.
FILE_FORMAT = "symlearn_ros.Strategy"
FILE_VERSION = 1
#: Variance added to the diagonal of RSL's initial surface-parameter covariance
#: (1 cm for offsets, radii and points, 0.01 ≈ 0.6° for unit normals and axes).
#: The ML covariance of K per-demonstration estimates has rank <= K - 1 (singular
#: for cylinders and composed planes with 5 demonstrations), and RSL could then
#: never move the surface outside the span of the per-demo estimates; the value
#: was chosen on the "unknown" scenarios of Table I (docs/learning.md).
SURFACE_MIN_VARIANCE = 1e-4


@dataclass(frozen=True)
class Proposal:
    """Rollouts proposed by a strategy.

    Single-run shapes are shown; batched proposals have a leading ``B`` axis.

    Attributes
    ----------
    left, right : numpy.ndarray, shape (R, N_t, 3)
        End-effector trajectories of the left (first) and right arm [m].
    params : numpy.ndarray, shape (R, n_params)
        The sampled REPS parameter vectors (DL ``[w_1, w_2]``, SL ``w_1``,
        RSL ``[w_1, rho]``).
    surfaces : numpy.ndarray or None, shape (R, n_surface_params)
        The surface parameters of every rollout (SL: the fixed ``rho_0``
        repeated; DL: None).
    update : int
        Number of updates of the strategy when the rollouts were proposed.
    """

    left: np.ndarray
    right: np.ndarray
    params: np.ndarray
    surfaces: np.ndarray | None
    update: int


@dataclass(frozen=True)
class UpdateInfo:
    """Diagnostics of one update (floats for a single run, arrays (B,) batched).

    Attributes
    ----------
    update : int
        Number of updates done, this one included.
    kl : float or numpy.ndarray
        Achieved ``KL(new || old)`` [nats], the largest over the strategy's
        REPS instances (each is ``<= epsilon``).
    kl_blocks : numpy.ndarray, shape (n_blocks,) or (B, n_blocks)
        The KL of every REPS instance (DL: left and right arm).
    eta : float or numpy.ndarray
        REPS temperature [reward units].
    sample_kl : float or numpy.ndarray
        ``KL(p || uniform)`` of the sample weights [nats] (``epsilon`` unless
        the bound is inactive).
    mean_step, cov_step : float or numpy.ndarray
        Smallest M-step sizes over the REPS instances (see :mod:`symlearn_ros.reps`).
    n_eff : float or numpy.ndarray
        Effective number of samples of the weighting.
    mean_reward : float or numpy.ndarray
        Mean reward of the new rollouts.
    """

    update: int
    kl: float | np.ndarray
    kl_blocks: np.ndarray
    eta: float | np.ndarray
    sample_kl: float | np.ndarray
    mean_step: float | np.ndarray
    cov_step: float | np.ndarray
    n_eff: float | np.ndarray
    mean_reward: float | np.ndarray

    def run(self, b: int) -> UpdateInfo:
        """Diagnostics of run ``b`` with float fields."""
        return UpdateInfo(
            self.update,
            float(self.kl[b]),
            self.kl_blocks[b],
            float(self.eta[b]),
            float(self.sample_kl[b]),
            float(self.mean_step[b]),
            float(self.cov_step[b]),
            float(self.n_eff[b]),
            float(self.mean_reward[b]),
        )


class Strategy(ABC):
    """Common base of :class:`DL`, :class:`SL` and :class:`RSL`.

    Parameters
    ----------
    promp : ProMP
        The basis of both arms' trajectories (its distribution is not used).
    reps : sequence of BatchREPS
        The search distribution of every parameter block (DL: one per arm),
        all with the same ``n_runs`` and settings.
    surface : Surface or None
        The (initial mean) symmetry surface (SL, RSL).
    n_steps : int
        Trajectory samples ``N_t`` of the proposals.
    n_updates : int
        Updates already done (non-zero for a restored checkpoint).
    start : array_like, shape (2, 3), optional
        Where the left and right trajectories must start [m] (a task whose
        grippers grasp an object there first, the towel's corners): every
        trajectory is moved by :func:`pin_start`. None: they start where the
        sampled parameters put them.
    """

    name: ClassVar[str] = ""

    def __init__(
        self,
        promp: ProMP,
        reps: Sequence[BatchREPS],
        surface: Surface | None,
        *,
        n_steps: int,
        n_updates: int = 0,
        start: object | None = None,
    ) -> None:
        if not isinstance(promp, ProMP) or promp.n_dims != 3:
            raise ValueError("promp must be a 3-D ProMP")
        self.promp = promp.with_distribution(np.zeros(promp.n_weights), np.eye(promp.n_weights))
        self.surface0 = surface
        self._reps = list(reps)
        self.n_steps = positive_int(n_steps, "n_steps", minimum=2)
        self.n_updates = positive_int(n_updates, "n_updates", minimum=0)
        self.start = None if start is None else finite_array(start, "start", shape=(2, 3))

    @staticmethod
    def _make_reps(
        blocks: Sequence[tuple[np.ndarray, np.ndarray, object]],
        *,
        epsilon: float,
        reuse: int,
        cov_share: float,
        m_step: str,
        n_runs: int,
    ) -> list[BatchREPS]:
        """One :class:`BatchREPS` per ``(mean (d,), cov (d, d), variance floor)`` block, repeated over ``n_runs``."""
        runs = positive_int(n_runs, "n_runs")
        return [
            BatchREPS(
                epsilon,
                np.repeat(mean[None], runs, axis=0),
                np.repeat(cov[None], runs, axis=0),
                reuse=reuse,
                cov_share=cov_share,
                m_step=m_step,
                min_variance=floor,
            )
            for mean, cov, floor in blocks
        ]

    # ----------------------------------------------------------- settings
    @property
    def epsilon(self) -> float:
        """KL bound per update [nats]."""
        return self._reps[0].epsilon

    @property
    def reuse(self) -> int:
        """Rollouts of the previous update reused in the next one."""
        return self._reps[0].reuse

    @property
    def cov_share(self) -> float:
        """Part of ``epsilon`` given to the covariance by the ``"kl_split"`` M-step."""
        return self._reps[0].cov_share

    @property
    def m_step(self) -> str:
        """The REPS M-step (:data:`symlearn_ros.reps.M_STEPS`)."""
        return self._reps[0].m_step

    @property
    def n_runs(self) -> int:
        """Independent runs learned at once (batch axis ``B``)."""
        return self._reps[0].n_runs

    # ----------------------------------------------------------- structure
    @property
    def n_params(self) -> int:
        """Dimension of the searched parameter vector."""
        return sum(r.dim for r in self._reps)

    def _slices(self) -> list[slice]:
        out, start = [], 0
        for r in self._reps:
            out.append(slice(start, start + r.dim))
            start += r.dim
        return out

    def mean_params(self) -> np.ndarray:
        """Mean of the search distribution of every run, shape (B, n_params)."""
        return np.concatenate([r.mean for r in self._reps], axis=1)

    @abstractmethod
    def _decode(self, params: np.ndarray, n_steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Trajectories (..., n_steps, 3) ×2 and surface parameters (..., S) of parameters (..., n_params)."""

    @abstractmethod
    def surface(self, run: int = 0) -> Surface | None:
        """The symmetry surface of a run's mean policy (None for DL)."""

    @abstractmethod
    def policy_promps(self, run: int = 0) -> tuple[ProMP, ProMP]:
        """The ProMPs of both arms of a run's current policy.

        Returns
        -------
        (ProMP, ProMP)
            Left arm (marginal of ``w_1``) and right arm (DL: its own ProMP;
            SL/RSL: the symmetrization of the left one through the mean surface).
        """

    def trajectories(self, params: object, n_steps: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Left and right trajectories (..., n_steps, 3) of parameter vectors (..., n_params)."""
        p = finite_array(params, "params", ndim=tuple(range(1, 6)))
        if p.shape[-1] != self.n_params:
            raise ValueError(f"params must have {self.n_params} entries in the last axis, got shape {p.shape}")
        left, right, _ = self._paths(
            p, self.n_steps if n_steps is None else positive_int(n_steps, "n_steps", minimum=2)
        )
        return left, right

    def _paths(self, params: np.ndarray, n_steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """:meth:`_decode`, with both trajectories moved to :attr:`start` if it is set."""
        left, right, surfaces = self._decode(params, n_steps)
        if self.start is None:
            return left, right, surfaces
        return pin_start(self.promp, left, self.start[0]), pin_start(self.promp, right, self.start[1]), surfaces

    # ------------------------------------------------------------- batched
    def propose_batch(self, n_rollouts: int, rngs: Sequence[np.random.Generator]) -> Proposal:
        """Sample ``n_rollouts`` rollouts for every run.

        Parameters
        ----------
        n_rollouts : int
        rngs : sequence of numpy.random.Generator, length n_runs
            One generator per run (a run's draws do not depend on the others).

        Returns
        -------
        Proposal
            Arrays with a leading batch axis ``B = n_runs``.
        """
        r = positive_int(n_rollouts, "n_rollouts")
        gens = list(rngs)
        if len(gens) != self.n_runs:
            raise ValueError(f"rngs must hold {self.n_runs} generators (one per run), got {len(gens)}")
        z = np.stack([rng_or_error(g, f"rngs[{i}]").standard_normal((r, self.n_params)) for i, g in enumerate(gens)])
        return self.propose_normals(z)

    def propose_normals(self, z: np.ndarray) -> Proposal:
        """The rollouts of given standard normal draws: :meth:`propose_batch` after its draws.

        ``propose_batch(R, rngs)`` is ``propose_normals(z)`` with ``z[b] =
        rngs[b].standard_normal((R, n_params))``; a caller that draws the
        normals of several updates at once (``standard_normal((k, R,
        n_params))`` gives the same numbers as ``k`` calls in a row) passes
        each update's here.

        Parameters
        ----------
        z : numpy.ndarray, shape (B, R, n_params)
            C-contiguous standard normal draws of every run.

        Returns
        -------
        Proposal
        """
        if z.ndim != 3 or z.shape[0] != self.n_runs or z.shape[2] != self.n_params or z.shape[1] < 1:
            raise ValueError(f"z must have shape ({self.n_runs}, R >= 1, {self.n_params}), got {z.shape}")
        parts = []
        for reps, sl in zip(self._reps, self._slices()):
            chol = reps.cholesky()
            parts.append(reps.mean[:, None, :] + np.matmul(z[:, :, sl], chol.transpose(0, 2, 1)))
        params = np.concatenate(parts, axis=2)
        left, right, surfaces = self._paths(params, self.n_steps)
        return Proposal(left, right, params, surfaces, self.n_updates)

    def update_batch(self, proposal: Proposal, rewards: object) -> UpdateInfo:
        """Update every run from the rewards of its proposed rollouts.

        Parameters
        ----------
        proposal : Proposal
            The batched proposal returned by :meth:`propose_batch` since the last update.
        rewards : array_like, shape (B, R)

        Returns
        -------
        UpdateInfo
            Fields of shape (B,).

        Raises
        ------
        ValueError
            Stale or foreign proposal, wrong number of rewards, NaN/inf rewards.
        """
        return update_batches([self], [proposal], [rewards])[0]

    def _checked_update(self, proposal: Proposal, rewards: object) -> tuple[np.ndarray, np.ndarray]:
        """The proposal's parameters (B, R, n_params) and the rewards (B, R), checked for an update now."""
        if not isinstance(proposal, Proposal):
            raise ValueError(f"proposal must be a Proposal, got {type(proposal).__name__}")
        if proposal.update != self.n_updates:
            raise ValueError(
                f"proposal was made at update {proposal.update}, the strategy is at update {self.n_updates}"
            )
        params = proposal.params
        if params.ndim != 3 or params.shape[0] != self.n_runs or params.shape[2] != self.n_params:
            raise ValueError(f"proposal params must have shape ({self.n_runs}, R, {self.n_params}), got {params.shape}")
        return finite_array(params, "proposal params"), finite_rewards(rewards, params.shape[:2], "rollout")

    def _finish_update(self, results: Sequence[BatchREPSUpdate], rewards: np.ndarray) -> UpdateInfo:
        """Count the update and summarize its blocks' results."""
        self.n_updates += 1
        kl_blocks = np.stack([res.kl for res in results], axis=1)
        return UpdateInfo(
            update=self.n_updates,
            kl=kl_blocks.max(axis=1),
            kl_blocks=kl_blocks,
            eta=results[0].eta,
            sample_kl=results[0].sample_kl,
            mean_step=np.min(np.stack([res.mean_step for res in results], axis=1), axis=1),
            cov_step=np.min(np.stack([res.cov_step for res in results], axis=1), axis=1),
            n_eff=results[0].n_eff,
            mean_reward=rewards.mean(axis=1),
        )

    def mean_trajectories_batch(self, n_steps: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Trajectories of every run's mean policy, each (B, n_steps, 3)."""
        return self.trajectories(self.mean_params(), n_steps)

    # ---------------------------------------------------------- single run
    def _single(self) -> None:
        if self.n_runs != 1:
            raise ValueError(f"this strategy holds {self.n_runs} runs; use the *_batch methods")

    def propose(self, n_rollouts: int, rng: np.random.Generator) -> Proposal:
        """Sample rollouts (single run): ``left``/``right`` (R, N_t, 3), ``params`` (R, n_params)."""
        self._single()
        p = self.propose_batch(n_rollouts, [rng])
        return Proposal(p.left[0], p.right[0], p.params[0], None if p.surfaces is None else p.surfaces[0], p.update)

    def update(self, proposal: Proposal, rewards: object) -> UpdateInfo:
        """One REPS update from the rewards (R,) of a proposal (single run)."""
        self._single()
        if not isinstance(proposal, Proposal):
            raise ValueError(f"proposal must be a Proposal, got {type(proposal).__name__}")
        rew = finite_rewards(rewards, proposal.params.shape[:1], "rollout")
        batched = Proposal(
            proposal.left[None],
            proposal.right[None],
            proposal.params[None],
            None if proposal.surfaces is None else proposal.surfaces[None],
            proposal.update,
        )
        return self.update_batch(batched, rew[None]).run(0)

    def mean_trajectories(self, n_steps: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Left and right trajectories (n_steps, 3) of the mean policy (single run)."""
        self._single()
        left, right = self.mean_trajectories_batch(n_steps)
        return left[0], right[0]

    # ---------------------------------------------------------- checkpoint
    def _header(self) -> dict:
        return {
            "strategy": self.name,
            "epsilon": self.epsilon,
            "reuse": self.reuse,
            "cov_share": self.cov_share,
            "m_step": self.m_step,
            "n_steps": self.n_steps,
            "n_runs": self.n_runs,
            "n_updates": self.n_updates,
            "promp": {
                "n_basis": self.promp.n_basis,
                "width": self.promp.width,
                "ridge": self.promp.ridge,
                "min_variance": self.promp.min_variance,
                "obs_noise": self.promp.obs_noise,
            },
            "surface_kind": None if self.surface0 is None else self.surface0.kind,
            "start": None if self.start is None else self.start.tolist(),
        }

    def save(self, path: str | os.PathLike[str], rng: np.random.Generator | None = None) -> Path:
        """Write an exact checkpoint (``.npz``, no pickle; written atomically).

        Parameters
        ----------
        path : path-like
            ``.npz`` is appended if missing.
        rng : numpy.random.Generator, optional
            The generator driving :meth:`propose`; its state is stored so that
            :meth:`load_rng` restores it and the run continues bit-for-bit.

        Returns
        -------
        pathlib.Path
        """
        header = self._header()
        header["rng_state"] = None if rng is None else rng_or_error(rng).bit_generator.state
        arrays: dict[str, np.ndarray] = {}
        for i, reps in enumerate(self._reps):
            arrays.update(reps.state_arrays(f"block{i}_"))
        if self.surface0 is not None:
            arrays["surface0"] = self.surface0.params
        target = Path(path)
        if target.suffix != ".npz":
            target = target.with_name(target.name + ".npz")
        return write_npz_atomic(
            target,
            format=np.array(FILE_FORMAT),
            version=np.array(FILE_VERSION),
            header=np.array(json.dumps(header)),
            **arrays,
        )

    @staticmethod
    def _read(path: str | os.PathLike[str]) -> tuple[dict, dict[str, np.ndarray]]:
        arrays = read_tagged_npz(path, FILE_FORMAT, FILE_VERSION, "strategy checkpoint")
        try:
            header = json.loads(str(arrays.pop("header")))
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{path} lacks or has a malformed checkpoint header: {exc}") from exc
        if not isinstance(header, dict):
            raise ValueError(f"{path} has a malformed checkpoint header")
        return header, arrays

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Strategy:
        """Restore a strategy written by :meth:`save` (any of DL, SL, RSL).

        Raises
        ------
        ValueError
            If the file is not a strategy checkpoint or is inconsistent.
        """
        header, arrays = cls._read(path)
        kinds = {"DL": DL, "SL": SL, "RSL": RSL}
        if header.get("strategy") not in kinds:
            raise ValueError(f"{path}: unknown strategy {header.get('strategy')!r}")
        target = kinds[header["strategy"]]
        if cls is not Strategy and cls is not target:
            raise ValueError(f"{path} holds a {header['strategy']} strategy, not a {cls.name}")
        try:
            pm = header["promp"]
            promp = ProMP(
                pm["n_basis"],
                pm["width"],
                3,
                ridge=pm["ridge"],
                min_variance=pm["min_variance"],
                obs_noise=pm["obs_noise"],
            )
            kind = header["surface_kind"]
            surface = None if kind is None else surface_from_params(kind, arrays["surface0"])
            m_step = check_m_step(header.get("m_step", DEFAULT_M_STEP))  # files before m_step existed: kl_split
            reps = [
                BatchREPS.from_state_arrays(
                    header["epsilon"], int(header["reuse"]), header["cov_share"], arrays, f"block{i}_", m_step
                )
                for i in range(2 if target is DL else 1)
            ]
            if any(r.n_runs != int(header["n_runs"]) for r in reps):
                raise ValueError("the REPS states do not hold n_runs runs")
            # Not target.__init__ (it fits from ProMPs and surface covariances): Strategy.__init__ sets every field.
            new = target.__new__(target)
            Strategy.__init__(
                new,
                promp,
                reps,
                surface,
                n_steps=int(header["n_steps"]),
                n_updates=int(header["n_updates"]),
                start=header.get("start"),  # files before start existed: None
            )
        except (KeyError, TypeError, AttributeError, IndexError) as exc:
            raise ValueError(f"{path} is an inconsistent strategy checkpoint: {type(exc).__name__}: {exc}") from exc
        return new

    @staticmethod
    def load_rng(path: str | os.PathLike[str]) -> np.random.Generator | None:
        """The generator saved with :meth:`save` (None if none was saved)."""
        header, _ = Strategy._read(path)
        state = header.get("rng_state")
        if state is None:
            return None
        try:
            # Only numpy's bit generators: a name read from a file never picks an arbitrary callable.
            if state["bit_generator"] not in ("PCG64", "PCG64DXSM", "Philox", "SFC64", "MT19937"):
                raise ValueError(f"unknown bit generator {state['bit_generator']!r}")
            bit_gen = getattr(np.random, state["bit_generator"])()
            bit_gen.state = state
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{path} holds a malformed generator state: {exc}") from exc
        return np.random.Generator(bit_gen)

    def __repr__(self) -> str:
        return (
            f"{self.name}(n_params={self.n_params}, epsilon={self.epsilon}, reuse={self.reuse}, "
            f"m_step={self.m_step!r}, "
            f"n_runs={self.n_runs}, updates={self.n_updates})"
        )


def update_batches(
    strategies: Sequence[Strategy], proposals: Sequence[Proposal], rewards: Sequence[object], *, kl: bool = True
) -> list[UpdateInfo]:
    """Update several strategies, each from the rewards of its proposal, at once.

    The same as ``[s.update_batch(p, r) for s, p, r in zip(...)]``, bit for
    bit, but the REPS blocks of all strategies go through one
    :func:`~symlearn_ros.reps.update_validated` call: blocks with the same
    settings and shapes (DL's two arms, DL and SL of any tasks with the same
    basis, ...) share each numpy call. Every argument is checked (as
    :meth:`Strategy.update_batch` does) before any strategy changes.

    Parameters
    ----------
    strategies : sequence of Strategy
        Distinct strategies.
    proposals : sequence of Proposal
        Each strategy's batched proposal since its last update.
    rewards : sequence of array_like, shapes (B_i, R_i)
    kl : bool
        Compute the ``"weighted_ml"`` M-step's ``KL(new || old)``
        (:func:`~symlearn_ros.reps.update_validated`); ``kl`` and
        ``kl_blocks`` are NaN for it if not.

    Returns
    -------
    list of UpdateInfo
        One per strategy, in order.
    """
    if not len(strategies) == len(proposals) == len(rewards):
        raise ValueError(
            f"one proposal and one reward array per strategy, got {len(strategies)}, {len(proposals)}, {len(rewards)}"
        )
    if len({id(s) for s in strategies}) != len(strategies):
        raise ValueError("strategies must be distinct")
    checked = [s._checked_update(p, r) for s, p, r in zip(strategies, proposals, rewards)]
    blocks, samples, block_rewards = [], [], []
    for strategy, (params, rew) in zip(strategies, checked):
        for reps, sl in zip(strategy._reps, strategy._slices()):
            blocks.append(reps)
            samples.append(params[:, :, sl])
            block_rewards.append(rew)
    results = update_validated(blocks, samples, block_rewards, kl=kl)
    infos, start = [], 0
    for strategy, (_, rew) in zip(strategies, checked):
        n = len(strategy._reps)
        infos.append(strategy._finish_update(results[start : start + n], rew))
        start += n
    return infos


def _promp_block(promp: ProMP, name: str) -> tuple[np.ndarray, np.ndarray, float]:
    """``(mean_w, cov_w, min_variance)`` of a fitted ProMP, the covariance checked positive definite."""
    if not isinstance(promp, ProMP) or promp.n_dims != 3:
        raise ValueError(f"{name} must be a 3-D ProMP")
    cov = covariance(promp.cov_w, f"{name}.cov_w", promp.n_weights)
    if np.linalg.eigvalsh(cov)[0] <= 0:
        raise ValueError(f"{name}.cov_w must be positive definite (fit it with min_variance > 0)")
    return promp.mean_w.copy(), 0.5 * (cov + cov.T), promp.min_variance


class DL(Strategy):
    """Double Learning: two ProMPs, two REPS with the same rewards.

    Parameters
    ----------
    promp_left, promp_right : ProMP
        Fitted ProMPs of the left (first) and right arm, same basis.
    epsilon : float
        KL bound per update [nats].
    reuse : int
        Rollouts of the previous update reused in the next one.
    cov_share : float
        Part of ``epsilon`` given to the covariance by the ``"kl_split"`` M-step.
    m_step : {"kl_split", "weighted_ml"}
        The REPS M-step (:mod:`symlearn_ros.reps`).
    n_steps : int
        Trajectory samples ``N_t`` of the proposals.
    n_runs : int
        Independent runs learned at once (batch axis ``B``).
    start : array_like, shape (2, 3), optional
        Start points of the left and right trajectories (:class:`Strategy`).
    """

    name = "DL"

    def __init__(
        self,
        promp_left: ProMP,
        promp_right: ProMP,
        *,
        epsilon: float = DEFAULT_EPSILON,
        reuse: int = DEFAULT_REUSE,
        cov_share: float = DEFAULT_COV_SHARE,
        m_step: str = DEFAULT_M_STEP,
        n_steps: int = 100,
        n_runs: int = 1,
        start: object | None = None,
    ) -> None:
        blocks = [_promp_block(promp_left, "promp_left"), _promp_block(promp_right, "promp_right")]
        if not promp_left.same_basis(promp_right):
            raise ValueError("promp_left and promp_right must have the same basis")
        reps = self._make_reps(blocks, epsilon=epsilon, reuse=reuse, cov_share=cov_share, m_step=m_step, n_runs=n_runs)
        super().__init__(promp_left, reps, None, n_steps=n_steps, start=start)

    def _decode(self, params: np.ndarray, n_steps: int) -> tuple[np.ndarray, np.ndarray, None]:
        n = self.promp.n_weights
        return self.promp.trajectory(params[..., :n], n_steps), self.promp.trajectory(params[..., n:], n_steps), None

    def surface(self, run: int = 0) -> None:
        """DL has no symmetry surface."""
        return None

    def policy_promps(self, run: int = 0) -> tuple[ProMP, ProMP]:
        left, right = self._reps
        return (
            self.promp.with_distribution(left.mean[run], left.cov[run]),
            self.promp.with_distribution(right.mean[run], right.cov[run]),
        )


class SL(Strategy):
    """Symmetric Learning: one ProMP, the right arm mirrors it through a fixed surface.

    Parameters
    ----------
    promp_left : ProMP
        Fitted ProMP of the left (first) arm.
    surface : Surface
        The symmetry ``rho_0`` (plane, sphere, cylinder or composed planes).
    epsilon, reuse, cov_share, m_step, n_steps, n_runs, start
        As :class:`DL`.
    """

    name = "SL"

    def __init__(
        self,
        promp_left: ProMP,
        surface: Surface,
        *,
        epsilon: float = DEFAULT_EPSILON,
        reuse: int = DEFAULT_REUSE,
        cov_share: float = DEFAULT_COV_SHARE,
        m_step: str = DEFAULT_M_STEP,
        n_steps: int = 100,
        n_runs: int = 1,
        start: object | None = None,
    ) -> None:
        if not isinstance(surface, Surface):
            raise ValueError(f"surface must be a Surface, got {type(surface).__name__}")
        reps = self._make_reps(
            [_promp_block(promp_left, "promp_left")],
            epsilon=epsilon,
            reuse=reuse,
            cov_share=cov_share,
            m_step=m_step,
            n_runs=n_runs,
        )
        super().__init__(promp_left, reps, surface, n_steps=n_steps, start=start)

    def surface(self, run: int = 0) -> Surface:
        """The fixed symmetry surface (the same for every run)."""
        assert self.surface0 is not None
        return self.surface0

    def _decode(self, params: np.ndarray, n_steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        left = self.promp.trajectory(params, n_steps)
        rho = self.surface()
        surfaces = np.broadcast_to(rho.params, params.shape[:-1] + (rho.params.size,))
        return left, rho.reflect(left), surfaces

    def policy_promps(self, run: int = 0) -> tuple[ProMP, ProMP]:
        reps = self._reps[0]
        left = self.promp.with_distribution(reps.mean[run], reps.cov[run])
        return left, symmetrize_promp(left, self.surface())


class RSL(Strategy):
    """Robust Symmetric Learning: REPS over ``[w_1, rho]``, one surface per rollout.

    Parameters
    ----------
    promp_left : ProMP
        Fitted ProMP of the left (first) arm.
    surface : Surface
        Initial mean surface ``rho_0``.
    surface_cov : array_like, shape (P, P)
        Initial covariance ``Sigma_rho`` of the surface parameters
        (``surface_min_variance`` is added to its diagonal).
    surface_min_variance : float
        Variance floor of the surface parameters (default
        :data:`SURFACE_MIN_VARIANCE`, chosen on Table I), also the floor of
        the ``"weighted_ml"`` M-step for them. A task whose second arm must
        start where it holds something (the towel's corner) wants a small
        one: every sampled surface moves the mirrored start.
    epsilon, reuse, cov_share, m_step, n_steps, n_runs, start
        As :class:`DL`.
    """

    name = "RSL"

    def __init__(
        self,
        promp_left: ProMP,
        surface: Surface,
        surface_cov: object,
        *,
        surface_min_variance: float = SURFACE_MIN_VARIANCE,
        epsilon: float = DEFAULT_EPSILON,
        reuse: int = DEFAULT_REUSE,
        cov_share: float = DEFAULT_COV_SHARE,
        m_step: str = DEFAULT_M_STEP,
        n_steps: int = 100,
        n_runs: int = 1,
        start: object | None = None,
    ) -> None:
        if not isinstance(surface, Surface):
            raise ValueError(f"surface must be a Surface, got {type(surface).__name__}")
        mean_w, cov_w, w_floor = _promp_block(promp_left, "promp_left")
        rho = surface.params
        floor = positive_float(surface_min_variance, "surface_min_variance", allow_zero=True)
        s_rho = covariance(surface_cov, "surface_cov", rho.size) + floor * np.eye(rho.size)
        n, p = mean_w.size, rho.size
        cov = np.zeros((n + p, n + p))
        cov[:n, :n] = cov_w
        cov[n:, n:] = 0.5 * (s_rho + s_rho.T)
        floors = np.concatenate([np.full(n, w_floor), np.full(p, floor)])
        reps = self._make_reps(
            [(np.concatenate([mean_w, rho]), cov, floors)],
            epsilon=epsilon,
            reuse=reuse,
            cov_share=cov_share,
            m_step=m_step,
            n_runs=n_runs,
        )
        super().__init__(promp_left, reps, surface, n_steps=n_steps, start=start)

    @property
    def _surface_class(self) -> type[Surface]:
        assert self.surface0 is not None
        return SURFACE_KINDS[self.surface0.kind]

    def _decode(self, params: np.ndarray, n_steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = self.promp.n_weights
        left = self.promp.trajectory(params[..., :n], n_steps)
        rho = params[..., n:]
        right = self._surface_class.reflect_batch(rho.reshape(-1, rho.shape[-1]), left.reshape(-1, n_steps, 3))
        return left, right.reshape(left.shape), rho

    def surface(self, run: int = 0) -> Surface:
        """The mean surface of a run's current distribution."""
        return self._surface_class.from_params(self._reps[0].mean[run, self.promp.n_weights :])

    def surface_cov(self, run: int = 0) -> np.ndarray:
        """Current covariance of a run's surface parameters, shape (P, P)."""
        n = self.promp.n_weights
        return self._reps[0].cov[run, n:, n:]

    def policy_promps(self, run: int = 0) -> tuple[ProMP, ProMP]:
        reps, n = self._reps[0], self.promp.n_weights
        left = self.promp.with_distribution(reps.mean[run, :n], reps.cov[run, :n, :n])
        return left, symmetrize_promp(left, self.surface(run))


def pin_start(promp: ProMP, paths: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Move trajectories so that they start at ``start``: ProMP conditioning on the first point.

    The smallest change of the weights (in the Euclidean norm, each axis on
    its own) that puts a trajectory's first point at ``start`` is
    ``Δw = φ₀ (x₀ − φ₀ᵀ w) / ‖φ₀‖²``; on the trajectory it is the start
    error times ``g(t) = φ(t)ᵀ φ₀ / ‖φ₀‖²``, which is 1 at the start and
    fades with the overlap of the basis functions (for the towel's 15
    functions of width 0.0167: 0.49 at 20 %, 0.02 at 50 % of the motion).
    A task uses it where its rollouts begin by grasping an object at a known
    place: the exploration then changes the motion, not the grasp.

    Parameters
    ----------
    promp : ProMP
        The basis of the trajectories.
    paths : numpy.ndarray, shape (..., N_t, 3)
        Trajectories [m], uniform in phase.
    start : numpy.ndarray, shape (3,)
        The start point [m].

    Returns
    -------
    numpy.ndarray, shape (..., N_t, 3)
        The moved trajectories; their first point is ``start``.
    """
    phi = promp.basis(promp.phases(paths.shape[-2]))
    blend = phi @ phi[0] / (phi[0] @ phi[0])
    return paths + blend[:, None] * (start - paths[..., :1, :])


def demonstrated_start(left: object, right: object) -> np.ndarray:
    """Mean first point of the left and right demonstrations (K, N_t, 3) [m], shape (2, 3): where they grasp."""
    arms = [finite_array(d, name, ndim=3) for d, name in ((left, "left"), (right, "right"))]
    return np.stack([d[:, 0, :].mean(axis=0) for d in arms])


def make_strategy(
    name: str,
    promp_left: ProMP,
    promp_right: ProMP | None = None,
    surface: Surface | None = None,
    surface_cov: object | None = None,
    **settings: object,
) -> Strategy:
    """Build ``"DL"``, ``"SL"`` or ``"RSL"`` from what each one needs.

    DL needs ``promp_right``; SL ``surface``; RSL ``surface`` and
    ``surface_cov``. ``settings`` are ``epsilon``, ``reuse``, ``cov_share``,
    ``m_step``, ``n_steps``, ``n_runs``, ``start`` and, used by RSL only,
    ``surface_min_variance``.
    """
    rsl_only = (
        {"surface_min_variance": settings.pop("surface_min_variance")} if "surface_min_variance" in settings else {}
    )
    if name == "DL":
        if promp_right is None:
            raise ValueError("DL needs promp_right")
        return DL(promp_left, promp_right, **settings)  # type: ignore[arg-type]
    if name == "SL":
        if surface is None:
            raise ValueError("SL needs a surface")
        return SL(promp_left, surface, **settings)  # type: ignore[arg-type]
    if name == "RSL":
        if surface is None or surface_cov is None:
            raise ValueError("RSL needs a surface and surface_cov")
        return RSL(promp_left, surface, surface_cov, **rsl_only, **settings)  # type: ignore[arg-type]
    raise ValueError(f"name must be one of {STRATEGIES}, got {name!r}")

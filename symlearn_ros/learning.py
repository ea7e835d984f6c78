"""Learning strategies for bimanual tasks (Section IV-B): DL, SL and RSL.

All three search the policy with episodic REPS (:mod:`symlearn_ros.reps`)
and share one interface, :class:`Strategy`:

``propose(n_rollouts, rng)``
    sample rollouts: the two end-effector trajectories and the sampled
    parameters (:class:`Proposal`);
``update(proposal, rewards)``
    one REPS update from their rewards (:class:`UpdateInfo`: achieved KL,
    temperature, ...);
``mean_trajectories(n_steps)``
    the trajectories of the mean policy (no exploration);
``save(path)`` / ``Strategy.load(path)``
    exact checkpoints (npz, no pickle), optionally with the caller's
    ``numpy.random.Generator`` state so that a restored run continues
    bit-for-bit.

Strategies
----------
:class:`DL` (Double Learning)
    Two independent ProMPs, one per arm, and two REPS (same rewards); the
    parameter vector is ``[w_1, w_2]`` (``2 D M``).
:class:`SL` (Symmetric Learning)
    One ProMP for the left (first) arm; the right arm executes the mirror
    image of the left trajectory through a fixed surface ``rho_0``
    (``D M`` parameters: half of DL's).
:class:`RSL` (Robust Symmetric Learning)
    REPS over ``[w_1, rho] ~ N([mu_1, rho_0], [[Sigma_1, 0], [0, Sigma_rho]])``
    (off-diagonal blocks start at zero and are learned); every rollout
    mirrors its left trajectory through its own sampled surface.

Surfaces may be planes, spheres, cylinders or compositions of planes
(:class:`~symlearn_ros.surfaces.ComposedSymmetry`, for anti-symmetric tasks).
The right trajectory of SL/RSL is the point-wise mirror image of the left
one (what the second arm executes); :meth:`Strategy.policy_promps` gives the
ProMP of the second arm by :func:`~symlearn_ros.symmetrize.symmetrize_promp`.

Every strategy runs ``n_runs`` independent learning runs at once (a leading
batch axis, used by the experiments to vectorize over seeds); the single-run
methods are thin wrappers of the ``*_batch`` ones for ``n_runs == 1``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from symlearn_ros.promp import ProMP
from symlearn_ros.reps import DEFAULT_COV_SHARE, BatchREPS, check_cov_share, check_epsilon
from symlearn_ros.surfaces import SURFACE_KINDS, Surface, surface_from_params
from symlearn_ros.symmetrize import symmetrize_promp
from symlearn_ros.storage import write_npz_atomic
from symlearn_ros.validation import covariance, finite_array, positive_float, positive_int, rng_or_error

#: Strategy names.
STRATEGIES = ("DL", "SL", "RSL")
#: Default KL bound per update [nats] and number of reused rollouts, chosen on
#: the Table I study (``benchmarks/bench_table1.py --mstep``, see :mod:`symlearn_ros.reps`).
DEFAULT_EPSILON = 1.0
DEFAULT_REUSE = 10
#: Format tag and version of :meth:`Strategy.save` files.
FILE_FORMAT = "symlearn_ros.Strategy"
FILE_VERSION = 1
#: Variance added to the diagonal of RSL's initial surface-parameter covariance
#: (1 cm for offsets, radii and points, 0.01 ≈ 0.6° for unit normals and axes).
#: The ML covariance of K per-demonstration estimates has rank <= K - 1: with
#: 5 demonstrations it is singular for cylinders (7 parameters) and composed
#: planes (8), and RSL could then never move the surface outside the span of
#: the per-demo estimates. Measured on the "unknown" scenarios (10 seeds):
#: with 1e-8 RSL's surface error after 100 updates was 3.6 cm (valve), with
#: 1e-4 1.3 cm (valve) and 0.2 cm (cylinder, sphere); 4e-4 was not better.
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
    mean_step: float | np.ndarray
    cov_step: float | np.ndarray
    n_eff: float | np.ndarray
    mean_reward: float | np.ndarray

    def run(self, b: int) -> "UpdateInfo":
        """Diagnostics of run ``b`` with float fields."""
        return UpdateInfo(
            self.update,
            float(self.kl[b]),
            self.kl_blocks[b],
            float(self.eta[b]),
            float(self.mean_step[b]),
            float(self.cov_step[b]),
            float(self.n_eff[b]),
            float(self.mean_reward[b]),
        )


class Strategy:
    """Common base of :class:`DL`, :class:`SL` and :class:`RSL`.

    Parameters
    ----------
    promp : ProMP
        The basis of both arms' trajectories (its distribution is not used).
    blocks : sequence of (mean (d,), cov (d, d))
        Initial search distribution of every REPS instance.
    surface : Surface or None
        The (initial mean) symmetry surface (SL, RSL).
    epsilon : float
        KL bound per update [nats].
    reuse : int
        Rollouts of the previous update reused in the next one.
    cov_share : float
        Part of ``epsilon`` given to the covariance update (see :mod:`symlearn_ros.reps`).
    n_steps : int
        Trajectory samples ``N_t`` of the proposals.
    n_runs : int
        Independent runs learned at once (batch axis ``B``).
    """

    name: ClassVar[str] = ""

    def __init__(
        self,
        promp: ProMP,
        blocks: Sequence[tuple[np.ndarray, np.ndarray]],
        surface: Surface | None,
        *,
        epsilon: float,
        reuse: int,
        cov_share: float,
        n_steps: int,
        n_runs: int,
    ) -> None:
        if not isinstance(promp, ProMP) or promp.n_dims != 3:
            raise ValueError("promp must be a 3-D ProMP")
        self.promp = promp.with_distribution(np.zeros(promp.n_weights), np.eye(promp.n_weights))
        self.surface0 = surface
        self.epsilon = check_epsilon(epsilon)
        self.reuse = positive_int(reuse, "reuse", minimum=0)
        self.cov_share = check_cov_share(cov_share)
        self.n_steps = positive_int(n_steps, "n_steps", minimum=2)
        self.n_runs = positive_int(n_runs, "n_runs")
        self._reps = [
            BatchREPS(
                self.epsilon,
                np.repeat(mean[None], self.n_runs, axis=0),
                np.repeat(cov[None], self.n_runs, axis=0),
                reuse=self.reuse,
                cov_share=self.cov_share,
            )
            for mean, cov in blocks
        ]
        self.n_updates = 0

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

    def _decode(self, params: np.ndarray, n_steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Trajectories (..., n_steps, 3) ×2 and surface parameters (..., S) of parameters (..., n_params)."""
        raise NotImplementedError

    def trajectories(self, params: object, n_steps: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Left and right trajectories (..., n_steps, 3) of parameter vectors (..., n_params)."""
        p = finite_array(params, "params", ndim=tuple(range(1, 6)))
        if p.shape[-1] != self.n_params:
            raise ValueError(f"params must have {self.n_params} entries in the last axis, got shape {p.shape}")
        left, right, _ = self._decode(p, self.n_steps if n_steps is None else positive_int(n_steps, "n_steps", minimum=2))
        return left, right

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
        parts = []
        for reps, sl in zip(self._reps, self._slices()):
            chol = reps.cholesky()
            parts.append(reps.mean[:, None, :] + np.matmul(z[:, :, sl], chol.transpose(0, 2, 1)))
        params = np.concatenate(parts, axis=2)
        left, right, surfaces = self._decode(params, self.n_steps)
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
        if not isinstance(proposal, Proposal):
            raise ValueError(f"proposal must be a Proposal, got {type(proposal).__name__}")
        if proposal.update != self.n_updates:
            raise ValueError(f"proposal was made at update {proposal.update}, the strategy is at update {self.n_updates}")
        params = proposal.params
        if params.ndim != 3 or params.shape[0] != self.n_runs or params.shape[2] != self.n_params:
            raise ValueError(f"proposal params must have shape ({self.n_runs}, R, {self.n_params}), got {params.shape}")
        try:
            rew = np.asarray(rewards, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"rewards must be numeric, got {type(rewards).__name__}") from exc
        if rew.shape != params.shape[:2]:
            raise ValueError(f"rewards must have shape {params.shape[:2]} (one per rollout), got {rew.shape}")
        if not np.all(np.isfinite(rew)):
            raise ValueError("rewards contain NaN or inf; every rollout needs a finite reward")
        results = [reps.update(params[:, :, sl], rew) for reps, sl in zip(self._reps, self._slices())]
        self.n_updates += 1
        kl_blocks = np.stack([res.kl for res in results], axis=1)
        return UpdateInfo(
            update=self.n_updates,
            kl=kl_blocks.max(axis=1),
            kl_blocks=kl_blocks,
            eta=results[0].eta,
            mean_step=np.min(np.stack([res.mean_step for res in results], axis=1), axis=1),
            cov_step=np.min(np.stack([res.cov_step for res in results], axis=1), axis=1),
            n_eff=results[0].n_eff,
            mean_reward=rew.mean(axis=1),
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
        rew = np.asarray(rewards, dtype=float)
        if rew.shape != proposal.params.shape[:1]:
            raise ValueError(f"rewards must have shape ({proposal.params.shape[0]},) (one per rollout), got {rew.shape}")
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

    def policy_promps(self, run: int = 0) -> tuple[ProMP, ProMP]:
        """The ProMPs of both arms of a run's current policy.

        Returns
        -------
        (ProMP, ProMP)
            Left arm (marginal of ``w_1``) and right arm (DL: its own ProMP;
            SL/RSL: the symmetrization of the left one through the mean surface).
        """
        raise NotImplementedError

    # ---------------------------------------------------------- checkpoint
    def _header(self) -> dict:
        return {
            "strategy": self.name,
            "epsilon": self.epsilon,
            "reuse": self.reuse,
            "cov_share": self.cov_share,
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
        return write_npz_atomic(target, format=np.array(FILE_FORMAT), version=np.array(FILE_VERSION), header=np.array(json.dumps(header)), **arrays)

    @staticmethod
    def _read(path: str | os.PathLike[str]) -> tuple[dict, dict[str, np.ndarray]]:
        from symlearn_ros.storage import read_npz

        try:
            data = read_npz(path)  # missing, truncated or not an archive: ValueError (never pickle)
        except ValueError as exc:
            raise ValueError(f"cannot read strategy checkpoint {path}: {exc}") from exc
        if "format" not in data or str(data["format"]) != FILE_FORMAT:
            raise ValueError(f"{path} is not a {FILE_FORMAT} file")
        try:
            if int(data["version"]) != FILE_VERSION:
                raise ValueError(f"{path} has version {int(data['version'])}; this library reads version {FILE_VERSION}")
            header = json.loads(str(data["header"]))
        except (KeyError, TypeError) as exc:
            raise ValueError(f"{path} lacks or has a malformed checkpoint field: {exc}") from exc
        if not isinstance(header, dict):
            raise ValueError(f"{path} has a malformed checkpoint header")
        arrays = {k: v for k, v in data.items() if k not in ("format", "version", "header")}
        return header, arrays

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> "Strategy":
        """Restore a strategy written by :meth:`save` (any of DL, SL, RSL).

        Raises
        ------
        ValueError
            If the file is not a strategy checkpoint or is inconsistent.
        """
        header, arrays = cls._read(path)
        try:
            return cls._from_checkpoint(path, header, arrays)
        except (KeyError, TypeError, AttributeError, IndexError) as exc:
            raise ValueError(f"{path} is an inconsistent strategy checkpoint: {type(exc).__name__}: {exc}") from exc

    @classmethod
    def _from_checkpoint(cls, path: str | os.PathLike[str], header: dict, arrays: dict[str, np.ndarray]) -> "Strategy":
        kinds = {"DL": DL, "SL": SL, "RSL": RSL}
        if header.get("strategy") not in kinds:
            raise ValueError(f"{path}: unknown strategy {header.get('strategy')!r}")
        target = kinds[header["strategy"]]
        if cls is not Strategy and cls is not target:
            raise ValueError(f"{path} holds a {header['strategy']} strategy, not a {cls.name}")
        new = target.__new__(target)
        pm = header["promp"]
        new.promp = ProMP(pm["n_basis"], pm["width"], 3, ridge=pm["ridge"], min_variance=pm["min_variance"], obs_noise=pm["obs_noise"])
        new.promp = new.promp.with_distribution(np.zeros(new.promp.n_weights), np.eye(new.promp.n_weights))
        kind = header["surface_kind"]
        new.surface0 = None if kind is None else surface_from_params(kind, arrays["surface0"])
        new.epsilon = check_epsilon(header["epsilon"])
        new.reuse = int(header["reuse"])
        new.cov_share = check_cov_share(header["cov_share"])
        new.n_steps = int(header["n_steps"])
        new.n_runs = int(header["n_runs"])
        new.n_updates = int(header["n_updates"])
        n_blocks = 2 if target is DL else 1
        new._reps = [BatchREPS.from_state_arrays(new.epsilon, new.reuse, new.cov_share, arrays, f"block{i}_") for i in range(n_blocks)]
        new._restore_extra()
        return new

    def _restore_extra(self) -> None:
        """Recompute derived attributes after :meth:`load`."""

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
        return f"{self.name}(n_params={self.n_params}, epsilon={self.epsilon}, reuse={self.reuse}, n_runs={self.n_runs}, updates={self.n_updates})"


def _promp_block(promp: ProMP, name: str) -> tuple[np.ndarray, np.ndarray]:
    if not isinstance(promp, ProMP) or promp.n_dims != 3:
        raise ValueError(f"{name} must be a 3-D ProMP")
    cov = covariance(promp.cov_w, f"{name}.cov_w", promp.n_weights)
    if np.linalg.eigvalsh(cov)[0] <= 0:
        raise ValueError(f"{name}.cov_w must be positive definite (fit it with min_variance > 0)")
    return promp.mean_w.copy(), 0.5 * (cov + cov.T)


class DL(Strategy):
    """Double Learning: two ProMPs, two REPS with the same rewards.

    Parameters
    ----------
    promp_left, promp_right : ProMP
        Fitted ProMPs of the left (first) and right arm, same basis.
    epsilon, reuse, cov_share, n_steps, n_runs
        As :class:`Strategy`.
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
        n_steps: int = 100,
        n_runs: int = 1,
    ) -> None:
        blocks = [_promp_block(promp_left, "promp_left"), _promp_block(promp_right, "promp_right")]
        if not promp_left.same_basis(promp_right):
            raise ValueError("promp_left and promp_right must have the same basis")
        super().__init__(promp_left, blocks, None, epsilon=epsilon, reuse=reuse, cov_share=cov_share, n_steps=n_steps, n_runs=n_runs)

    def _decode(self, params: np.ndarray, n_steps: int) -> tuple[np.ndarray, np.ndarray, None]:
        n = self.promp.n_weights
        return self.promp.trajectory(params[..., :n], n_steps), self.promp.trajectory(params[..., n:], n_steps), None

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
    epsilon, reuse, cov_share, n_steps, n_runs
        As :class:`Strategy`.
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
        n_steps: int = 100,
        n_runs: int = 1,
    ) -> None:
        if not isinstance(surface, Surface):
            raise ValueError(f"surface must be a Surface, got {type(surface).__name__}")
        blocks = [_promp_block(promp_left, "promp_left")]
        super().__init__(promp_left, blocks, surface, epsilon=epsilon, reuse=reuse, cov_share=cov_share, n_steps=n_steps, n_runs=n_runs)

    @property
    def surface(self) -> Surface:
        """The fixed symmetry surface."""
        assert self.surface0 is not None
        return self.surface0

    def _decode(self, params: np.ndarray, n_steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        left = self.promp.trajectory(params, n_steps)
        surfaces = np.broadcast_to(self.surface.params, params.shape[:-1] + (self.surface.params.size,))
        return left, self.surface.reflect(left), surfaces

    def policy_promps(self, run: int = 0) -> tuple[ProMP, ProMP]:
        reps = self._reps[0]
        left = self.promp.with_distribution(reps.mean[run], reps.cov[run])
        return left, symmetrize_promp(left, self.surface)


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
        :data:`SURFACE_MIN_VARIANCE`, chosen on Table I). A task whose second
        arm must start where it holds something (the towel's corner) wants a
        small one: every sampled surface moves the mirrored start.
    epsilon, reuse, cov_share, n_steps, n_runs
        As :class:`Strategy`.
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
        n_steps: int = 100,
        n_runs: int = 1,
    ) -> None:
        if not isinstance(surface, Surface):
            raise ValueError(f"surface must be a Surface, got {type(surface).__name__}")
        mean_w, cov_w = _promp_block(promp_left, "promp_left")
        rho = surface.params
        floor = positive_float(surface_min_variance, "surface_min_variance", allow_zero=True)
        s_rho = covariance(surface_cov, "surface_cov", rho.size) + floor * np.eye(rho.size)
        n, p = mean_w.size, rho.size
        cov = np.zeros((n + p, n + p))
        cov[:n, :n] = cov_w
        cov[n:, n:] = 0.5 * (s_rho + s_rho.T)
        super().__init__(
            promp_left,
            [(np.concatenate([mean_w, rho]), cov)],
            surface,
            epsilon=epsilon,
            reuse=reuse,
            cov_share=cov_share,
            n_steps=n_steps,
            n_runs=n_runs,
        )
        self._restore_extra()

    def _restore_extra(self) -> None:
        assert self.surface0 is not None
        self._surface_class = SURFACE_KINDS[self.surface0.kind]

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
    ``n_steps``, ``n_runs`` and, used by RSL only, ``surface_min_variance``.
    """
    rsl_only = {"surface_min_variance": settings.pop("surface_min_variance")} if "surface_min_variance" in settings else {}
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

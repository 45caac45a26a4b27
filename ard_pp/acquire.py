"""Proposing the next environment (docs/model.md, "Acquisition"): maximal information and the paper's baselines.

Maximal information plans N_p posterior particles on N_cand candidate environments in one batched
call. For candidate M and a hypothesised truth w_j (a particle), the next proxy is taken to be w_j
itself; the belief after it is q_j(i) ∝ π(i) P(w_j | w_i, {M}), with Z from the particles' own
plans on M. The score is H[π] − mean_j H[q_j], with the Monte-Carlo standard error of that mean
over the hypotheses j. Two entropy estimators: the original's sum over features of histogram
entropies of log w, and the discrete entropy of the particle weights.

Baselines: random (uniform over the candidate set), difficult (uniform among the most difficult
environments of the candidate set, by the world's difficulty score; refused on a world without
one) and violations (most violations by the posterior mean's plan). Everything here works on any
world.

The names of ard-pp <= 0.1 (`AcquisitionSettings`; `propose(..., pool=..., settings=...)`) still
work for one release, with a DeprecationWarning.

Scoring is logged to the `ard_pp.acquire` logger at INFO (what is planned, then the time and the
best score); the plans run on the `executor` given (a fresh `LocalExecutor()` when omitted).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ard_pp.deprecation import renamed_attribute, renamed_keywords
from ard_pp.env.base import World, difficulty_of
from ard_pp.executors import Executor
from ard_pp.infer.posterior import Posterior
from ard_pp.model import ModelConfig
from ard_pp.names import ACQUISITIONS  # noqa: E402
from ard_pp.plan import plan_product, plan_trajectories

ENTROPIES = ("histogram", "weights")
log = logging.getLogger(__name__)


@dataclass(frozen=True)
class AcquisitionConfig:
    """Attributes:
    num_candidates: N_cand environments drawn uniformly from the candidate set (paper 64).
    num_particles: N_p posterior particles planned on every candidate (paper 500).
    entropy: "histogram" (the original's estimator) or "weights" (discrete entropy of q).
    num_bins: histogram bins over the prior box, per feature.
    num_difficult: the size of the 'most difficult' set the difficult baseline draws from.
    """

    num_candidates: int = 64
    num_particles: int = 500
    entropy: str = "histogram"
    num_bins: int = 200
    num_difficult: int = 1000

    def __post_init__(self) -> None:
        if self.entropy not in ENTROPIES:
            raise ValueError(f"entropy must be one of {ENTROPIES}, got {self.entropy!r}")
        for name in ("num_candidates", "num_particles", "num_bins", "num_difficult"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")


class Proposal(NamedTuple):
    """Proposed environments, best first.

    Attributes:
      acquisition: the acquisition's name.
      tasks: the top-k environments (k, task_dim).
      scores: their scores (k,) (random: 0; difficult: the difficulty metric).
      standard_errors: Monte-Carlo standard errors of the scores (k,) (0 where exact).
      candidate_tasks: every candidate scored (N_cand, task_dim).
      candidate_scores: their scores (N_cand,).
      candidate_standard_errors: (N_cand,).
    """

    acquisition: str
    tasks: NDArray[Any]
    scores: NDArray[Any]
    standard_errors: NDArray[Any]
    candidate_tasks: NDArray[Any]
    candidate_scores: NDArray[Any]
    candidate_standard_errors: NDArray[Any]


def _entropy(probabilities: jax.Array, bins: jax.Array, kind: str, num_bins: int) -> jax.Array:
    """Entropy of each column of `probabilities` (N_i, N_j) over the particles i.

    "weights": −Σ_i q log q. "histogram": Σ_f of the entropy of the q-weighted histogram of θ_f,
    with particle i in bin bins[f, i].
    """
    if kind == "weights":
        return -jnp.sum(jax.scipy.special.xlogy(probabilities, probabilities), axis=0)
    total = jnp.zeros(probabilities.shape[1], probabilities.dtype)
    for f in range(bins.shape[0]):
        histogram = jax.ops.segment_sum(probabilities, bins[f], num_segments=num_bins)  # (num_bins, N_j)
        total = total - jnp.sum(jax.scipy.special.xlogy(histogram, histogram), axis=0)
    return total


@partial(jax.jit, static_argnames=("kind", "num_bins"))
def information_gain(
    log_weights: jax.Array,
    log_pi: jax.Array,
    features: jax.Array,
    beta: float,
    bins: jax.Array,
    kind: str = "histogram",
    num_bins: int = 200,
) -> tuple[jax.Array, jax.Array]:
    """Expected information gain of each candidate, and its Monte-Carlo standard error.

    Args:
      log_weights: particles θ_i (N, F).
      log_pi: their normalised log weights π (N,).
      features: feature sums of particle i's plan on candidate c (C, N, F).
      beta: the designer's rationality.
      bins: histogram bin of particle i for feature f (F, N), for kind="histogram".
      kind: "histogram" or "weights".
      num_bins: number of histogram bins.

    Returns:
      (scores (C,), standard errors (C,)).
    """
    weights = jnp.exp(log_weights)
    num = log_weights.shape[0]
    pi = jnp.exp(log_pi)
    prior_entropy = _entropy(pi[:, None], bins, kind, num_bins)[0]

    def per_candidate(phi: jax.Array) -> tuple[jax.Array, jax.Array]:
        rewards = beta * weights @ phi.T  # [i, k] = β w_i · Φ_k
        log_z = jax.nn.logsumexp(rewards, axis=1) - jnp.log(num)  # Z(w_i) from the particles' own plans
        log_q = log_pi[:, None] + rewards - log_z[:, None]  # hypothesis j in column j
        q = jnp.exp(log_q - jax.nn.logsumexp(log_q, axis=0, keepdims=True))
        gains = prior_entropy - _entropy(q, bins, kind, num_bins)  # (N_j,)
        mean = pi @ gains
        variance = pi @ (gains - mean) ** 2
        return mean, jnp.sqrt(variance / num)

    scores_and_errors: tuple[jax.Array, jax.Array] = jax.lax.map(per_candidate, features)
    return scores_and_errors


def histogram_bins(log_weights: ArrayLike, model: ModelConfig, num_bins: int) -> NDArray[np.int32]:
    """Bin index (F, N) of each particle's θ_f on `num_bins` equal bins over the prior box."""
    unit = (np.asarray(log_weights) - model.prior_low) / (model.prior_high - model.prior_low)
    return np.clip(np.floor(unit * num_bins), 0, num_bins - 1).astype(np.int32).T


def check_request(acquisition: str, num_candidates: int, top_k: int, candidate_set_size: int) -> None:
    """ValueError naming the problem with an acquisition request."""
    if acquisition not in ACQUISITIONS:
        raise ValueError(f"unknown acquisition {acquisition!r}; known: {list(ACQUISITIONS)}")
    if not 1 <= num_candidates <= candidate_set_size:
        raise ValueError(
            f"num_candidates must be in [1, {candidate_set_size}] (the candidate set), got {num_candidates}"
        )
    if not 1 <= top_k <= num_candidates:
        raise ValueError(f"top_k must be in [1, num_candidates={num_candidates}], got {top_k}")


def _top(
    acquisition: str, candidates: NDArray[Any], scores: NDArray[Any], errors: NDArray[Any], top_k: int
) -> Proposal:
    order = np.argsort(-scores, kind="stable")[:top_k]
    return Proposal(acquisition, candidates[order], scores[order], errors[order], candidates, scores, errors)


@renamed_keywords(pool="candidate_set", settings="config")
def propose(
    rng_key: jax.Array,
    acquisition: str,
    posterior: Posterior | None,
    world: World,
    planner: Any,
    model: ModelConfig,
    candidate_set: NDArray[Any],
    config: AcquisitionConfig | None = None,
    top_k: int = 1,
    progress: Callable[[int, int], None] | None = None,
    executor: Executor | None = None,
) -> Proposal:
    """Score candidates drawn from `candidate_set` (N, task_dim) and return the top-k.

    `progress(done, total)` follows the planning; `executor` runs it (`ard_pp.executors`).

    Raises:
      ValueError: unknown acquisition, N_cand or top_k out of range, no posterior yet (every
        acquisition but random and difficult needs one), or `difficult` on a world without a
        difficulty score.
    """
    config = config or AcquisitionConfig()
    check_request(acquisition, config.num_candidates, top_k, len(candidate_set))
    key_candidates, key_particles = jax.random.split(rng_key)

    if acquisition == "difficult":
        difficulty = difficulty_of(world, candidate_set)
        hardest = np.argsort(-difficulty, kind="stable")[: config.num_difficult]
        chosen = np.asarray(
            jax.random.choice(key_candidates, hardest, (min(config.num_candidates, len(hardest)),), replace=False)
        )
        candidates = candidate_set[chosen]
        return _top(acquisition, candidates, difficulty[chosen], np.zeros(len(candidates)), top_k)

    index = np.asarray(
        jax.random.choice(key_candidates, len(candidate_set), (config.num_candidates,), replace=False)
    )
    candidates = np.asarray(candidate_set[index], dtype=np.float32)
    if acquisition == "random":
        zeros = np.zeros(len(candidates))
        return Proposal(acquisition, candidates[:top_k], zeros[:top_k], zeros[:top_k], candidates, zeros, zeros)

    if posterior is None:
        raise ValueError(f"acquisition {acquisition!r} needs a posterior: give at least one observation first")
    if posterior.features != tuple(world.features):
        raise ValueError(f"posterior features {posterior.features} differ from the world's {world.features}")

    started = time.perf_counter()
    if acquisition == "violations":
        log.info("scoring %d candidate environments by the violations of the posterior mean's plan", len(candidates))
        mean_weights = np.exp(posterior.mean())
        plans = plan_trajectories(
            np.tile(mean_weights, (len(candidates), 1)), candidates, planner, world, progress, executor
        )
        counts = np.sum([plans.violations[name] for name in world.violation_names], axis=0).astype(float)
        proposal = _top(acquisition, candidates, counts, np.zeros(len(candidates)), top_k)
        _log_scored(proposal, started)
        return proposal

    particles = posterior.resample(key_particles, config.num_particles)  # equal weights
    num = len(particles)
    # Resampling repeats particles: plan each distinct one once per candidate, then scatter back.
    distinct, inverse = np.unique(particles, axis=0, return_inverse=True)
    log.info(
        "scoring %d candidate environments by %s with %d posterior particles (%d distinct): %d plans",
        len(candidates),
        acquisition,
        num,
        len(distinct),
        len(distinct) * len(candidates),
    )
    plans = plan_product(np.exp(distinct), candidates, planner, world, progress, executor)  # rows c * P + p
    features = plans.features.reshape(len(candidates), len(distinct), -1)[:, inverse.reshape(-1)]
    scores, errors = information_gain(
        jnp.asarray(particles),
        jnp.full(num, -np.log(num)),
        jnp.asarray(features),
        model.beta,
        jnp.asarray(histogram_bins(particles, model, config.num_bins)),
        kind=config.entropy,
        num_bins=config.num_bins,
    )
    proposal = _top(acquisition, candidates, np.asarray(scores, np.float64), np.asarray(errors, np.float64), top_k)
    _log_scored(proposal, started)
    return proposal


def _log_scored(proposal: Proposal, started: float) -> None:
    log.info(
        "scored %d candidates by %s in %.1f s: best %.3g ± %.2g",
        len(proposal.candidate_tasks),
        proposal.acquisition,
        time.perf_counter() - started,
        proposal.scores[0],
        proposal.standard_errors[0],
    )


# Names of ard-pp <= 0.1, resolved for one release with a DeprecationWarning.
_RENAMED = {"AcquisitionSettings": "AcquisitionConfig"}


def __getattr__(name: str) -> object:
    return renamed_attribute(__name__, _RENAMED, name, globals())

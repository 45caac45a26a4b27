"""Sequential importance resampling, the paper's stated method (docs/model.md, "Inference").

Particles start at the prior; each new observation reweights them by its likelihood, then they
are resampled (BlackJAX systematic resampling) and optionally rejuvenated with MCMC moves on the
full posterior so far (any move kernel of `ard_pp.infer.moves`; by default independent MH from
per-feature histograms of the particles, as SMC's default kernel).

Building blocks, BlackJAX-style (key first, pure, no hidden jit, so `jax.vmap` over seeds works):
`init(rng_key, data, config)` -> `SIRState`, and `build_kernel(model, config)` ->
`step(rng_key, state, data)` -> `(SIRState, SIRInfo)`. The state carries the mask of the
observations its particles have seen (as BlackJAX's `partial_posteriors_path` does), so a step
conditions on exactly the rows of `data` that are new to it. `algorithm(model, config)` gives
the pair as an `Algorithm(init, step)`; `run_sir` is the convenience that jits a step and returns
a `Posterior`.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from blackjax.smc.resampling import systematic

from ard_pp.deprecation import renamed_attribute
from ard_pp.infer.common import Algorithm, check_positive, padded, prior_draws_unconstrained
from ard_pp.infer.moves import HistogramIMH, MoveKernel, MoveState, Particle, check_kernel, kernel_from_name
from ard_pp.infer.posterior import Posterior
from ard_pp.model import (
    ModelConfig,
    ObservationData,
    log_posterior_unconstrained,
    log_prior_unconstrained,
    model_log_likelihood,
    observation_log_likelihoods,
    to_log_weights,
    to_unconstrained,
    with_mask,
)

__all__ = [
    "SIRInfo",
    "SIRConfig",
    "SIRState",
    "algorithm",
    "build_kernel",
    "init",
    "run_sir",
    "to_posterior",
]


@dataclass(frozen=True)
class SIRConfig:
    """Attributes:
    num_particles: particles kept.
    resample_threshold: resample when the weight ESS falls below this fraction of the particles
      (1.0: after every observation, as the paper).
    rejuvenation_steps: MCMC moves per particle after resampling (0: none, as the paper).
    rejuvenation: the move kernel, a value with its own settings (`ard_pp.infer.moves`):
      `HistogramIMH()` (default: independent MH from per-feature histograms of the resampled
      particles), `RandomWalk()`, `StudentTIMH()`, `HMC()` or your own.
    batch_size: particles reweighted and moved per vectorised block (0: all at once). Blocks of
      128 keep each likelihood evaluation's (particles × observations × K) intermediates in cache
      (see `SMCConfig.batch_size`).

    `rejuvenation_kernel="rmh" | "imh-histogram"` (ard-pp <= 0.1) still works with a
    DeprecationWarning.
    """

    num_particles: int = 4000
    resample_threshold: float = 1.0
    rejuvenation_steps: int = 0
    rejuvenation: MoveKernel = HistogramIMH()
    rejuvenation_kernel: str | None = None  # deprecated: use `rejuvenation`
    batch_size: int = 128

    def __post_init__(self) -> None:
        check_positive("num_particles", self.num_particles)
        if not 0 <= self.resample_threshold <= 1:
            raise ValueError(f"resample_threshold must be in [0, 1], got {self.resample_threshold}")
        if self.rejuvenation_steps < 0:
            raise ValueError(f"rejuvenation_steps must be >= 0, got {self.rejuvenation_steps}")
        if self.batch_size < 0:
            raise ValueError(f"batch_size must be >= 0 (0: all at once), got {self.batch_size}")
        if self.rejuvenation_kernel is not None:
            if self.rejuvenation_kernel not in ("imh-histogram", "rmh"):
                raise ValueError(
                    f"rejuvenation_kernel must be 'imh-histogram' or 'rmh', got {self.rejuvenation_kernel!r}"
                )
            warnings.warn(
                "SIRConfig(rejuvenation_kernel=...) is deprecated; pass rejuvenation=moves.RandomWalk() "
                "or moves.HistogramIMH()",
                DeprecationWarning,
                stacklevel=3,
            )
            object.__setattr__(self, "rejuvenation", kernel_from_name(self.rejuvenation_kernel))
            object.__setattr__(self, "rejuvenation_kernel", None)
        check_kernel(self.rejuvenation, "SIRConfig.rejuvenation")


class SIRState(NamedTuple):
    """The particle set between observations.

    Attributes:
      z: particles in unconstrained space (N, F); θ = low + (high − low)σ(z).
      log_importance_weights: normalised log importance weights (N,).
      log_evidence: log p(observations so far) estimated by the reweighting ().
      data_mask: which rows of the data the particles are conditioned on (N_obs,), 1 or 0, the
        length of the (padded) data the state is stepped with.
    """

    z: jax.Array
    log_importance_weights: jax.Array
    log_evidence: jax.Array
    data_mask: jax.Array


class SIRInfo(NamedTuple):
    """What one step did.

    Attributes:
      log_evidence_increment: log p(new observations | earlier ones) ().
      weight_ess_before_resampling: Kish's ESS of the reweighted particles ().
      resampled: whether the step resampled ().
      acceptance_rate: the rejuvenation moves' mean acceptance rate (); 0 without moves.
      log_importance_weights_before_resampling: the reweighted particles' normalised log weights
        (N,), the importance weights whose Pareto k̂ the diagnostics report.
    """

    log_evidence_increment: jax.Array
    weight_ess_before_resampling: jax.Array
    resampled: jax.Array
    acceptance_rate: jax.Array
    log_importance_weights_before_resampling: jax.Array


def init(rng_key: jax.Array, data: ObservationData, config: SIRConfig) -> SIRState:
    """`config.num_particles` equally weighted particles (N, F) from the box prior, conditioned
    on none of the rows of `data` (which gives F and the mask's length N_obs)."""
    num_particles, num_features = config.num_particles, data.proxy_features.shape[-1]
    z = prior_draws_unconstrained(rng_key, num_particles, num_features)
    # float32, not weakly typed: the state a step returns, or one rebuilt from a Posterior, is
    # float32, and a weak type here would make the first step of every run compile apart from the rest.
    log_p = jnp.full(num_particles, -jnp.log(num_particles), jnp.float32)
    return SIRState(z, log_p, jnp.zeros(()), jnp.zeros_like(data.mask))


def build_kernel(
    model: ModelConfig, config: SIRConfig
) -> Callable[[jax.Array, SIRState, ObservationData], tuple[SIRState, SIRInfo]]:
    """`step(rng_key, state, data) -> (SIRState, SIRInfo)`: condition the particles on the rows of
    `data` they have not seen (`data.mask` and not `state.data_mask`), resample (BlackJAX
    systematic) when the weight ESS falls below the threshold, then rejuvenate on the full
    posterior of `data`. The new state has seen every unmasked row of `data`.

    `data`: every observation so far, padded (`ard_pp.infer.common.padded`) to the length of the
    state's mask. Pure, key first, no jit: vmap over seeds or jit an outer loop as you like."""
    map_blocks = _block_map(config.batch_size)

    def step(rng_key: jax.Array, state: SIRState, data: ObservationData) -> tuple[SIRState, SIRInfo]:
        new_mask = data.mask * (1 - state.data_mask)
        num = state.z.shape[0]

        def incremental(position: jax.Array) -> jax.Array:
            log_weights = to_log_weights(position, model)
            if model.beta_prior is not None:
                # β integrated out: the likelihood no longer factorises over observations, so the
                # increment is the ratio of the likelihoods of all rows and of the rows seen before.
                seen = with_mask(data, state.data_mask)
                return model_log_likelihood(log_weights, data, model) - model_log_likelihood(log_weights, seen, model)
            per_observation = observation_log_likelihoods(log_weights, data, model.beta)
            return jnp.sum(new_mask * per_observation)

        log_p = state.log_importance_weights
        log_p_new = log_p + map_blocks(incremental, state.z)
        log_evidence_increment = jax.nn.logsumexp(log_p_new) - jax.nn.logsumexp(log_p)
        log_p_new = log_p_new - jax.nn.logsumexp(log_p_new)
        weight_ess = 1.0 / jnp.sum(jnp.exp(2 * log_p_new))

        key_resample, key_move = jax.random.split(rng_key)
        do_resample = weight_ess < config.resample_threshold * num + 1e-6
        index = systematic(key_resample, jnp.exp(log_p_new), num)
        z = jnp.where(do_resample, state.z[index], state.z)
        log_p_kept = jnp.where(do_resample, jnp.full(num, -jnp.log(num)), log_p_new)

        acceptance = jnp.zeros(())
        if config.rejuvenation_steps:
            # Only a resampled (equally weighted) set may be moved: the weights of a weighted set
            # correct for where its particles are, which the moves would change.
            z, acceptance = jax.lax.cond(
                do_resample,
                lambda z: _rejuvenate(model, config, key_move, z, jnp.exp(log_p_kept), data),
                lambda z: (z, jnp.zeros(())),
                z,
            )
        new_state = SIRState(z, log_p_kept, state.log_evidence + log_evidence_increment, data.mask)
        return new_state, SIRInfo(log_evidence_increment, weight_ess, do_resample, acceptance, log_p_new)

    return step


def algorithm(model: ModelConfig, config: SIRConfig) -> Algorithm[SIRState, SIRInfo]:
    """SIR as an `(init, step)` pair: `init(rng_key, data)` and `step(rng_key, state, data)`."""

    def init_fn(rng_key: jax.Array, data: ObservationData) -> SIRState:
        return init(rng_key, data, config)

    return Algorithm(init_fn, build_kernel(model, config))


def _block_map(batch_size: int) -> Callable[[Callable[[jax.Array], jax.Array], jax.Array], jax.Array]:
    """`map(fn, z (N, F)) -> (N, ...)`: `fn` over the particles in blocks of `batch_size` (0: all at once)."""

    def map_blocks(fn: Callable[[jax.Array], jax.Array], z: jax.Array) -> jax.Array:
        if batch_size:
            mapped: jax.Array = jax.lax.map(fn, z, batch_size=batch_size)
            return mapped
        vmapped: jax.Array = jax.vmap(fn)(z)
        return vmapped

    return map_blocks


def _rejuvenate(
    model: ModelConfig,
    config: SIRConfig,
    rng_key: jax.Array,
    z: jax.Array,
    probabilities: jax.Array,
    data: ObservationData,
) -> tuple[jax.Array, jax.Array]:
    """`config.rejuvenation_steps` moves of every particle z (N, F) on the full posterior; returns
    (moved z, mean acceptance rate)."""

    def evaluate(position: jax.Array) -> jax.Array:
        return model_log_likelihood(to_log_weights(position, model), data, model)

    def with_likelihood(position: jax.Array) -> Particle:
        return Particle(position, evaluate(position))

    kernel = config.rejuvenation
    parts = kernel.build(with_likelihood)
    shared = parts.fit_parameters(z, probabilities)
    if kernel.moves_particles:

        def particle_logdensity(particle: Particle) -> jax.Array:
            return log_prior_unconstrained(particle.z, model) + jnp.asarray(particle.log_likelihood)

        def start(position: jax.Array) -> MoveState:
            return parts.init(with_likelihood(position), particle_logdensity)

        def one(state: MoveState, key: jax.Array) -> tuple[MoveState, jax.Array]:
            state, info = parts.step(key, state, particle_logdensity, **shared)
            return state, info.acceptance_rate

        def position_of(state: MoveState) -> jax.Array:
            particle: Particle = state.position  # this kernel moves Particles
            return particle.z

    else:

        def logdensity(position: jax.Array) -> jax.Array:
            return log_posterior_unconstrained(position, data, model)

        def start(position: jax.Array) -> MoveState:
            return parts.init(position, logdensity)

        def one(state: MoveState, key: jax.Array) -> tuple[MoveState, jax.Array]:
            state, info = parts.step(key, state, logdensity, **shared)
            return state, info.acceptance_rate

        def position_of(state: MoveState) -> jax.Array:
            position: jax.Array = state.position  # this kernel moves plain z
            return position

    def move(key: jax.Array, position: jax.Array) -> tuple[jax.Array, jax.Array]:
        keys = jax.random.split(key, config.rejuvenation_steps)
        state, rates = jax.lax.scan(one, start(position), keys)
        return position_of(state), jnp.mean(rates)

    num = z.shape[0]
    keys = jax.random.split(rng_key, num)
    if config.batch_size:
        z, rates = jax.lax.map(lambda args: move(*args), (keys, z), batch_size=config.batch_size)
    else:
        z, rates = jax.vmap(move)(keys, z)
    return z, jnp.mean(rates)


@partial(jax.jit, static_argnums=(0, 1))
def _step_jit(
    model: ModelConfig, config: SIRConfig, rng_key: jax.Array, state: SIRState, data: ObservationData
) -> tuple[SIRState, SIRInfo]:
    return build_kernel(model, config)(rng_key, state, data)


def to_posterior(
    state: SIRState, model: ModelConfig, features: tuple[str, ...], info: SIRInfo | None = None
) -> Posterior:
    """One particle set as a `Posterior` (NumPy arrays; one "chain"), conditioned on the
    observations its `data_mask` marks; `info`, the last step's, goes into `Posterior.info` (its
    per-particle weights as (1, N), shaped like `Posterior.log_importance_weights`)."""
    extra = {} if info is None else {name: np.asarray(value) for name, value in info._asdict().items()}
    if info is not None:
        before = np.asarray(info.log_importance_weights_before_resampling)
        extra["log_importance_weights_before_resampling"] = before[None]
    return Posterior(
        log_reward_weights=np.asarray(to_log_weights(state.z, model))[None],
        log_importance_weights=np.asarray(state.log_importance_weights)[None],
        backend="sir",
        features=tuple(features),
        num_observations=int(np.sum(np.asarray(state.data_mask) > 0)),
        info={**extra, "log_evidence": np.asarray(state.log_evidence)},
    )


def run_sir(
    rng_key: jax.Array,
    data: ObservationData,
    model: ModelConfig,
    config: SIRConfig,
    features: tuple[str, ...],
    previous: Posterior | None = None,
) -> Posterior:
    """Condition `previous` (or the prior) on the observations it has not seen yet (jitted step).

    Args:
      data: every observation so far (unpadded); rows previous.num_observations: are new.
      previous: an SIR posterior over the same features, or None to start from the prior.
    """
    num_observations = data.proxy_features.shape[0]
    key_init, key_update = jax.random.split(rng_key)
    full = padded(data)
    if previous is None or previous.backend != "sir" or previous.features != features:
        state = init(key_init, full, config)
    else:
        log_evidence = previous.info.get("log_evidence", 0.0) if previous.num_observations else 0.0
        seen = (jnp.arange(full.mask.shape[0]) < previous.num_observations) & (full.mask > 0)
        state = SIRState(
            to_unconstrained(jnp.asarray(previous.log_reward_weights[0]), model),
            jnp.asarray(previous.log_importance_weights[0]),
            jnp.asarray(log_evidence, jnp.float32),
            seen.astype(full.mask.dtype),
        )
    seen_count = int(np.sum(np.asarray(state.data_mask) > 0))
    if num_observations <= seen_count:
        raise ValueError(f"no new observations: the posterior already conditions on {seen_count}")
    state, info = _step_jit(model, config, key_update, state, full)
    return to_posterior(state, model, features, info)


# The name of ard-pp <= 0.1 (pickles of it included), resolved for one release with a DeprecationWarning.
_RENAMED = {"SIRSettings": "SIRConfig"}


def __getattr__(name: str) -> object:
    return renamed_attribute(__name__, _RENAMED, name, globals())

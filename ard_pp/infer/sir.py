"""Sequential importance resampling, the paper's stated method (docs/model.md, "Inference").

Particles start at the prior; each new observation reweights them by its likelihood, then they
are resampled (BlackJAX systematic resampling) and optionally rejuvenated with MCMC moves on the
full posterior so far (any move kernel of `ard_pp.infer.moves`; by default independent MH from
per-feature histograms of the particles, as SMC's default kernel).

Building blocks, BlackJAX-style: `init(key, num_particles, num_features)` -> `SIRState`, and
`build_kernel(model, settings)` -> `step(key, state, data, new_mask)` -> `(SIRState, SIRInfo)`;
pure, key first, no hidden jit, so `jax.vmap` over seeds works. `run_sir` is the convenience
that jits a step and returns a `Posterior`.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from blackjax.smc.resampling import systematic

from ard_pp.infer.common import check_positive, padded, prior_draws_unconstrained
from ard_pp.infer.moves import HistogramIMH, MoveKernel, Particle, check_kernel, kernel_from_name
from ard_pp.infer.posterior import Posterior
from ard_pp.model import (
    ModelConfig,
    ObservationData,
    log_likelihood,
    log_posterior_unconstrained,
    log_prior_unconstrained,
    observation_log_likelihoods,
    to_log_weights,
    to_unconstrained,
)


@dataclass(frozen=True)
class SIRSettings:
    """Attributes:
    num_particles: particles kept.
    resample_threshold: resample when the weight ESS falls below this fraction of the particles
      (1.0: after every observation, as the paper).
    rejuvenation_steps: MCMC moves per particle after resampling (0: none, as the paper).
    rejuvenation: the move kernel, a value with its own settings (`ard_pp.infer.moves`):
      `HistogramIMH()` (default: independent MH from per-feature histograms of the resampled
      particles), `RandomWalk()`, `StudentTIMH()`, `HMC()` or your own.

    `rejuvenation_kernel="rmh" | "imh-histogram"` (ard-pp <= 0.1) still works with a
    DeprecationWarning.
    """

    num_particles: int = 4000
    resample_threshold: float = 1.0
    rejuvenation_steps: int = 0
    rejuvenation: MoveKernel = HistogramIMH()
    rejuvenation_kernel: str | None = None  # deprecated: use `rejuvenation`

    def __post_init__(self) -> None:
        check_positive("num_particles", self.num_particles)
        if not 0 <= self.resample_threshold <= 1:
            raise ValueError(f"resample_threshold must be in [0, 1], got {self.resample_threshold}")
        if self.rejuvenation_steps < 0:
            raise ValueError(f"rejuvenation_steps must be >= 0, got {self.rejuvenation_steps}")
        if self.rejuvenation_kernel is not None:
            if self.rejuvenation_kernel not in ("imh-histogram", "rmh"):
                raise ValueError(
                    f"rejuvenation_kernel must be 'imh-histogram' or 'rmh', got {self.rejuvenation_kernel!r}"
                )
            warnings.warn(
                "SIRSettings(rejuvenation_kernel=...) is deprecated; pass rejuvenation=moves.RandomWalk() "
                "or moves.HistogramIMH()",
                DeprecationWarning,
                stacklevel=3,
            )
            object.__setattr__(self, "rejuvenation", kernel_from_name(self.rejuvenation_kernel))
            object.__setattr__(self, "rejuvenation_kernel", None)
        check_kernel(self.rejuvenation, "SIRSettings.rejuvenation")


class SIRState(NamedTuple):
    """The particle set between observations.

    Attributes:
      z: particles in unconstrained space (N, F); θ = low + (high − low)σ(z).
      log_importance_weights: normalised log importance weights (N,).
      log_evidence: log p(observations so far) estimated by the reweighting ().
    """

    z: jax.Array
    log_importance_weights: jax.Array
    log_evidence: jax.Array


class SIRInfo(NamedTuple):
    """What one step did: log evidence increment, weight ESS before resampling, whether it
    resampled, the rejuvenation moves' mean acceptance rate (all ())."""

    log_evidence_increment: jax.Array
    weight_ess_before_resampling: jax.Array
    resampled: jax.Array
    acceptance_rate: jax.Array


BLOCK = 128


def init(rng_key: jax.Array, num_particles: int, num_features: int) -> SIRState:
    """Equally weighted particles (N, F) from the box prior."""
    z = prior_draws_unconstrained(rng_key, num_particles, num_features)
    return SIRState(z, jnp.full(num_particles, -jnp.log(num_particles)), jnp.zeros(()))


def build_kernel(model: ModelConfig, settings: SIRSettings) -> Callable[..., tuple[SIRState, SIRInfo]]:
    """`step(rng_key, state, data, new_mask=None) -> (SIRState, SIRInfo)`: condition the particles
    on the observations of `data` marked new, resample (BlackJAX systematic) when the weight ESS
    falls below the threshold, then rejuvenate on the full posterior of `data`.

    `data`: every observation so far (N_obs rows, padded rows masked); `new_mask` (N_obs,) marks
    the rows this step adds (default: every unmasked row, i.e. the particles have seen none).
    Pure, key first, no jit: vmap over seeds or jit an outer loop as you like."""

    def step(
        rng_key: jax.Array, state: SIRState, data: ObservationData, new_mask: jax.Array | None = None
    ) -> tuple[SIRState, SIRInfo]:
        new_mask = data.mask if new_mask is None else new_mask
        num = state.z.shape[0]

        def incremental(position: jax.Array) -> jax.Array:
            per_observation = observation_log_likelihoods(to_log_weights(position, model), data, model.beta)
            return jnp.sum(new_mask * per_observation)

        # Particles in blocks of BLOCK: each block's likelihood intermediates stay in cache (see SMCSettings).
        log_p = state.log_importance_weights
        log_p_new = log_p + jax.lax.map(incremental, state.z, batch_size=BLOCK)
        log_evidence_increment = jax.nn.logsumexp(log_p_new) - jax.nn.logsumexp(log_p)
        log_p_new = log_p_new - jax.nn.logsumexp(log_p_new)
        weight_ess = 1.0 / jnp.sum(jnp.exp(2 * log_p_new))

        key_resample, key_move = jax.random.split(rng_key)
        do_resample = weight_ess < settings.resample_threshold * num + 1e-6
        index = systematic(key_resample, jnp.exp(log_p_new), num)
        z = jnp.where(do_resample, state.z[index], state.z)
        log_p_new = jnp.where(do_resample, jnp.full(num, -jnp.log(num)), log_p_new)

        acceptance = jnp.zeros(())
        if settings.rejuvenation_steps:
            # Only a resampled (equally weighted) set may be moved: the weights of a weighted set
            # correct for where its particles are, which the moves would change.
            z, acceptance = jax.lax.cond(
                do_resample,
                lambda z: _rejuvenate(model, settings, key_move, z, jnp.exp(log_p_new), data),
                lambda z: (z, jnp.zeros(())),
                z,
            )
        new_state = SIRState(z, log_p_new, state.log_evidence + log_evidence_increment)
        return new_state, SIRInfo(log_evidence_increment, weight_ess, do_resample, acceptance)

    return step


def _rejuvenate(
    model: ModelConfig,
    settings: SIRSettings,
    rng_key: jax.Array,
    z: jax.Array,
    probabilities: jax.Array,
    data: ObservationData,
) -> tuple[jax.Array, jax.Array]:
    """`settings.rejuvenation_steps` moves of every particle z (N, F) on the full posterior; returns
    (moved z, mean acceptance rate)."""

    def evaluate(position: jax.Array) -> jax.Array:
        return log_likelihood(to_log_weights(position, model), data, model.beta)

    def with_likelihood(position: jax.Array) -> Particle:
        return Particle(position, evaluate(position))

    kernel = settings.rejuvenation
    step_fn, init_fn, parameters_fn = kernel.build(with_likelihood)
    shared = parameters_fn(z, probabilities)
    logdensity: Callable[[Any], jax.Array]
    start: Callable[[jax.Array], Any]
    position_of: Callable[[Any], jax.Array]
    if kernel.moves_particles:

        def logdensity(particle: Any) -> jax.Array:
            return log_prior_unconstrained(particle.z, model) + jnp.asarray(particle.log_likelihood)

        start, position_of = with_likelihood, _particle_position
    else:

        def logdensity(position: Any) -> jax.Array:
            return log_posterior_unconstrained(position, data, model)

        start, position_of = _identity, _identity

    def move(key: jax.Array, position: jax.Array) -> tuple[jax.Array, jax.Array]:
        def one(state: Any, key: jax.Array) -> tuple[Any, jax.Array]:
            state, info = step_fn(key, state, logdensity, **shared)
            return state, info.acceptance_rate

        keys = jax.random.split(key, settings.rejuvenation_steps)
        state, rates = jax.lax.scan(one, init_fn(start(position), logdensity), keys)
        return position_of(state.position), jnp.mean(rates)

    num = z.shape[0]
    z, rates = jax.lax.map(lambda args: move(*args), (jax.random.split(rng_key, num), z), batch_size=BLOCK)
    return z, jnp.mean(rates)


def _identity(position: Any) -> Any:
    return position


def _particle_position(particle: Particle) -> jax.Array:
    return particle.z


@partial(jax.jit, static_argnums=(0, 1))
def _step_jit(
    model: ModelConfig,
    settings: SIRSettings,
    rng_key: jax.Array,
    state: SIRState,
    data: ObservationData,
    new_mask: jax.Array,
) -> tuple[SIRState, SIRInfo]:
    return build_kernel(model, settings)(rng_key, state, data, new_mask)


def to_posterior(
    state: SIRState, model: ModelConfig, features: tuple[str, ...], num_observations: int, info: SIRInfo | None = None
) -> Posterior:
    """The particle set as a `Posterior` (NumPy arrays; one "chain")."""
    extra = {} if info is None else {name: np.asarray(value) for name, value in info._asdict().items()}
    return Posterior(
        log_reward_weights=np.asarray(to_log_weights(state.z, model))[None],
        log_importance_weights=np.asarray(state.log_importance_weights)[None],
        backend="sir",
        features=tuple(features),
        num_observations=num_observations,
        info={**extra, "log_evidence": np.asarray(state.log_evidence)},
    )


def run_sir(
    rng_key: jax.Array,
    data: ObservationData,
    model: ModelConfig,
    settings: SIRSettings,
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
    if previous is None or previous.backend != "sir" or previous.features != features:
        state = init(key_init, settings.num_particles, len(features))
        seen = 0
    else:
        log_evidence = previous.info.get("log_evidence", 0.0) if previous.num_observations else 0.0
        state = SIRState(
            to_unconstrained(jnp.asarray(previous.log_reward_weights[0]), model),
            jnp.asarray(previous.log_importance_weights[0]),
            jnp.asarray(log_evidence, jnp.float32),
        )
        seen = previous.num_observations
    if num_observations <= seen:
        raise ValueError(f"no new observations: the posterior already conditions on {seen}")
    full = padded(data)
    new_mask = ((jnp.arange(full.mask.shape[0]) >= seen) & (full.mask > 0)).astype(full.mask.dtype)
    state, info = _step_jit(model, settings, key_update, state, full, new_mask)
    return to_posterior(state, model, features, num_observations, info)

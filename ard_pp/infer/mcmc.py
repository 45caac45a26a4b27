"""MCMC backends: BlackJAX NUTS with window adaptation on several chains, and the original code's
random-walk Metropolis on log weights (SPEC §4: proposal variance 3·0.7^(n−1), 200 warm-up,
40,000 draws, one chain) as the baseline.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import blackjax
import jax
import jax.numpy as jnp
import numpy as np

from ard_pp.infer.common import check_positive, padded, prior_draws_unconstrained
from ard_pp.infer.posterior import Posterior
from ard_pp.model import ModelConfig, ObservationData, log_posterior, log_posterior_unconstrained, to_log_weights


@dataclass(frozen=True)
class NUTSSettings:
    """Attributes:
    num_chains: independent chains (R-hat needs at least 2).
    num_warmup: window-adaptation steps per chain.
    num_draws: kept draws per chain.
    target_acceptance: the step-size adaptation's target.
    num_init_candidates: prior draws scored to pick each chain's start (the best one).
    dense_mass: adapt a dense mass matrix instead of a diagonal one.
    max_num_doublings: the bound on NUTS's tree depth (trajectories of at most 2^this - 1 steps).
    """

    num_chains: int = 4
    num_warmup: int = 400
    num_draws: int = 1000
    target_acceptance: float = 0.8
    num_init_candidates: int = 256
    dense_mass: bool = False
    max_num_doublings: int = 10

    def __post_init__(self) -> None:
        for name in ("num_chains", "num_warmup", "num_draws", "num_init_candidates"):
            check_positive(name, getattr(self, name))


@dataclass(frozen=True)
class RWMSettings:
    """The original's random-walk Metropolis on θ with the box prior.

    Attributes:
      num_chains: chains (the original used one).
      num_warmup: discarded steps.
      num_draws: kept draws per chain.
      proposal_variance: variance of the Gaussian step after the first observation.
      proposal_decay: the variance is multiplied by this for every further observation.
    """

    num_chains: int = 1
    num_warmup: int = 200
    num_draws: int = 40_000
    proposal_variance: float = 3.0
    proposal_decay: float = 0.7

    def __post_init__(self) -> None:
        for name in ("num_chains", "num_warmup", "num_draws", "proposal_variance", "proposal_decay"):
            check_positive(name, getattr(self, name))


def _best_starts(rng_key, logdensity, num_chains: int, num_candidates: int, num_features: int):
    """Each chain starts at the best of `num_candidates` prior draws (z-space) by log density."""
    candidates = prior_draws_unconstrained(rng_key, num_chains * num_candidates, num_features)
    scores = jax.vmap(logdensity)(candidates).reshape(num_chains, num_candidates)
    best = jnp.argmax(jnp.where(jnp.isfinite(scores), scores, -jnp.inf), axis=1)
    return candidates.reshape(num_chains, num_candidates, num_features)[jnp.arange(num_chains), best]


@partial(jax.jit, static_argnums=(0, 1))
def _nuts(model: ModelConfig, settings: NUTSSettings, rng_key, data: ObservationData):
    num_features = data.proxy_features.shape[-1]
    logdensity = lambda z: log_posterior_unconstrained(z, data, model)  # noqa: E731
    key_init, key_chains = jax.random.split(rng_key)
    starts = _best_starts(key_init, logdensity, settings.num_chains, settings.num_init_candidates, num_features)

    def chain(key, start):
        key_warmup, key_sample = jax.random.split(key)
        warmup = blackjax.window_adaptation(
            blackjax.nuts,
            logdensity,
            is_mass_matrix_diagonal=not settings.dense_mass,
            target_acceptance_rate=settings.target_acceptance,
            max_num_doublings=settings.max_num_doublings,
        )
        (state, parameters), _ = warmup.run(key_warmup, start, num_steps=settings.num_warmup)
        sampler = blackjax.nuts(logdensity, **parameters)  # parameters carry max_num_doublings

        def one(state, key):
            state, info = sampler.step(key, state)
            return state, (state.position, info.acceptance_rate, info.is_divergent, info.num_integration_steps)

        _, (positions, acceptance, divergent, steps) = jax.lax.scan(
            one, state, jax.random.split(key_sample, settings.num_draws)
        )
        return positions, acceptance, divergent, steps, parameters["step_size"]

    return jax.vmap(chain)(jax.random.split(key_chains, settings.num_chains), starts)


def run_nuts(
    rng_key: jax.Array,
    data: ObservationData,
    model: ModelConfig,
    settings: NUTSSettings,
    features: tuple[str, ...],
    previous: Posterior | None = None,
) -> Posterior:
    """NUTS draws (num_chains, num_draws, F) of θ given every observation in `data`."""
    z, acceptance, divergent, steps, step_size = _nuts(model, settings, rng_key, padded(data))
    log_weights = np.asarray(to_log_weights(z, model))
    num = log_weights.shape[0] * log_weights.shape[1]
    return Posterior(
        log_reward_weights=log_weights,
        log_importance_weights=np.full(log_weights.shape[:2], -np.log(num)),
        backend="mcmc-nuts",
        features=features,
        num_observations=data.proxy_features.shape[0],
        info={
            "acceptance_rate": np.asarray(acceptance),
            "diverging": np.asarray(divergent),
            "num_integration_steps": np.asarray(steps),
            "step_size": np.asarray(step_size),
        },
    )


@partial(jax.jit, static_argnums=(0, 1))
def _rwm(model: ModelConfig, settings: RWMSettings, rng_key, data: ObservationData, sigma):
    num_features = data.proxy_features.shape[-1]
    logdensity = lambda theta: log_posterior(theta, data, model)  # noqa: E731
    key_init, key_chains = jax.random.split(rng_key)
    starts = to_log_weights(prior_draws_unconstrained(key_init, settings.num_chains, num_features), model)
    sampler = blackjax.additive_step_random_walk.normal_random_walk(logdensity, sigma * jnp.ones(num_features))

    def chain(key, start):
        def one(state, key):
            state, info = sampler.step(key, state)
            return state, (state.position, info.is_accepted)

        _, (positions, accepted) = jax.lax.scan(
            one, sampler.init(start), jax.random.split(key, settings.num_warmup + settings.num_draws)
        )
        return positions[settings.num_warmup :], accepted[settings.num_warmup :]

    return jax.vmap(chain)(jax.random.split(key_chains, settings.num_chains), starts)


def run_rwm(
    rng_key: jax.Array,
    data: ObservationData,
    model: ModelConfig,
    settings: RWMSettings,
    features: tuple[str, ...],
    previous: Posterior | None = None,
) -> Posterior:
    """The original's random-walk Metropolis given every observation in `data`."""
    num_observations = data.proxy_features.shape[0]
    variance = settings.proposal_variance * settings.proposal_decay ** (num_observations - 1)
    positions, accepted = _rwm(model, settings, rng_key, padded(data), jnp.sqrt(variance))
    positions = np.asarray(positions)
    num = positions.shape[0] * positions.shape[1]
    return Posterior(
        log_reward_weights=positions,
        log_importance_weights=np.full(positions.shape[:2], -np.log(num)),
        backend="mcmc-rwm",
        features=features,
        num_observations=num_observations,
        info={"acceptance_rate": np.asarray(accepted).mean(axis=1), "proposal_variance": np.asarray(variance)},
    )

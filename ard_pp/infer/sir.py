"""Sequential importance resampling, the paper's stated method (SPEC §4).

Particles start at the prior; each new observation reweights them by its likelihood, then they
are resampled (BlackJAX systematic resampling) and optionally rejuvenated with MCMC moves on the
full posterior so far: independent MH from per-feature histograms of the particles (as SMC's
default kernel) or random-walk Metropolis.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import blackjax
import jax
import jax.numpy as jnp
import numpy as np
from blackjax.smc.resampling import systematic

from ard_pp.infer.common import check_positive, padded, prior_draws_unconstrained, rmh_scale
from ard_pp.infer.moves import Particle, check_histogram_settings, histogram_imh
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
    rejuvenation_kernel: "imh-histogram" (independent MH from per-feature histograms of the
      resampled particles; see SMCSettings) or "rmh" (random-walk Metropolis, step 2.38/√F times
      the particles' sd).
    histogram_bins, histogram_floor: the histogram proposal's bins per feature and prior weight.
    """

    num_particles: int = 4000
    resample_threshold: float = 1.0
    rejuvenation_steps: int = 0
    rejuvenation_kernel: str = "imh-histogram"
    histogram_bins: int = 30
    histogram_floor: float = 0.05

    def __post_init__(self) -> None:
        check_positive("num_particles", self.num_particles)
        if not 0 <= self.resample_threshold <= 1:
            raise ValueError(f"resample_threshold must be in [0, 1], got {self.resample_threshold}")
        if self.rejuvenation_steps < 0:
            raise ValueError(f"rejuvenation_steps must be >= 0, got {self.rejuvenation_steps}")
        if self.rejuvenation_kernel not in ("imh-histogram", "rmh"):
            raise ValueError(f"rejuvenation_kernel must be 'imh-histogram' or 'rmh', got {self.rejuvenation_kernel!r}")
        check_histogram_settings(self.histogram_bins, self.histogram_floor)


BLOCK = 128


@partial(jax.jit, static_argnums=(0, 1))
def _sir_update(model: ModelConfig, settings: SIRSettings, rng_key, z, log_p, data: ObservationData, new_mask):
    """Reweight particles z (N, F) with normalised log weights log_p (N,) by the observations in
    `new_mask`, resample, rejuvenate."""
    num = z.shape[0]

    def incremental(position):
        per_observation = observation_log_likelihoods(to_log_weights(position, model), data, model.beta)
        return jnp.sum(new_mask * per_observation)

    # Particles in blocks of BLOCK: each block's likelihood intermediates stay in cache (see SMCSettings).
    log_p_new = log_p + jax.lax.map(incremental, z, batch_size=BLOCK)
    log_evidence_increment = jax.nn.logsumexp(log_p_new) - jax.nn.logsumexp(log_p)
    log_p_new = log_p_new - jax.nn.logsumexp(log_p_new)
    weight_ess = 1.0 / jnp.sum(jnp.exp(2 * log_p_new))

    key_resample, key_move = jax.random.split(rng_key)
    do_resample = weight_ess < settings.resample_threshold * num + 1e-6
    index = systematic(key_resample, jnp.exp(log_p_new), num)
    z = jnp.where(do_resample, z[index], z)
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
    return z, log_p_new, log_evidence_increment, weight_ess, do_resample, acceptance


def _rejuvenate(model: ModelConfig, settings: SIRSettings, rng_key, z, probabilities, data: ObservationData):
    """`settings.rejuvenation_steps` moves of every particle z (N, F) on the full posterior; returns
    (moved z, mean acceptance rate)."""
    if settings.rejuvenation_kernel == "rmh":
        logdensity = lambda position: log_posterior_unconstrained(position, data, model)  # noqa: E731
        random_step = blackjax.mcmc.random_walk.normal(rmh_scale(z, probabilities))
        kernel = blackjax.additive_step_random_walk.build_kernel()
        init = blackjax.additive_step_random_walk.init
        step = lambda key, state: kernel(key, state, logdensity, random_step)  # noqa: E731
        start, position_of = (lambda position: position), (lambda position: position)
    else:
        evaluate = lambda position: log_likelihood(to_log_weights(position, model), data, model.beta)  # noqa: E731
        with_likelihood = lambda position: Particle(position, evaluate(position))  # noqa: E731
        imh_step, init, fit = histogram_imh(settings.histogram_bins, settings.histogram_floor, with_likelihood)
        bins = fit(z, probabilities)["log_bin_probabilities"]
        logdensity = lambda particle: log_prior_unconstrained(particle.z, model) + particle.log_likelihood  # noqa: E731
        step = lambda key, state: imh_step(key, state, logdensity, bins)  # noqa: E731
        start, position_of = with_likelihood, (lambda particle: particle.z)

    def move(key, position):
        def one(state, key):
            state, info = step(key, state)
            return state, info.acceptance_rate

        keys = jax.random.split(key, settings.rejuvenation_steps)
        state, rates = jax.lax.scan(one, init(start(position), logdensity), keys)
        return position_of(state.position), jnp.mean(rates)

    num = z.shape[0]
    z, rates = jax.lax.map(lambda args: move(*args), (jax.random.split(rng_key, num), z), batch_size=BLOCK)
    return z, jnp.mean(rates)


def run_sir(
    rng_key: jax.Array,
    data: ObservationData,
    model: ModelConfig,
    settings: SIRSettings,
    features: tuple[str, ...],
    previous: Posterior | None = None,
) -> Posterior:
    """Condition `previous` (or the prior) on the observations it has not seen yet.

    Args:
      data: every observation so far (unpadded); rows previous.num_observations: are new.
      previous: an SIR posterior over the same features, or None to start from the prior.
    """
    num_observations = data.proxy_features.shape[0]
    key_init, key_update = jax.random.split(rng_key)
    if previous is None or previous.backend != "sir" or previous.features != features:
        z = prior_draws_unconstrained(key_init, settings.num_particles, len(features))
        log_p = jnp.full(settings.num_particles, -np.log(settings.num_particles))
        seen = 0
    else:
        z = to_unconstrained(jnp.asarray(previous.log_reward_weights[0]), model)
        log_p = jnp.asarray(previous.log_importance_weights[0])
        seen = previous.num_observations
    if num_observations <= seen:
        raise ValueError(f"no new observations: the posterior already conditions on {seen}")
    full = padded(data)
    new_mask = (jnp.arange(full.mask.shape[0]) >= seen) & (full.mask > 0)
    z, log_p, increment, weight_ess, resampled, acceptance = _sir_update(
        model, settings, key_update, z, log_p, full, new_mask.astype(full.mask.dtype)
    )
    info = {
        "log_evidence_increment": np.asarray(increment),
        "weight_ess_before_resampling": np.asarray(weight_ess),
        "resampled": np.asarray(resampled),
        "acceptance_rate": np.asarray(acceptance),
    }
    if previous is not None and previous.backend == "sir" and "log_evidence" in previous.info and seen:
        info["log_evidence"] = previous.info["log_evidence"] + info["log_evidence_increment"]
    else:
        info["log_evidence"] = info["log_evidence_increment"]
    return Posterior(
        log_reward_weights=np.asarray(to_log_weights(z, model))[None],
        log_importance_weights=np.asarray(log_p)[None],
        backend="sir",
        features=features,
        num_observations=num_observations,
        info=info,
    )

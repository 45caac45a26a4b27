"""Adaptive tempered SMC from the prior to the posterior (BlackJAX), with a random-walk or an HMC
inner kernel whose scale is set from the particles at every tempering step.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import blackjax
import jax
import jax.numpy as jnp
import numpy as np
from blackjax.smc import adaptive_tempered
from blackjax.smc.base import extend_params
from blackjax.smc.resampling import systematic

from ard_pp.infer.common import check_positive, padded, prior_draws_unconstrained, rmh_scale
from ard_pp.infer.posterior import Posterior
from ard_pp.model import ModelConfig, ObservationData, log_likelihood, log_prior_unconstrained, to_log_weights


@dataclass(frozen=True)
class SMCSettings:
    """Attributes:
    num_particles: particles.
    kernel: the inner moves: "rmh" (random-walk Metropolis), "imh" (independent Metropolis-Hastings
      with a multivariate Student-t fitted to the particles: a global move, well suited to this
      broad posterior) or "hmc".
    num_mcmc_steps: inner moves per tempering step.
    target_ess: the fraction of particles' ESS each tempering step keeps.
    max_tempering_steps: a bound on the number of tempering steps.
    hmc_step_size: HMC step size in units of the particles' sd (diagonal mass matrix = their variance).
    hmc_integration_steps: leapfrog steps per HMC move.
    imh_scale: the IMH proposal's scale relative to the particles' covariance.
    imh_dof: the IMH proposal's degrees of freedom (heavier tails than the particles).
    batch_size: particles moved per vectorised block (0: all at once). Blocks of 128 keep each
        likelihood evaluation's (particles × observations × K) intermediates in cache (measured
        2-3x faster than all at once with 2000 particles; the results are the same).
    """

    num_particles: int = 2000
    kernel: str = "rmh"
    num_mcmc_steps: int = 10
    target_ess: float = 0.5
    max_tempering_steps: int = 200
    hmc_step_size: float = 0.3
    hmc_integration_steps: int = 8
    imh_scale: float = 1.3
    imh_dof: float = 5.0
    batch_size: int = 128

    def __post_init__(self) -> None:
        check_positive("num_particles", self.num_particles)
        check_positive("num_mcmc_steps", self.num_mcmc_steps)
        if self.kernel not in ("rmh", "imh", "hmc"):
            raise ValueError(f"kernel must be 'rmh', 'imh' or 'hmc', got {self.kernel!r}")
        check_positive("imh_scale", self.imh_scale)
        check_positive("imh_dof", self.imh_dof)
        if not 0 < self.target_ess < 1:
            raise ValueError(f"target_ess must be in (0, 1), got {self.target_ess}")


def _inner_kernel(settings: SMCSettings):
    """(mcmc_step_fn, mcmc_init_fn, parameters_fn(particles) -> shared parameters)."""
    if settings.kernel == "rmh":
        rw_kernel = blackjax.additive_step_random_walk.build_kernel()

        def step(rng_key, state, logdensity_fn, sigma):
            return rw_kernel(rng_key, state, logdensity_fn, blackjax.mcmc.random_walk.normal(sigma))

        return step, blackjax.additive_step_random_walk.init, lambda z: {"sigma": rmh_scale(z)}

    if settings.kernel == "imh":
        return _student_t_imh(settings)

    hmc_kernel = blackjax.hmc.build_kernel()

    def step(rng_key, state, logdensity_fn, step_size, inverse_mass_matrix):
        return hmc_kernel(rng_key, state, logdensity_fn, step_size, inverse_mass_matrix, settings.hmc_integration_steps)

    def parameters(z):
        variance = jnp.maximum(jnp.var(z, axis=0), 1e-6)
        return {"step_size": jnp.asarray(settings.hmc_step_size), "inverse_mass_matrix": variance}

    return step, blackjax.hmc.init, parameters


def _student_t_imh(settings: SMCSettings):
    """Independent MH moves from a multivariate Student-t with the particles' mean and covariance."""
    imh_kernel = blackjax.irmh.build_kernel()
    dof = settings.imh_dof

    def log_density(z, mean, chol):
        # Multivariate t up to a constant (the constant cancels in the MH ratio).
        scaled = jax.scipy.linalg.solve_triangular(chol, z - mean, lower=True)
        return -0.5 * (dof + z.shape[-1]) * jnp.log1p(jnp.sum(scaled**2) / dof)

    def step(rng_key, state, logdensity_fn, mean, chol):
        def propose(key):
            key_normal, key_chi2 = jax.random.split(key)
            normal = jax.random.normal(key_normal, mean.shape)
            mixing = jax.random.gamma(key_chi2, dof / 2.0) / (dof / 2.0)
            return mean + chol @ normal / jnp.sqrt(mixing)

        def proposal_logdensity(from_state, to_state):
            return log_density(to_state.position, mean, chol)

        return imh_kernel(rng_key, state, logdensity_fn, propose, proposal_logdensity)

    def parameters(z):
        mean = jnp.mean(z, axis=0)
        covariance = jnp.cov(z, rowvar=False) + 1e-6 * jnp.eye(z.shape[1])
        return {"mean": mean, "chol": settings.imh_scale * jnp.linalg.cholesky(covariance)}

    return step, blackjax.irmh.init, parameters


@partial(jax.jit, static_argnums=(0, 1))
def _smc(model: ModelConfig, settings: SMCSettings, rng_key, data: ObservationData):
    num_features = data.proxy_features.shape[-1]
    step_fn, init_fn, parameters_fn = _inner_kernel(settings)
    kernel = adaptive_tempered.build_kernel(
        lambda z: log_prior_unconstrained(z, model),
        lambda z: log_likelihood(to_log_weights(z, model), data, model.beta),
        step_fn,
        init_fn,
        systematic,
        settings.target_ess,
        batch_size=settings.batch_size,
    )
    key_init, key_loop = jax.random.split(rng_key)
    state = adaptive_tempered.init(prior_draws_unconstrained(key_init, settings.num_particles, num_features))

    def cond(carry):
        state, _, step, _, _ = carry
        return (state.tempering_param < 1.0) & (step < settings.max_tempering_steps)

    def body(carry):
        state, key, step, log_evidence, acceptance = carry
        key, key_step = jax.random.split(key)
        parameters = extend_params(parameters_fn(state.particles))
        state, info = kernel(key_step, state, settings.num_mcmc_steps, parameters)
        rate = jnp.mean(info.update_info.acceptance_rate)
        return state, key, step + 1, log_evidence + info.log_likelihood_increment, acceptance + rate

    state, _, steps, log_evidence, acceptance = jax.lax.while_loop(
        cond, body, (state, key_loop, jnp.asarray(0), jnp.asarray(0.0), jnp.asarray(0.0))
    )
    return (
        state.particles,
        state.weights,
        state.tempering_param,
        steps,
        log_evidence,
        acceptance / jnp.maximum(steps, 1),
    )


def run_smc(
    rng_key: jax.Array,
    data: ObservationData,
    model: ModelConfig,
    settings: SMCSettings,
    features: tuple[str, ...],
    previous: Posterior | None = None,
) -> Posterior:
    """The posterior given every observation in `data`, tempered from the prior (`previous` unused)."""
    z, weights, reached, steps, log_evidence, acceptance = _smc(model, settings, rng_key, padded(data))
    log_p = np.log(np.maximum(np.asarray(weights), 1e-300))
    return Posterior(
        log_weights=np.asarray(to_log_weights(z, model))[None],
        log_particle_weights=(log_p - np.log(np.sum(np.exp(log_p))))[None],
        backend=f"smc-{settings.kernel}",
        features=features,
        num_observations=data.proxy_features.shape[0],
        info={
            "tempering_steps": np.asarray(steps),
            "final_tempering_param": np.asarray(reached),
            "log_evidence": np.asarray(log_evidence),
            "acceptance_rate": np.asarray(acceptance),
        },
    )

"""Adaptive tempered SMC from the prior to the posterior (BlackJAX), with random-walk,
independent-Metropolis or HMC inner kernels whose parameters are fitted to the particles at every
tempering step.

BlackJAX's tempered step resamples, moves the particles at the current temperature and then
reweights them to the next one, so the run ends on weighted particles at λ = 1;
`final_mcmc_steps` adds one resample-move step at λ = 1 that leaves them equally weighted and
fresh.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import blackjax
import jax
import jax.numpy as jnp
import numpy as np
from blackjax.smc import adaptive_tempered, tempered
from blackjax.smc.base import extend_params
from blackjax.smc.resampling import systematic
from blackjax.smc.waste_free import waste_free_smc

from ard_pp.infer.common import check_positive, padded, prior_draws_unconstrained, rmh_scale
from ard_pp.infer.moves import Particle, check_histogram_settings, histogram_imh
from ard_pp.infer.posterior import Posterior
from ard_pp.model import ModelConfig, ObservationData, log_likelihood, log_prior_unconstrained, to_log_weights

KERNELS = ("rmh", "imh", "imh-histogram", "hmc")


@dataclass(frozen=True)
class SMCSettings:
    """The defaults (3000 particles, one histogram-IMH move per tempering step, target ESS 0.5, two
    final moves at λ = 1) were chosen on the highway world with benchmarks/bench_inference.py:
    after 2, 5 and 10 observations they reach 0.1 reference sd on every feature (8 of 8 seeds; worst
    0.08) in about half the time of the original's random-walk MH. The other kernels need more
    moves per step: ~10 for "rmh", ~5 for "imh" and "hmc".

    Attributes:
    num_particles: particles.
    kernel: the inner moves:
      "rmh": random-walk Metropolis, step 2.38/√F times the particles' sd;
      "imh": independent Metropolis-Hastings from a multivariate Student-t with the particles'
        mean and covariance;
      "imh-histogram": independent Metropolis-Hastings from a product over features of
        histograms of the particles on the prior box (mixed with the uniform prior). A global
        move that fits this posterior's shape – a plateau ending in a steep wall per feature,
        with weak correlations between features – so most proposals are accepted;
      "hmc": HMC with the particles' variance as the inverse mass matrix.
    num_mcmc_steps: inner moves per tempering step.
    target_ess: the fraction of particles' ESS each tempering step keeps.
    max_tempering_steps: a bound on the number of tempering steps.
    final_mcmc_steps: moves of one extra resample-move step at λ = 1 (0: none, the run ends on
      the last reweighted particles).
    hmc_step_size: HMC step size in units of the particles' sd (diagonal mass matrix = their variance).
    hmc_integration_steps: leapfrog steps per HMC move.
    imh_scale: the Student-t proposal's scale relative to the particles' covariance.
    imh_dof: the Student-t proposal's degrees of freedom (heavier tails than the particles).
    histogram_bins: bins per feature of the histogram proposal (equal widths on the prior box).
    histogram_floor: the weight of the uniform prior in the histogram proposal (keeps every bin
      reachable, so the moves stay ergodic).
    batch_size: particles moved per vectorised block (0: all at once). Blocks of 128 keep each
        likelihood evaluation's (particles × observations × K) intermediates in cache (measured
        2-3x faster than all at once with 2000 particles; the results are the same).
    waste_free_chain_length: P > 1 runs waste-free SMC (Dau & Chopin 2022, BlackJAX's
      `waste_free_smc`): num_particles / P resampled particles each start a chain of P − 1 moves
      and every state is kept; num_mcmc_steps is then unused. 0: off.
    """

    num_particles: int = 3000
    kernel: str = "imh-histogram"
    num_mcmc_steps: int = 1
    target_ess: float = 0.5
    max_tempering_steps: int = 200
    final_mcmc_steps: int = 2
    hmc_step_size: float = 0.3
    hmc_integration_steps: int = 8
    imh_scale: float = 1.3
    imh_dof: float = 5.0
    histogram_bins: int = 30
    histogram_floor: float = 0.05
    batch_size: int = 128
    waste_free_chain_length: int = 0

    def __post_init__(self) -> None:
        check_positive("num_particles", self.num_particles)
        check_positive("num_mcmc_steps", self.num_mcmc_steps)
        if self.kernel not in KERNELS:
            raise ValueError(f"kernel must be one of {', '.join(map(repr, KERNELS))}, got {self.kernel!r}")
        check_positive("imh_scale", self.imh_scale)
        check_positive("imh_dof", self.imh_dof)
        check_histogram_settings(self.histogram_bins, self.histogram_floor)
        if not 0 < self.target_ess < 1:
            raise ValueError(f"target_ess must be in (0, 1), got {self.target_ess}")
        if self.final_mcmc_steps < 0:
            raise ValueError(f"final_mcmc_steps must be >= 0, got {self.final_mcmc_steps}")
        if self.waste_free_chain_length < 0 or self.waste_free_chain_length == 1:
            raise ValueError(f"waste_free_chain_length must be 0 (off) or >= 2, got {self.waste_free_chain_length}")
        if self.waste_free_chain_length and self.num_particles % self.waste_free_chain_length:
            raise ValueError(
                f"num_particles ({self.num_particles}) must be a multiple of waste_free_chain_length "
                f"({self.waste_free_chain_length})"
            )


def _inner_kernel(settings: SMCSettings, with_likelihood):
    """(mcmc_step_fn, mcmc_init_fn, parameters_fn(z (N, F), weights (N,)) -> shared parameters).

    Every kernel but HMC moves `Particle`s and builds its proposals with `with_likelihood(z)`; HMC
    needs gradients, so it moves plain z and evaluates the likelihood itself.
    """
    if settings.kernel == "rmh":
        rmh_kernel = blackjax.rmh.build_kernel()

        def step(rng_key, state, logdensity_fn, sigma):
            def generate(key, particle):
                return with_likelihood(particle.z + sigma * jax.random.normal(key, sigma.shape))

            return rmh_kernel(rng_key, state, logdensity_fn, generate)  # symmetric proposal

        return step, blackjax.rmh.init, lambda z, w: {"sigma": rmh_scale(z, w)}

    if settings.kernel == "imh":
        return _student_t_imh(settings, with_likelihood)

    if settings.kernel == "imh-histogram":
        return histogram_imh(settings.histogram_bins, settings.histogram_floor, with_likelihood)

    hmc_kernel = blackjax.hmc.build_kernel()

    def step(rng_key, state, logdensity_fn, step_size, inverse_mass_matrix):
        return hmc_kernel(rng_key, state, logdensity_fn, step_size, inverse_mass_matrix, settings.hmc_integration_steps)

    def parameters(z, weights):
        mean = weights @ z
        variance = jnp.maximum(weights @ (z - mean) ** 2, 1e-6)
        return {"step_size": jnp.asarray(settings.hmc_step_size), "inverse_mass_matrix": variance}

    return step, blackjax.hmc.init, parameters


def _student_t_imh(settings: SMCSettings, with_likelihood):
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
            return with_likelihood(mean + chol @ normal / jnp.sqrt(mixing))

        def proposal_logdensity(from_state, to_state):
            return log_density(to_state.position.z, mean, chol)

        return imh_kernel(rng_key, state, logdensity_fn, propose, proposal_logdensity)

    def parameters(z, weights):
        mean = weights @ z
        centred = z - mean
        covariance = (weights[:, None] * centred).T @ centred + 1e-6 * jnp.eye(z.shape[1])
        return {"mean": mean, "chol": settings.imh_scale * jnp.linalg.cholesky(covariance)}

    return step, blackjax.irmh.init, parameters


@partial(jax.jit, static_argnums=(0, 1))
def _smc(model: ModelConfig, settings: SMCSettings, rng_key, data: ObservationData):
    num_features = data.proxy_features.shape[-1]
    evaluate = lambda z: log_likelihood(to_log_weights(z, model), data, model.beta)  # noqa: E731
    with_likelihood = lambda z: Particle(z, evaluate(z))  # noqa: E731
    step_fn, init_fn, parameters_fn = _inner_kernel(settings, with_likelihood)
    key_init, key_loop, key_final = jax.random.split(rng_key, 3)
    prior_draws = prior_draws_unconstrained(key_init, settings.num_particles, num_features)
    if settings.kernel == "hmc":
        particles = prior_draws
        log_prior_fn = lambda z: log_prior_unconstrained(z, model)  # noqa: E731
        log_likelihood_fn = evaluate
        positions_of = lambda particles: particles  # noqa: E731
    else:
        particles = jax.lax.map(with_likelihood, prior_draws, batch_size=settings.batch_size or None)
        log_prior_fn = lambda particle: log_prior_unconstrained(particle.z, model)  # noqa: E731
        log_likelihood_fn = lambda particle: particle.log_likelihood  # noqa: E731
        positions_of = lambda particles: particles.z  # noqa: E731

    chain_length = settings.waste_free_chain_length
    strategy = {"update_strategy": waste_free_smc(settings.num_particles, chain_length)} if chain_length else {}
    num_mcmc_steps = None if chain_length else settings.num_mcmc_steps
    common = dict(batch_size=settings.batch_size, **strategy)
    kernel = adaptive_tempered.build_kernel(
        log_prior_fn, log_likelihood_fn, step_fn, init_fn, systematic, settings.target_ess, **common
    )
    state = adaptive_tempered.init(particles)

    def parameters(state):
        return extend_params(parameters_fn(positions_of(state.particles), state.weights))

    def cond(carry):
        state, _, step, _, _ = carry
        return (state.tempering_param < 1.0) & (step < settings.max_tempering_steps)

    def body(carry):
        state, key, step, log_evidence, acceptance = carry
        key, key_step = jax.random.split(key)
        state, info = kernel(key_step, state, num_mcmc_steps, parameters(state))
        rate = jnp.mean(info.update_info.acceptance_rate)
        return state, key, step + 1, log_evidence + info.log_likelihood_increment, acceptance + rate

    state, _, steps, log_evidence, acceptance = jax.lax.while_loop(
        cond, body, (state, key_loop, jnp.asarray(0), jnp.asarray(0.0), jnp.asarray(0.0))
    )
    if settings.final_mcmc_steps:
        # Resample and move at the temperature reached (λ = 1 unless the step bound hit first):
        # the increment is zero, so the particles come out equally weighted.
        final = tempered.build_kernel(log_prior_fn, log_likelihood_fn, step_fn, init_fn, systematic, **common)
        final_steps = None if chain_length else settings.final_mcmc_steps
        state, _ = final(key_final, state, final_steps, state.tempering_param, parameters(state))
    return (
        positions_of(state.particles),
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
    log_p = np.log(np.maximum(np.asarray(weights, np.float64), 1e-300))
    return Posterior(
        log_reward_weights=np.asarray(to_log_weights(z, model))[None],
        log_importance_weights=(log_p - np.log(np.sum(np.exp(log_p))))[None],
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

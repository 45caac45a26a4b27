"""The SMC inner kernels: cached likelihoods stay exact, the histogram proposal samples from the
density it reports, the final move leaves equal weights, and bad settings are refused."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ard_pp.infer import SMCConfig, infer
from ard_pp.infer.moves import (
    HistogramIMH,
    Particle,
    RandomWalk,
    StudentTIMH,
    histogram_fit,
    histogram_log_density,
    histogram_sample,
)
from ard_pp.model import ModelConfig, ObservationData, log_likelihood, to_log_weights

CONFIG = ModelConfig(beta=1.0, prior_low=-3.0, prior_high=3.0, num_normalisers=5)


def toy_data() -> ObservationData:
    rng = np.random.default_rng(3)
    return ObservationData(
        jnp.asarray(rng.normal(size=(2, 2)) + 0.5, jnp.float32),
        jnp.asarray(rng.normal(size=(2, 2, 5)), jnp.float32),
        jnp.ones(2),
    )


@pytest.mark.parametrize("kernel", [RandomWalk(), StudentTIMH(), HistogramIMH()], ids=lambda kernel: kernel.name)
def test_moved_particles_carry_their_own_log_likelihood(kernel):
    data = toy_data()
    evaluate = lambda z: log_likelihood(to_log_weights(z, CONFIG), data, CONFIG.beta)  # noqa: E731
    with_likelihood = lambda z: Particle(z, evaluate(z))  # noqa: E731
    step, init, fit_parameters = kernel.build(with_likelihood)
    z = jax.random.logistic(jax.random.key(0), (256, 2))
    shared = fit_parameters(z, jnp.full(256, 1 / 256))
    logdensity = lambda particle: 0.5 * particle.log_likelihood - jnp.sum(particle.z**2)  # noqa: E731

    def move(key, z0):
        state = init(with_likelihood(z0), logdensity)
        for move_key in jax.random.split(key, 3):
            state, info = step(move_key, state, logdensity, **shared)
        return state.position, info.is_accepted

    moved, accepted = jax.vmap(move)(jax.random.split(jax.random.key(1), 256), z)
    assert float(jnp.mean(accepted)) > 0.1  # the check below is not vacuous
    np.testing.assert_allclose(moved.log_likelihood, jax.vmap(evaluate)(moved.z), rtol=1e-5, atol=1e-5)


def test_histogram_proposal_samples_the_density_it_reports():
    """IMH is exact only if the proposal's sampler and its log density agree: per feature, the
    draws' histogram in z against the density integrated over the same bins, and ∫ q = 1."""
    rng = np.random.default_rng(0)
    particles = jnp.asarray(rng.normal([1.0, -2.0], [0.7, 1.5], size=(400, 2)), jnp.float32)
    log_bins = histogram_fit(particles, jnp.full(400, 1 / 400), num_bins=6, floor=0.2)
    keys = jax.random.split(jax.random.key(2), 200_000)
    draws = np.asarray(jax.vmap(histogram_sample, in_axes=(0, None))(keys, log_bins))  # (draws, F)
    grid = np.linspace(-12, 12, 24_001)
    edges = np.linspace(-6, 6, 49)
    for f in range(2):
        one = log_bins[f : f + 1]  # the feature's own factor
        log_q = jax.vmap(histogram_log_density, in_axes=(0, None))(jnp.asarray(grid[:, None]), one)
        density = np.exp(np.asarray(log_q, np.float64))
        assert np.trapezoid(density, grid) == pytest.approx(1.0, abs=2e-3)
        inside = [(grid >= a) & (grid <= b) for a, b in zip(edges[:-1], edges[1:])]
        expected = np.array([np.trapezoid(density[i], grid[i]) for i in inside])
        observed = np.histogram(draws[:, f], edges)[0] / len(draws)
        np.testing.assert_allclose(observed, expected, atol=3e-3)
    # The fitted histogram follows the particles: feature 0's mass sits above the box's middle.
    assert float(jnp.exp(log_bins[0, 3:]).sum()) > 0.8


def test_final_moves_leave_equal_weights_and_validation():
    data = toy_data()
    features = ("a", "b")
    posterior = infer("smc", jax.random.key(0), data, CONFIG, features, SMCConfig(num_particles=600))
    np.testing.assert_allclose(np.exp(posterior.log_importance_weights), 1 / 600, rtol=1e-4)
    # Without final moves: test_infer's random-walk SMC case on its toy problem, so this run loads
    # the program test_infer compiled (~8 CPU s less after it).
    from tests.test_infer import BACKENDS, FEATURES
    from tests.test_infer import toy_data as infer_toy_data

    no_final_moves = BACKENDS["smc-rmh"]
    assert no_final_moves.final_mcmc_steps == 0
    weighted = infer("smc", jax.random.key(0), infer_toy_data("joint"), CONFIG, FEATURES, no_final_moves)
    assert np.std(np.exp(weighted.log_importance_weights)) > 0
    assert float(posterior.info["final_tempering_param"]) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="histogram_floor"):
        SMCConfig(kernel=HistogramIMH(floor=0.0))
    with pytest.raises(ValueError, match="multiple of waste_free_chain_length"):
        SMCConfig(num_particles=1000, waste_free_chain_length=7)
    with pytest.raises(ValueError, match="final_mcmc_steps"):
        SMCConfig(final_mcmc_steps=-1)


def test_smc_building_blocks_step_by_step_equal_the_whole_run():
    """smc.algorithm's (init, step) stepped by hand until λ = 1, then smc.build_final_kernel, give
    the particles smc.sample gives for the same key (the convenience is only a loop)."""
    from ard_pp.infer import smc
    from ard_pp.infer.common import padded

    data = padded(toy_data())
    settings = SMCConfig(num_particles=600)  # the run above compiled `sample` for these settings
    z, weights, info = jax.jit(smc.sample, static_argnums=(2, 3))(jax.random.key(4), data, CONFIG, settings)
    key_init, key_loop, key_final = jax.random.split(jax.random.key(4), 3)
    init, step = smc.algorithm(CONFIG, settings)
    state = init(key_init, data)
    step = jax.jit(step)
    while float(state.tempered.tempering_param) < 1.0:
        key_loop, key_step = jax.random.split(key_loop)
        state, step_info = step(key_step, state, data)
        assert float(step_info.tempering_param) == float(state.tempered.tempering_param)  # per-step info
    state = jax.jit(smc.build_final_kernel(CONFIG, settings))(key_final, state, data)
    assert int(state.num_steps) == int(info.tempering_steps) > 1
    np.testing.assert_allclose(state.tempered.particles.z, z, atol=1e-4)
    np.testing.assert_allclose(state.tempered.weights, weights, atol=1e-6)

"""Every backend against the exact posterior of a small problem, computed by brute force on a grid,
in independent and joint mode; plus SIR's sequential updates and bad input."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ard_pp import diagnostics
from ard_pp.infer import (
    HMC,
    HistogramIMH,
    NUTSConfig,
    RandomWalk,
    RWMConfig,
    SIRConfig,
    SMCConfig,
    StudentTIMH,
    infer,
)
from ard_pp.model import ModelConfig, ObservationData, log_likelihood

CONFIG = ModelConfig(beta=1.0, prior_low=-3.0, prior_high=3.0, num_normalisers=5)
FEATURES = ("a", "b")
BACKENDS = {
    "sir": SIRConfig(num_particles=20_000),
    "sir-rejuvenated": SIRConfig(num_particles=4000, rejuvenation_steps=10),
    "sir-rejuvenated-rmh": SIRConfig(num_particles=4000, rejuvenation_steps=10, rejuvenation=RandomWalk()),
    "smc": SMCConfig(),
    "smc-rmh": SMCConfig(num_particles=4000, kernel=RandomWalk(), num_mcmc_steps=10, final_mcmc_steps=0),
    "smc-waste-free": SMCConfig(num_particles=4000, waste_free_chain_length=8),
    "smc-hmc": SMCConfig(num_particles=4000, kernel=HMC()),
    "smc-imh": SMCConfig(num_particles=4000, kernel=StudentTIMH(), num_mcmc_steps=5),
    "mcmc": NUTSConfig(num_chains=4, num_warmup=300, num_draws=1500),
    "rwm": RWMConfig(num_chains=2, num_draws=20_000),
}


def toy_data(mode: str, num_observations: int = 3) -> ObservationData:
    """Feature tables on 3 environments; observation i was tuned on env i (independent) or 0..i (joint)."""
    rng = np.random.default_rng(7)
    normaliser_tables = rng.normal(size=(3, 5, 2))  # (env, K, F)
    proxy_tables = rng.normal(size=(3, 3, 2)) + np.array([1.0, 0.3])  # (observation, env, F)
    proxy, normalisers = [], []
    for i in range(num_observations):
        envs = [i] if mode == "independent" else list(range(i + 1))
        proxy.append(proxy_tables[i, envs].mean(axis=0))
        normalisers.append(normaliser_tables[envs].mean(axis=0))
    return ObservationData(
        jnp.asarray(np.array(proxy), jnp.float32),
        jnp.asarray(np.array(normalisers).transpose(0, 2, 1), jnp.float32),  # (N, F, K)
        jnp.ones(num_observations),
    )


def exact_moments(data: ObservationData) -> tuple[np.ndarray, np.ndarray]:
    grid = np.linspace(CONFIG.prior_low, CONFIG.prior_high, 401)
    points = np.stack(np.meshgrid(grid, grid, indexing="ij"), -1).reshape(-1, 2)
    log_p = np.asarray(jax.vmap(lambda t: log_likelihood(t, data, CONFIG.beta))(jnp.asarray(points)), np.float64)
    p = np.exp(log_p - log_p.max())
    p /= p.sum()
    mean = p @ points
    return mean, np.sqrt(p @ (points - mean) ** 2)


def effective_size(posterior) -> float:
    if diagnostics.is_particle_set(posterior):
        return diagnostics.particle_ess(posterior)
    return float(np.min(diagnostics.ess_bulk(posterior)))


@pytest.mark.parametrize("mode", ["independent", "joint"])
@pytest.mark.parametrize("name", list(BACKENDS))
def test_backend_matches_the_brute_force_posterior(name, mode):
    data = toy_data(mode)
    backend = name.split("-")[0]
    posterior = infer(backend, jax.random.key(11), data, CONFIG, FEATURES, BACKENDS[name])
    mean, sd = exact_moments(data)
    ess = effective_size(posterior)
    assert ess > 200, ess
    # Monte Carlo error of a mean is sd/sqrt(ESS); 4 of those, plus the grid's resolution.
    tolerance = 4 * sd / np.sqrt(ess) + 0.02
    np.testing.assert_array_less(np.abs(posterior.mean() - mean), tolerance)
    np.testing.assert_array_less(np.abs(posterior.sd() - sd), 3 * tolerance)
    assert posterior.num_observations == 3 and posterior.features == FEATURES


def test_sir_one_update_at_a_time_equals_all_at_once_in_distribution():
    data = toy_data("joint")
    settings = SIRConfig(num_particles=20_000)
    posterior = None
    for n in range(1, 4):
        partial_data = ObservationData(data.proxy_features[:n], data.normaliser_features[:n], data.mask[:n])
        posterior = infer("sir", jax.random.key(n), partial_data, CONFIG, FEATURES, settings, previous=posterior)
        assert posterior.num_observations == n
    mean, sd = exact_moments(data)
    np.testing.assert_array_less(
        np.abs(posterior.mean() - mean), 4 * sd / np.sqrt(diagnostics.particle_ess(posterior)) + 0.03
    )
    # The log evidence accumulates over the updates and matches SMC's estimate.
    smc = infer("smc", jax.random.key(0), data, CONFIG, FEATURES, SMCConfig(num_particles=4000))
    assert float(posterior.info["log_evidence"]) == pytest.approx(float(smc.info["log_evidence"]), abs=0.1)


def test_sir_refuses_an_update_without_new_observations():
    data = toy_data("independent", 1)
    posterior = infer("sir", jax.random.key(0), data, CONFIG, FEATURES, SIRConfig(num_particles=1000))
    with pytest.raises(ValueError, match="no new observations"):
        infer("sir", jax.random.key(1), data, CONFIG, FEATURES, SIRConfig(num_particles=1000), previous=posterior)


def test_infer_rejects_bad_requests():
    data = toy_data("independent", 1)
    with pytest.raises(ValueError, match="unknown backend"):
        infer("vi", jax.random.key(0), data, CONFIG, FEATURES)
    with pytest.raises(ValueError, match="takes SMCConfig"):
        infer("smc", jax.random.key(0), data, CONFIG, FEATURES, SIRConfig())
    with pytest.raises(ValueError, match="names given for 3"):
        infer("smc", jax.random.key(0), data, CONFIG, ("a", "b", "c"))
    with pytest.raises(ValueError, match="unknown move kernel .mala."):
        SMCConfig(kernel="mala")
    with pytest.raises(ValueError, match="SMCConfig.kernel must be a move kernel"):
        SMCConfig(kernel=3)
    with pytest.raises(ValueError, match="rejuvenation_kernel must be"):
        SIRConfig(rejuvenation_kernel="hmc")
    with pytest.raises(ValueError, match="HistogramIMH.floor|histogram_floor"):
        HistogramIMH(floor=0.0)
    with pytest.raises(ValueError, match="num_chains must be positive"):
        NUTSConfig(num_chains=0)


def test_kernels_by_name_still_work_with_a_deprecation_warning_and_give_the_same_posterior():
    data = toy_data("joint")
    with pytest.warns(DeprecationWarning, match="kernel value"):
        by_name = SMCConfig(num_particles=500, kernel="rmh", num_mcmc_steps=3)
    assert by_name.kernel == RandomWalk() and by_name == SMCConfig(
        num_particles=500, kernel=RandomWalk(), num_mcmc_steps=3
    )
    with pytest.warns(DeprecationWarning, match="rejuvenation="):
        sir_by_name = SIRConfig(num_particles=500, rejuvenation_steps=2, rejuvenation_kernel="rmh")
    assert sir_by_name == SIRConfig(num_particles=500, rejuvenation_steps=2, rejuvenation=RandomWalk())
    old = infer("smc", jax.random.key(2), data, CONFIG, FEATURES, by_name)
    assert old.backend == "smc-rmh"


def test_sir_building_blocks_vmap_over_seeds_and_equal_the_convenience_function():
    """sir.algorithm's (init, step) are pure: vmapped over 4 seeds they give, seed by seed, what
    infer("sir", ...) gives for the same keys. Not bit for bit: the vmapped program rounds
    differently, which flips a rare MH accept decision, so almost all particles are equal."""
    from ard_pp.infer import sir
    from ard_pp.infer.common import padded

    data = padded(toy_data("joint"))
    settings = BACKENDS["sir-rejuvenated"]  # infer() below runs the program the backend test compiled
    keys = jax.random.split(jax.random.key(5), 4)
    split = jax.vmap(jax.random.split)(keys)  # what infer does: (init key, update key)
    init, step = sir.algorithm(CONFIG, settings)
    states = jax.vmap(init, in_axes=(0, None))(split[:, 0], data)
    assert not states.data_mask.any()  # the prior has seen nothing
    states, info = jax.jit(jax.vmap(step, in_axes=(0, 0, None)))(split[:, 1], states, data)
    assert states.z.shape == (4, settings.num_particles, 2) and info.resampled.shape == (4,)
    np.testing.assert_array_equal(states.data_mask, np.broadcast_to(data.mask, (4, len(data.mask))))
    for i in range(4):
        one = infer("sir", keys[i], toy_data("joint"), CONFIG, FEATURES, settings)
        seed_state = sir.SIRState(*(field[i] for field in states))
        posterior = sir.to_posterior(seed_state, CONFIG, FEATURES)
        assert posterior.num_observations == 3
        theta = posterior.log_reward_weights
        same = np.all(np.abs(theta - one.log_reward_weights) < 1e-4, axis=-1)
        assert np.mean(same) > 0.98, np.mean(same)
    # Different seeds give different particle sets.
    assert not np.allclose(states.z[0], states.z[1])

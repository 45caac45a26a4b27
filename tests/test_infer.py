"""Every backend against the exact posterior of a small problem, computed by brute force on a grid,
in independent and joint mode; plus SIR's sequential updates and bad input."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ard_pp import diagnostics
from ard_pp.infer import NUTSSettings, RWMSettings, SIRSettings, SMCSettings, infer
from ard_pp.model import ModelConfig, ObservationData, log_likelihood

CONFIG = ModelConfig(beta=1.0, prior_low=-3.0, prior_high=3.0, num_normalisers=5)
FEATURES = ("a", "b")
BACKENDS = {
    "sir": SIRSettings(num_particles=20_000),
    "sir-rejuvenated": SIRSettings(num_particles=4000, rejuvenation_steps=10),
    "sir-rejuvenated-rmh": SIRSettings(num_particles=4000, rejuvenation_steps=10, rejuvenation_kernel="rmh"),
    "smc": SMCSettings(),
    "smc-rmh": SMCSettings(num_particles=4000, kernel="rmh", num_mcmc_steps=10, final_mcmc_steps=0),
    "smc-waste-free": SMCSettings(num_particles=4000, waste_free_chain_length=8),
    "smc-hmc": SMCSettings(num_particles=4000, kernel="hmc"),
    "smc-imh": SMCSettings(num_particles=4000, kernel="imh", num_mcmc_steps=5),
    "mcmc": NUTSSettings(num_chains=4, num_warmup=300, num_draws=1500),
    "rwm": RWMSettings(num_chains=2, num_draws=20_000),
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
    settings = SIRSettings(num_particles=20_000)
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
    smc = infer("smc", jax.random.key(0), data, CONFIG, FEATURES, SMCSettings(num_particles=4000))
    assert float(posterior.info["log_evidence"]) == pytest.approx(float(smc.info["log_evidence"]), abs=0.1)


def test_sir_refuses_an_update_without_new_observations():
    data = toy_data("independent", 1)
    posterior = infer("sir", jax.random.key(0), data, CONFIG, FEATURES, SIRSettings(num_particles=1000))
    with pytest.raises(ValueError, match="no new observations"):
        infer("sir", jax.random.key(1), data, CONFIG, FEATURES, SIRSettings(num_particles=1000), previous=posterior)


def test_infer_rejects_bad_requests():
    data = toy_data("independent", 1)
    with pytest.raises(ValueError, match="unknown backend"):
        infer("vi", jax.random.key(0), data, CONFIG, FEATURES)
    with pytest.raises(ValueError, match="takes SMCSettings"):
        infer("smc", jax.random.key(0), data, CONFIG, FEATURES, SIRSettings())
    with pytest.raises(ValueError, match="names given for 3"):
        infer("smc", jax.random.key(0), data, CONFIG, ("a", "b", "c"))
    with pytest.raises(ValueError, match="kernel must be"):
        SMCSettings(kernel="mala")
    with pytest.raises(ValueError, match="rejuvenation_kernel must be"):
        SIRSettings(rejuvenation_kernel="hmc")
    with pytest.raises(ValueError, match="num_chains must be positive"):
        NUTSSettings(num_chains=0)

"""The default NUTS run (`NUTSConfig()`, nothing changed) against a brute-force reference on the
case of issue 15: the highway world after feature augmentation, 7 features, 3 observations,
K = 1000 normalisers.

Two simulated designers' data, with their references, live in tests/data/, made by

    python -m benchmarks.nuts_defaults_study --case-seed 2021 --mode joint \
        --build-data tests/data/nuts_augmented_highway_2021_joint.npz
    python -m benchmarks.nuts_defaults_study --case-seed 7 --mode independent \
        --build-data tests/data/nuts_augmented_highway_7_independent.npz

(proxies on T1 and T2 over the 6 base features, `speed_over` added, a third proxy on a random
devel environment; the reference is importance sampling from the box prior with 2^22 draws, weight
ESS 5·10^4 and 1.8·10^5). With the defaults of ard-pp <= 0.1 (4 chains × 1000 draws after 400
warm-up steps, target acceptance 0.8, no ESS target) runs on seeds 0-7 were up to 0.096 and 0.124
reference sd off, diverged up to 92 and 136 times, and had bulk ESS down to 212 and 305; the new
defaults were within 0.048 and 0.075 sd, with 0 and 1 divergent transitions in all
(benchmarks/results/nuts_defaults_study.json). A default run takes 10-25 s on 2 CPU cores, so seed
0 of each case runs by default and seeds 1-8 are marked slow.
"""

from pathlib import Path

import blackjax.diagnostics as bjd
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ard_pp import diagnostics
from ard_pp.infer import NUTSConfig, infer
from ard_pp.infer.mcmc import _bulk_ess
from ard_pp.model import ModelConfig, ObservationData, observation_log_likelihoods

CASES = ("2021_joint", "7_independent")
MODEL = ModelConfig(num_normalisers=1000)
TOLERANCE_SD = 0.1  # what a user may expect of a default run, in reference sd per feature


def load_case(name: str):
    with np.load(Path(__file__).parent / "data" / f"nuts_augmented_highway_{name}.npz") as saved:
        proxy = jnp.asarray(saved["proxy_features"])
        data = ObservationData(proxy, jnp.asarray(saved["normaliser_features"]), jnp.ones(proxy.shape[0]))
        features = tuple(str(f) for f in saved["features"])
        reference = {key: np.asarray(saved[f"reference_{key}"]) for key in ("mean", "sd", "weight_ess")}
    assert data.normaliser_features.shape == (3, 7, MODEL.num_normalisers) and features[-1] == "speed_over"
    return data, features, reference


@pytest.fixture(scope="module")
def cases():
    return {name: load_case(name) for name in CASES}


@pytest.mark.parametrize("name", CASES)
def test_the_stored_reference_is_the_posterior_of_the_stored_data(cases, name):
    """A fresh, smaller importance sample agrees with the stored one within its Monte Carlo error."""
    data, _, reference = cases[name]
    assert reference["weight_ess"] > 2e4
    theta = jax.random.uniform(jax.random.key(1), (2**18, 7), minval=MODEL.prior_low, maxval=MODEL.prior_high)
    log_weights = jax.jit(jax.vmap(lambda t: jnp.sum(observation_log_likelihoods(t, data, MODEL.beta))))(theta)
    weights = np.exp(np.asarray(log_weights, np.float64) - float(jnp.max(log_weights)))
    weights /= weights.sum()
    ess = 1 / np.sum(weights**2)
    mean = weights @ np.asarray(theta, np.float64)
    assert ess > 2000, ess
    np.testing.assert_array_less(np.abs(mean - reference["mean"]) / reference["sd"], 5 / np.sqrt(ess))


def check_default_run(case, seed: int) -> None:
    data, features, reference = case
    posterior = infer("mcmc", jax.random.key(seed), data, MODEL, features)  # the defaults
    mean_error = np.abs(posterior.mean() - reference["mean"]) / reference["sd"]
    sd_error = np.abs(posterior.sd() - reference["sd"]) / reference["sd"]
    assert mean_error.max() <= TOLERANCE_SD, dict(zip(features, mean_error.round(3)))
    assert sd_error.max() <= TOLERANCE_SD, dict(zip(features, sd_error.round(3)))
    # The run is as long as the defaults promise: the ESS target met (or the cap reached), and
    # next to no divergent transition (the old defaults: more than 2 in 15 of these 16 runs).
    settings = NUTSConfig()
    draws = posterior.log_reward_weights.shape[1]
    assert draws % settings.num_draws == 0 and draws <= settings.max_draws
    ess = np.min(diagnostics.ess_bulk(posterior))
    assert ess >= settings.min_ess * (1 - 1e-4) or draws + settings.num_draws > settings.max_draws, ess
    assert int(np.sum(posterior.info["diverging"])) <= 2


@pytest.mark.parametrize("name", CASES)
def test_the_default_nuts_run_is_within_a_tenth_of_a_reference_sd(cases, name):
    check_default_run(cases[name], seed=0)


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(1, 9))
@pytest.mark.parametrize("name", CASES)
def test_the_default_nuts_run_is_within_a_tenth_of_a_reference_sd_on_more_seeds(cases, name, seed):
    check_default_run(cases[name], seed)


# --- the run-until-ESS rule and the chain methods, on the 2-feature toy problem of test_infer ----


def toy():
    from tests.test_infer import CONFIG, FEATURES, toy_data

    return toy_data("joint"), CONFIG, FEATURES


def test_a_run_stops_at_the_first_block_whose_ess_reaches_min_ess():
    data, config, features = toy()
    settings = NUTSConfig(num_warmup=100, num_draws=50, min_ess=800.0, max_draws=2000)  # TOY_RUN below
    posterior = infer("mcmc", jax.random.key(3), data, config, features, settings)
    z = posterior.log_reward_weights
    num_blocks = z.shape[1] // settings.num_draws
    assert z.shape[1] == num_blocks * settings.num_draws and 1 < num_blocks < 40
    # Every run is a prefix of a longer one, so the shorter runs' ESS can be read off this one.
    # (`_bulk_ess` is BlackJAX's estimator, see below; BlackJAX's own compiles for every length.)
    ess = [float(np.min(_bulk_ess(z[:, : k * settings.num_draws]))) for k in range(1, num_blocks + 1)]
    assert ess[-1] >= settings.min_ess and all(value < settings.min_ess for value in ess[:-1]), ess
    assert float(np.min(diagnostics.ess_bulk(posterior))) == pytest.approx(ess[-1], rel=1e-4)


def test_the_stopping_rule_estimates_ess_as_blackjax_does():
    rng = np.random.default_rng(0)
    for num_chains, num_samples, rho in [(4, 1000, 0.9), (2, 333, 0.3), (1, 2001, -0.3)]:
        noise = rng.normal(size=(num_chains, num_samples, 3))
        draws = np.zeros_like(noise)
        for t in range(num_samples):  # AR(1) chains; the last feature skewed, ranks must not care
            draws[:, t] = noise[:, t] + (rho * draws[:, t - 1] if t else 0.0)
        draws[..., 2] = np.exp(draws[..., 2])
        # BlackJAX's estimator jitted: one program per shape (~1.7 s each) rather than one per
        # primitive and shape, as it runs eagerly (~5 s each).
        np.testing.assert_allclose(_bulk_ess(draws), jax.jit(bjd.ess_bulk)(draws), rtol=1e-4)
    np.testing.assert_array_equal(_bulk_ess(np.ones((4, 100, 2))), 0.0)


# The toy runs below warm up and draw as the one above (TOY_RUN), so all of them run the same two
# compiled functions (the stopping rule's fields are not part of what is compiled).
TOY_RUN = {"num_warmup": 100, "num_draws": 50}


def test_min_ess_zero_gives_one_block_and_an_unreachable_target_stops_at_the_cap():
    data, config, features = toy()
    fixed = NUTSConfig(**TOY_RUN, min_ess=0.0)
    assert infer("mcmc", jax.random.key(0), data, config, features, fixed).log_reward_weights.shape == (4, 50, 2)
    capped = NUTSConfig(**TOY_RUN, min_ess=1e9, max_draws=130)
    assert infer("mcmc", jax.random.key(0), data, config, features, capped).log_reward_weights.shape == (4, 100, 2)
    # num_draws above max_draws: one block, as asked.
    longer = NUTSConfig(**TOY_RUN, min_ess=1e9, max_draws=10)
    assert infer("mcmc", jax.random.key(0), data, config, features, longer).log_reward_weights.shape == (4, 50, 2)


def test_sequential_and_vectorized_chains_draw_the_same():
    data, config, features = toy()
    runs = [
        infer(
            "mcmc",
            jax.random.key(5),
            data,
            config,
            features,
            NUTSConfig(**TOY_RUN, min_ess=0.0, chain_method=method),
        )
        for method in ("sequential", "vectorized")
    ]
    # The same keys per chain: the draws differ only by float32 rounding (a chain given another
    # chain's key would be O(1) away).
    np.testing.assert_allclose(runs[0].log_reward_weights, runs[1].log_reward_weights, rtol=0, atol=1e-2)
    np.testing.assert_allclose(runs[0].info["step_size"], runs[1].info["step_size"], rtol=1e-3)


def test_nuts_settings_reject_bad_values():
    with pytest.raises(ValueError, match="min_ess must be >= 0"):
        NUTSConfig(min_ess=-1.0)
    with pytest.raises(ValueError, match="chain_method must be one of"):
        NUTSConfig(chain_method="parallel")
    with pytest.raises(ValueError, match="max_draws must be positive"):
        NUTSConfig(max_draws=0)

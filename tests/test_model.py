"""The observation model: its formula, the NumPyro program agreeing with the pure JAX density,
the prior's reparameterisation, and bad settings."""

import logging

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.special import logsumexp

from ard_pp.model import (
    ModelConfig,
    ObservationData,
    designer_model,
    log_likelihood,
    log_posterior,
    log_posterior_unconstrained,
    log_prior,
    numpyro_log_density,
    numpyro_potential_fn,
    observation_bucket,
    observation_log_likelihoods,
    pad_observations,
    to_log_weights,
    to_unconstrained,
)

CONFIG = ModelConfig(beta=0.7, prior_low=-3.0, prior_high=3.0, num_normalisers=4)


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(3)
    return ObservationData(
        proxy_features=jnp.asarray(rng.normal(size=(3, 2)), jnp.float32),
        normaliser_features=jnp.asarray(rng.normal(size=(3, 2, 4)), jnp.float32),  # (N, F, K)
        mask=jnp.ones(3),
    )


def test_likelihood_is_the_ird_formula_with_the_proxy_in_z(data):
    theta = np.array([0.3, -1.2])
    w = np.exp(theta)
    expected = 0.0
    for n in range(3):
        proxy = CONFIG.beta * np.asarray(data.proxy_features[n]) @ w
        normalisers = CONFIG.beta * np.asarray(data.normaliser_features[n]).T @ w
        expected += proxy - (logsumexp(np.append(normalisers, proxy)) - np.log(5))
    np.testing.assert_allclose(log_likelihood(jnp.asarray(theta), data, CONFIG.beta), expected, rtol=1e-5)


def _reference_log_likelihood(theta, data, beta):
    """The IRD formula in plain jnp (autodiff through a matrix product and logsumexp)."""
    w = jnp.exp(theta)
    proxy = beta * data.proxy_features @ w
    normalisers = beta * jnp.einsum("nfk,f->nk", data.normaliser_features, w)
    terms = jnp.concatenate([normalisers, proxy[:, None]], axis=1)
    log_z = jax.nn.logsumexp(terms, axis=1) - jnp.log(terms.shape[1])
    return jnp.sum(data.mask * (proxy - log_z))


def test_hand_written_gradient_equals_autodiff_of_the_formula(data):
    padded = data._replace(mask=jnp.array([1.0, 1.0, 0.0]))  # a padded row contributes nothing
    for theta in jax.random.uniform(jax.random.key(4), (5, 2), minval=-2.9, maxval=2.9):
        for d in (data, padded):
            value, gradient = jax.value_and_grad(log_likelihood)(theta, d, CONFIG.beta)
            expected_value, expected_gradient = jax.value_and_grad(_reference_log_likelihood)(theta, d, CONFIG.beta)
            np.testing.assert_allclose(value, expected_value, rtol=1e-5, atol=1e-5)
            np.testing.assert_allclose(gradient, expected_gradient, rtol=1e-4, atol=1e-5)
    # Under vmap (what the batched samplers do) too.
    thetas = jax.random.uniform(jax.random.key(5), (7, 2), minval=-2.9, maxval=2.9)
    batched = jax.vmap(jax.grad(log_likelihood), in_axes=(0, None, None))(thetas, data, CONFIG.beta)
    expected = jax.vmap(jax.grad(_reference_log_likelihood), in_axes=(0, None, None))(thetas, data, CONFIG.beta)
    np.testing.assert_allclose(batched, expected, rtol=1e-4, atol=1e-5)


def test_likelihood_is_bounded_by_log_k_plus_one(data):
    # The proxy's own term in Z caps each observation's log likelihood at log(K + 1).
    thetas = jax.random.uniform(jax.random.key(0), (200, 2), minval=-3, maxval=3)
    values = jax.vmap(lambda t: observation_log_likelihoods(t, data, CONFIG.beta))(thetas)
    assert np.all(np.asarray(values) <= np.log(5) + 1e-5)


def test_numpyro_model_agrees_with_the_pure_jax_density(data):
    for theta in jax.random.uniform(jax.random.key(1), (5, 2), minval=-2.9, maxval=2.9):
        np.testing.assert_allclose(
            numpyro_log_density(theta, data, CONFIG), log_posterior(theta, data, CONFIG), rtol=1e-5, atol=1e-5
        )


def test_numpyro_potential_is_our_unconstrained_density(data):
    potential_fn, postprocess_fn = numpyro_potential_fn(data, CONFIG)
    for z in jax.random.normal(jax.random.key(2), (5, 2)) * 2:
        np.testing.assert_allclose(
            -potential_fn({"log_weights": z}), log_posterior_unconstrained(z, data, CONFIG), rtol=1e-5, atol=1e-5
        )
        np.testing.assert_allclose(
            postprocess_fn({"log_weights": z})["log_weights"], to_log_weights(z, CONFIG), rtol=1e-5
        )


def test_model_is_a_plain_numpyro_program(data):
    from numpyro.handlers import seed, trace

    sites = trace(seed(designer_model, 0)).get_trace(data, CONFIG)
    assert sites["log_weights"]["value"].shape == (2,)
    assert sites["designer"]["type"] == "sample"  # numpyro.factor is an observed pseudo-site


def test_box_prior_and_its_reparameterisation():
    assert float(log_prior(jnp.array([0.0, 2.9]), CONFIG)) == pytest.approx(-2 * np.log(6.0))
    assert float(log_prior(jnp.array([0.0, 3.1]), CONFIG)) == -np.inf
    theta = jnp.array([-2.5, 0.0, 2.5])
    np.testing.assert_allclose(to_log_weights(to_unconstrained(theta, CONFIG), CONFIG), theta, atol=1e-5)


def test_padding_changes_nothing(data):
    theta = jnp.array([0.5, 0.1])
    padded = pad_observations(data, 8)
    assert padded.proxy_features.shape == (8, 2) and padded.num_observations == 3
    np.testing.assert_allclose(log_likelihood(theta, padded, 0.7), log_likelihood(theta, data, 0.7), rtol=1e-6)
    assert [observation_bucket(n) for n in (1, 4, 5, 9, 17)] == [4, 4, 8, 12, 20]


def test_padding_concrete_data_compiles_nothing_and_traced_data_pads_alike(data, caplog):
    """A design round pads its data to the bucket on the host: a new (observations, bucket) shape
    compiled its own concatenate and zeros before (tens of ms a round in a service)."""
    # Two observations padded to 12: a shape no other test makes.
    odd = ObservationData(data.proxy_features[:2] + 0.5, data.normaliser_features[:2], data.mask[:2])
    with caplog.at_level(logging.WARNING, logger="jax"), jax.log_compiles(True):
        padded = pad_observations(odd, 12)
    assert not [r for r in caplog.records if "Compiling" in r.getMessage()], [r.getMessage() for r in caplog.records]
    traced = jax.jit(lambda d: pad_observations(d, 12))(odd)
    for host, device in zip(padded, traced):
        np.testing.assert_array_equal(np.asarray(host), np.asarray(device))
    assert padded.num_observations == 2 and np.all(np.asarray(padded.proxy_features[2:]) == 0)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"beta": 0.0}, "beta must be a positive"),
        ({"beta": -1.0}, "beta must be a positive"),
        ({"beta": float("nan")}, "beta must be a positive"),
        ({"prior_low": 2.0, "prior_high": 1.0}, "low < high"),
        ({"num_normalisers": 0}, "num_normalisers"),
        ({"mode": "together"}, "mode must be"),
    ],
)
def test_bad_model_settings(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ModelConfig(**kwargs)

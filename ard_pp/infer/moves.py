"""Moves shared by the particle backends (SMC's inner kernel, SIR's rejuvenation): particles that
carry their log likelihood, and independent Metropolis-Hastings from a product of per-feature
histograms of the particles.
"""

from __future__ import annotations

from typing import NamedTuple

import blackjax
import jax
import jax.numpy as jnp
import numpy as np


class Particle(NamedTuple):
    """A particle that carries its log likelihood ℓ(z): tempering, the chains' initial states and
    reweighting look it up, so only the proposals evaluate the likelihood (with two moves per
    tempering step that is 2 evaluations per particle instead of 5). Proposals always compute ℓ
    of the point they propose, so the cache is exact."""

    z: jax.Array  # (F,)
    log_likelihood: jax.Array  # ()


# The histogram proposal: bins equal in u = σ(z) = (θ − low)/(high − low), so within a bin θ is
# uniform like the prior's, and the density of z is B·p_{f,b}·σ(z)σ(−z) per feature.

_EDGE = 1e-6  # keep u off 0 and 1, where z would be infinite


def check_histogram_settings(num_bins: int, floor: float) -> None:
    """Clear errors for the histogram proposal's settings (shared by SMC and SIR)."""
    if not num_bins > 0:
        raise ValueError(f"histogram_bins must be positive, got {num_bins}")
    if not 0 < floor <= 1:
        raise ValueError(f"histogram_floor must be in (0, 1], got {floor}")


def _bin_of(z: jax.Array, num_bins: int) -> jax.Array:
    return jnp.clip(jnp.floor(jax.nn.sigmoid(z) * num_bins).astype(jnp.int32), 0, num_bins - 1)


def histogram_fit(z: jax.Array, weights: jax.Array, num_bins: int, floor: float) -> jax.Array:
    """Log bin probabilities (F, B) of weighted particles z (N, F), mixed with the uniform prior."""
    counts = jax.vmap(lambda bins: jnp.zeros(num_bins).at[bins].add(weights), in_axes=1)(_bin_of(z, num_bins))
    probabilities = (1 - floor) * counts / jnp.sum(counts, axis=1, keepdims=True) + floor / num_bins
    return jnp.log(probabilities)


def histogram_sample(rng_key: jax.Array, log_bin_probabilities: jax.Array) -> jax.Array:
    """One draw z (F,) from the product of the features' histograms."""
    num_features, num_bins = log_bin_probabilities.shape
    key_bin, key_within = jax.random.split(rng_key)
    bins = jax.random.categorical(key_bin, log_bin_probabilities)  # (F,)
    within = jax.random.uniform(key_within, (num_features,), minval=_EDGE, maxval=1 - _EDGE)
    unit = (bins + within) / num_bins
    return jnp.log(unit) - jnp.log1p(-unit)


def histogram_log_density(z: jax.Array, log_bin_probabilities: jax.Array) -> jax.Array:
    """Log density () of z (F,) under `histogram_sample`."""
    num_bins = log_bin_probabilities.shape[1]
    chosen = jnp.take_along_axis(log_bin_probabilities, _bin_of(z, num_bins)[:, None], axis=1)[:, 0]
    return jnp.sum(np.log(num_bins) + chosen + jax.nn.log_sigmoid(z) + jax.nn.log_sigmoid(-z))


def histogram_imh(num_bins: int, floor: float, with_likelihood):
    """Independent MH moves from Π_f h_f, h_f a histogram of feature f's particles on the prior box,
    on `Particle`s: (step(key, state, logdensity_fn, log_bin_probabilities), init, parameters(z, w))."""
    imh_kernel = blackjax.irmh.build_kernel()

    def step(rng_key, state, logdensity_fn, log_bin_probabilities):
        def propose(key):
            return with_likelihood(histogram_sample(key, log_bin_probabilities))

        def proposal_logdensity(from_state, to_state):
            return histogram_log_density(to_state.position.z, log_bin_probabilities)

        return imh_kernel(rng_key, state, logdensity_fn, propose, proposal_logdensity)

    def parameters(z, weights):
        log_bin_probabilities = histogram_fit(z, weights, num_bins, floor)
        return {"log_bin_probabilities": log_bin_probabilities}

    return step, blackjax.irmh.init, parameters

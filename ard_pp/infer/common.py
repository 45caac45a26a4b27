"""Pieces the backends share: padding the data to a static bucket, prior draws in z-space."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ard_pp.model import ModelConfig, ObservationData, observation_bucket, pad_observations


def padded(data: ObservationData) -> ObservationData:
    """`data` padded to its observation bucket, so updates reuse compiled code."""
    return pad_observations(data, observation_bucket(data.proxy_features.shape[0]))


def prior_draws_unconstrained(rng_key: jax.Array, num: int, num_features: int) -> jax.Array:
    """Draws (num, F) of z whose θ = low + (high − low)σ(z) follows the box prior (z ~ Logistic)."""
    return jax.random.logistic(rng_key, (num, num_features))


def rmh_scale(z: jax.Array, probabilities: jax.Array | None = None) -> jax.Array:
    """The random-walk step (F,) for particles z (N, F): 2.38/√F times their (weighted) sd."""
    if probabilities is None:
        probabilities = jnp.full(z.shape[0], 1.0 / z.shape[0])
    mean = probabilities @ z
    sd = jnp.sqrt(probabilities @ (z - mean) ** 2)
    return 2.38 / np.sqrt(z.shape[1]) * jnp.maximum(sd, 1e-3)


def check_positive(name: str, value: float | int) -> None:
    if not value > 0:
        raise ValueError(f"{name} must be positive, got {value}")


__all__ = ["ModelConfig", "padded", "prior_draws_unconstrained", "rmh_scale", "check_positive"]

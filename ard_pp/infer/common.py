"""Pieces the backends share: padding the data to a static bucket, prior draws in z-space."""

from __future__ import annotations

import jax

from ard_pp.model import ModelConfig, ObservationData, observation_bucket, pad_observations


def padded(data: ObservationData) -> ObservationData:
    """`data` padded to its observation bucket, so updates reuse compiled code."""
    return pad_observations(data, observation_bucket(data.proxy_features.shape[0]))


def prior_draws_unconstrained(rng_key: jax.Array, num: int, num_features: int) -> jax.Array:
    """Draws (num, F) of z whose θ = low + (high − low)σ(z) follows the box prior (z ~ Logistic)."""
    return jax.random.logistic(rng_key, (num, num_features))


def check_positive(name: str, value: float | int) -> None:
    if not value > 0:
        raise ValueError(f"{name} must be positive, got {value}")


__all__ = ["ModelConfig", "padded", "prior_draws_unconstrained", "check_positive"]

"""Pieces the backends share: the kernel API's `Algorithm` pair, padding the data to a static
bucket, prior draws in z-space."""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax

from ard_pp.errors import InvalidInputError
from ard_pp.model import ModelConfig, ObservationData, observation_bucket, pad_observations


class Algorithm[StateT, InfoT](NamedTuple):
    """A backend's pure (init, step) pair, BlackJAX-style: key first, no hidden jit.

    Attributes:
      init: `init(rng_key, data) -> state`.
      step: `step(rng_key, state, data) -> (state, info)`, with what that step did in `info`.

    `data` is the padded `ObservationData` (`padded`): every observation so far.
    """

    init: Callable[[jax.Array, ObservationData], StateT]
    step: Callable[[jax.Array, StateT, ObservationData], tuple[StateT, InfoT]]


def padded(data: ObservationData) -> ObservationData:
    """`data` padded to its observation bucket, so updates reuse compiled code."""
    return pad_observations(data, observation_bucket(data.proxy_features.shape[0]))


def prior_draws_unconstrained(rng_key: jax.Array, num: int, num_features: int) -> jax.Array:
    """Draws (num, F) of z whose θ = low + (high − low)σ(z) follows the box prior (z ~ Logistic)."""
    return jax.random.logistic(rng_key, (num, num_features))


def check_positive(name: str, value: float | int) -> None:
    """InvalidInputError (a ValueError, at `name`) unless `value` > 0."""
    if not value > 0:
        raise InvalidInputError(f"{name} must be positive, got {value}", name)


__all__ = ["Algorithm", "ModelConfig", "padded", "prior_draws_unconstrained", "check_positive"]

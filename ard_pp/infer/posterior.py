"""The one posterior type every backend returns, and what can be read off it."""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import NamedTuple

import jax
import numpy as np
from scipy.special import logsumexp


class _PosteriorFields(NamedTuple):
    log_reward_weights: np.ndarray
    log_importance_weights: np.ndarray
    backend: str
    features: tuple[str, ...]
    num_observations: int
    info: dict[str, np.ndarray]


# Names of ard-pp <= 0.1 that will go in the next release: old name -> new name.
DEPRECATED_FIELDS = {"log_weights": "log_reward_weights", "log_particle_weights": "log_importance_weights"}


def _warn_renamed(old: str) -> None:
    warnings.warn(
        f"Posterior.{old} is deprecated and will be removed in the next release; "
        f"use Posterior.{DEPRECATED_FIELDS[old]}",
        DeprecationWarning,
        stacklevel=3,
    )


class Posterior(_PosteriorFields):
    """Weighted draws of θ = log w (log reward weights).

    Attributes:
      log_reward_weights: draws of θ (C, S, F): C chains (1 for particle methods) of S draws.
      log_importance_weights: normalised log importance weights (C, S) of the draws (uniform for MCMC).
      backend: the backend's name.
      features: the feature names along the last axis.
      num_observations: how many observations this posterior conditions on.
      info: per-backend diagnostics as arrays (acceptance rates, divergences, tempering steps,
        log evidence, ...).

    The names of earlier releases, `log_weights` and `log_particle_weights`, still work (as
    attributes and keyword arguments) with a DeprecationWarning.
    """

    __slots__ = ()

    def __new__(
        cls,
        log_reward_weights: np.ndarray | None = None,
        log_importance_weights: np.ndarray | None = None,
        backend: str = "",
        features: tuple[str, ...] = (),
        num_observations: int = 0,
        info: dict[str, np.ndarray] | None = None,
        **renamed: np.ndarray,
    ) -> Posterior:
        for old, value in renamed.items():
            if old not in DEPRECATED_FIELDS:
                raise TypeError(f"Posterior() got an unexpected keyword argument {old!r}")
            _warn_renamed(old)
            if DEPRECATED_FIELDS[old] == "log_reward_weights":
                log_reward_weights = value
            else:
                log_importance_weights = value
        if log_reward_weights is None or log_importance_weights is None:
            raise TypeError("Posterior() needs log_reward_weights and log_importance_weights")
        return super().__new__(
            cls, log_reward_weights, log_importance_weights, backend, tuple(features), num_observations, info or {}
        )

    @property
    def log_weights(self) -> np.ndarray:
        """Deprecated name of `log_reward_weights`."""
        _warn_renamed("log_weights")
        return self.log_reward_weights

    @property
    def log_particle_weights(self) -> np.ndarray:
        """Deprecated name of `log_importance_weights`."""
        _warn_renamed("log_particle_weights")
        return self.log_importance_weights

    @property
    def num_chains(self) -> int:
        return int(self.log_reward_weights.shape[0])

    @property
    def num_draws(self) -> int:
        return int(self.log_reward_weights.shape[0] * self.log_reward_weights.shape[1])

    def flat(self) -> tuple[np.ndarray, np.ndarray]:
        """(draws (C·S, F), normalised probabilities (C·S,))."""
        draws = self.log_reward_weights.reshape(-1, self.log_reward_weights.shape[-1])
        log_p = self.log_importance_weights.reshape(-1)
        return draws, np.exp(log_p - logsumexp(log_p))

    def mean(self) -> np.ndarray:
        """Posterior mean of θ (F,)."""
        draws, p = self.flat()
        mean: np.ndarray = p @ draws
        return mean

    def sd(self) -> np.ndarray:
        """Posterior standard deviation of θ (F,)."""
        draws, p = self.flat()
        centred = draws - p @ draws
        sd: np.ndarray = np.sqrt(p @ centred**2)
        return sd

    def quantiles(self, probabilities: Sequence[float] | np.ndarray) -> np.ndarray:
        """Weighted quantiles of θ (len(probabilities), F)."""
        draws, p = self.flat()
        out = []
        for f in range(draws.shape[1]):
            order = np.argsort(draws[:, f])
            cumulative = np.cumsum(p[order])
            cumulative /= cumulative[-1]
            out.append(np.interp(probabilities, cumulative - p[order] / 2, draws[order, f]))
        return np.array(out).T

    def weight_ess(self) -> float:
        """Kish's effective sample size of the importance weights, 1 / Σ p²."""
        _, p = self.flat()
        return float(1.0 / np.sum(p**2))

    def resample(self, rng_key: jax.Array, num_samples: int) -> np.ndarray:
        """Equal-weight draws (num_samples, F) by systematic resampling (BlackJAX)."""
        from blackjax.smc.resampling import systematic

        draws, p = self.flat()
        index = systematic(rng_key, jax.numpy.asarray(p), num_samples)
        return draws[np.asarray(index)]

"""The one posterior type every backend returns, and what can be read off it."""

from __future__ import annotations

from typing import NamedTuple

import jax
import numpy as np
from scipy.special import logsumexp


class Posterior(NamedTuple):
    """Weighted draws of θ = log w.

    Attributes:
      log_weights: draws of θ (C, S, F): C chains (1 for particle methods) of S draws.
      log_particle_weights: normalised log importance weights (C, S) over all C·S draws
        (uniform for MCMC).
      backend: the backend's name.
      features: the feature names along the last axis.
      num_observations: how many observations this posterior conditions on.
      info: per-backend diagnostics as arrays (acceptance rates, divergences, tempering steps,
        log evidence, ...).
    """

    log_weights: np.ndarray
    log_particle_weights: np.ndarray
    backend: str
    features: tuple[str, ...]
    num_observations: int
    info: dict[str, np.ndarray]

    @property
    def num_chains(self) -> int:
        return self.log_weights.shape[0]

    @property
    def num_draws(self) -> int:
        return self.log_weights.shape[0] * self.log_weights.shape[1]

    def flat(self) -> tuple[np.ndarray, np.ndarray]:
        """(draws (C·S, F), normalised probabilities (C·S,))."""
        draws = self.log_weights.reshape(-1, self.log_weights.shape[-1])
        log_p = self.log_particle_weights.reshape(-1)
        return draws, np.exp(log_p - logsumexp(log_p))

    def mean(self) -> np.ndarray:
        """Posterior mean of θ (F,)."""
        draws, p = self.flat()
        return p @ draws

    def sd(self) -> np.ndarray:
        """Posterior standard deviation of θ (F,)."""
        draws, p = self.flat()
        centred = draws - p @ draws
        return np.sqrt(p @ centred**2)

    def quantiles(self, probabilities) -> np.ndarray:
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

"""The designer observation model (Inverse Reward Design; docs/model.md), written once.

An observation is a proxy weight vector w̃ together with the environments 𝓜 it was tuned on.
Given the feature sums of planned trajectories, the likelihood is linear algebra in w:

    log P(w̃ | w, 𝓜) = β w·φ̄(w̃) − log Z(w),
    Z(w) ≈ (1/(K+1)) [Σ_k exp(β w·φ̄(ŵ_k)) + exp(β w·φ̄(w̃))],

where φ̄(v) is the mean over M ∈ 𝓜 of the feature sums of v's plan on M, and ŵ_1..K are fixed
prior samples (the normalisers), each planned once per environment. Inference runs over
θ = log w with a box prior θ_f ~ Uniform(low, high).

With `ModelConfig.beta_prior` set, β is not fixed but integrated out over a prior on a fixed
log-spaced grid β_1..G: log p(data | w) = logsumexp_g [log p(β_g) + Σ_n log P(w̃_n | w, 𝓜_n, β_g)]
(`model_log_likelihood`); the planning is the same for every β, so this costs G reductions.

`ObservationData` holds the reduced arrays; `log_prior`, `model_log_likelihood` and `log_posterior`
are the pure JAX densities BlackJAX uses; `designer_model` is the same model for NumPyro. Samplers move
in an unconstrained space z with θ = low + (high − low)·sigmoid(z) (`to_log_weights`), whose
prior density is smooth, so HMC never meets the box's walls.
"""

from __future__ import annotations

import numbers
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import numpyro
import numpyro.distributions as dist

from ard_pp.errors import InvalidInputError

BETA_PRIOR_SHAPES = ("log-uniform", "log-normal")


def _real(value: object) -> bool:
    """A real number that is not a boolean (Python's or NumPy's)."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


@dataclass(frozen=True)
class BetaPrior:
    """A prior on the designer's rationality β, on a fixed log-spaced grid up to the assumed β (by
    default) or beyond it.

    The grid is β_g = ModelConfig.beta · 10^x_g, x_g = linspace(−decades, decades_above, num_points).

    Attributes:
      decades: how far below the assumed β the grid reaches, in decades (> 0): 2 reaches 0.01x.
      num_points: G, the grid's size (>= 2); the likelihood costs G fixed-β reductions.
      shape: "log-uniform" (equal prior mass on every grid point) or "log-normal" (mass ∝
        exp(−x_g² / (2 log10_sd²)), centred on the assumed β).
      log10_sd: the log-normal's sd in decades (> 0); unused by the log-uniform.
      decades_above: how far above the assumed β the grid reaches, in decades, in [0, 10]. The
        default 0 makes the assumed β a ceiling: the designer may be less rational than assumed,
        never more. Only βw enters the likelihood, so β is told apart from the scale of w by the
        box prior alone, and a sharp designer's data pull β past its true value and narrow the
        posterior in the wrong place (docs/model.md, "The designer's rationality"); with the
        ceiling, in the calibration study on Lavaland and the highway, the intervals covered w* at
        least as often as with β fixed. `decades_above=decades` is the symmetric grid. With the
        ceiling the log-normal shape is a half-normal peaked at the assumed β.
    """

    decades: float = 2.0
    num_points: int = 9
    shape: str = "log-uniform"
    log10_sd: float = 1.0
    decades_above: float = 0.0

    def __post_init__(self) -> None:
        if not (_real(self.decades) and np.isfinite(self.decades) and 0 < self.decades <= 10):
            raise InvalidInputError(f"decades must be in (0, 10], got {self.decades!r}", "beta_prior.decades")
        above = self.decades_above
        if not (_real(above) and np.isfinite(above) and 0 <= above <= 10):
            raise InvalidInputError(f"decades_above must be in [0, 10], got {above!r}", "beta_prior.decades_above")
        if isinstance(self.num_points, bool) or not isinstance(self.num_points, int) or not 2 <= self.num_points <= 101:
            raise InvalidInputError(
                f"num_points must be an integer in [2, 101], got {self.num_points!r}", "beta_prior.num_points"
            )
        if self.shape not in BETA_PRIOR_SHAPES:
            raise InvalidInputError(f"shape must be one of {BETA_PRIOR_SHAPES}, got {self.shape!r}", "beta_prior.shape")
        if not (np.isfinite(self.log10_sd) and self.log10_sd > 0):
            raise InvalidInputError(
                f"log10_sd must be a positive finite number, got {self.log10_sd}", "beta_prior.log10_sd"
            )

    def exponents(self) -> np.ndarray:
        """x_g (G,): the grid's decades relative to the assumed β."""
        return np.linspace(-self.decades, self.decades_above, self.num_points)

    def __setstate__(self, state: dict[str, object]) -> None:
        # A prior pickled before decades_above existed (a service snapshot) had the symmetric grid.
        object.__setattr__(self, "__dict__", {"decades_above": state.get("decades", 2.0), **state})

    def log_probabilities(self) -> np.ndarray:
        """log p(β_g) (G,), normalised over the grid."""
        x = self.exponents()
        logits = np.zeros_like(x) if self.shape == "log-uniform" else -0.5 * (x / self.log10_sd) ** 2
        result: np.ndarray = logits - np.logaddexp.reduce(logits)
        return result


@dataclass(frozen=True)
class ModelConfig:
    """Static settings of the observation model.

    Attributes:
      beta: the designer's rationality β (> 0).
      prior_low, prior_high: the box prior on log weights.
      num_normalisers: K, prior samples used in the normaliser Z(w).
      mode: "independent" (a proxy is evidence about its newest environment only) or "joint"
        (about every environment so far).
      beta_prior: None (β fixed at `beta`, the default) or a `BetaPrior`: β integrated out over
        a grid below (by default up to) `beta` (docs/model.md, "The designer's rationality").
    """

    beta: float = 0.1
    prior_low: float = -15.0
    prior_high: float = 15.0
    num_normalisers: int = 3000
    mode: str = "independent"
    beta_prior: BetaPrior | None = None

    def __post_init__(self) -> None:
        if not (np.isfinite(self.beta) and self.beta > 0):
            raise ValueError(f"beta must be a positive finite number, got {self.beta}")
        if not (np.isfinite(self.prior_low) and np.isfinite(self.prior_high) and self.prior_low < self.prior_high):
            raise ValueError(f"prior bounds must be finite with low < high, got ({self.prior_low}, {self.prior_high})")
        if self.num_normalisers < 1:
            raise ValueError(f"num_normalisers must be >= 1, got {self.num_normalisers}")
        if self.mode not in ("independent", "joint"):
            raise ValueError(f"mode must be 'independent' or 'joint', got {self.mode!r}")
        if self.beta_prior is not None and not isinstance(self.beta_prior, BetaPrior):
            raise InvalidInputError(
                f"beta_prior must be None or a BetaPrior, got {type(self.beta_prior).__name__}", "beta_prior"
            )

    def beta_grid(self) -> tuple[np.ndarray, np.ndarray]:
        """(β_g (G,), log p(β_g) (G,)): the grid β is integrated over; ((beta,), (0,)) when fixed."""
        if self.beta_prior is None:
            return np.array([self.beta]), np.zeros(1)
        return self.beta * 10.0 ** self.beta_prior.exponents(), self.beta_prior.log_probabilities()


class ObservationData(NamedTuple):
    """Every observation reduced to what the likelihood needs.

    Attributes:
      proxy_features: φ̄(w̃_n) (N, F), the proxy's mean feature sums over its environment set.
      normaliser_features: φ̄(ŵ_k) on observation n's environment set, feature-major (N, F, K): the
        likelihood streams over the K normalisers of one feature at a time.
      mask: (N,) 1.0 for a real observation, 0.0 for padding (fixed shapes avoid recompiles).
    """

    proxy_features: jax.Array
    normaliser_features: jax.Array
    mask: jax.Array

    @property
    def num_observations(self) -> int:
        return int(np.sum(np.asarray(self.mask)))


def pad_observations(data: ObservationData, size: int) -> ObservationData:
    """`data` padded with masked-out rows to `size` observations (a static bucket)."""
    extra = size - data.proxy_features.shape[0]
    if extra < 0:
        raise ValueError(f"cannot pad {data.proxy_features.shape[0]} observations to {size}")
    if extra == 0:
        return data

    def pad(x: jax.Array) -> jax.Array:
        if isinstance(x, jax.core.Tracer):
            return jnp.concatenate([x, jnp.zeros((extra,) + x.shape[1:], x.dtype)])
        # Concrete data is padded on the host and put on the device as it is (jax.device_put
        # compiles nothing; jnp.asarray compiles a copy per shape): as JAX operations each new
        # (observations, bucket) shape compiled its own concatenate and zeros, tens of ms a round.
        host = np.asarray(x)
        padded: jax.Array = jax.device_put(np.concatenate([host, np.zeros((extra,) + host.shape[1:], host.dtype)]))
        return padded

    return ObservationData(pad(data.proxy_features), pad(data.normaliser_features), pad(data.mask))


def observation_bucket(num_observations: int) -> int:
    """The padded observation count for `num_observations`: the next multiple of 4.

    Padded rows cost as much as real ones in every likelihood evaluation, so the buckets stay
    fine; each new bucket compiles the samplers once.
    """
    return 4 * max(1, -(-num_observations // 4))


# --- the box prior and its unconstrained parameterisation ---------------------------------------


def to_log_weights(z: jax.Array, config: ModelConfig) -> jax.Array:
    """Unconstrained z (…, F) -> log weights θ in the prior box."""
    return config.prior_low + (config.prior_high - config.prior_low) * jax.nn.sigmoid(z)


def to_unconstrained(log_weights: jax.Array, config: ModelConfig) -> jax.Array:
    """Log weights θ (…, F) strictly inside the box -> unconstrained z."""
    unit = (log_weights - config.prior_low) / (config.prior_high - config.prior_low)
    unit = jnp.clip(unit, 1e-6, 1 - 1e-6)  # float32 draws can sit on the box's edge
    return jnp.log(unit) - jnp.log1p(-unit)


def log_prior(log_weights: jax.Array, config: ModelConfig) -> jax.Array:
    """Log density () of θ (F,) under the box prior: −F log(high − low) inside, −inf outside."""
    inside = jnp.all((log_weights >= config.prior_low) & (log_weights <= config.prior_high))
    value = -log_weights.shape[-1] * jnp.log(config.prior_high - config.prior_low)
    return jnp.where(inside, value, -jnp.inf)


def log_prior_unconstrained(z: jax.Array, config: ModelConfig) -> jax.Array:
    """Log density () of z (F,): the box prior pushed through the logistic map (with its Jacobian)."""
    # θ = low + (high − low) σ(z): log|dθ/dz| = log(high − low) + log σ(z) + log σ(−z); the
    # log(high − low) terms cancel against the uniform density.
    return jnp.sum(jax.nn.log_sigmoid(z) + jax.nn.log_sigmoid(-z))


def sample_prior(rng_key: jax.Array, num_samples: int, num_features: int, config: ModelConfig) -> jax.Array:
    """Draws (num_samples, F) of θ from the box prior."""
    return jax.random.uniform(rng_key, (num_samples, num_features), minval=config.prior_low, maxval=config.prior_high)


# --- the likelihood ------------------------------------------------------------------------------


# What the forward pass keeps for the gradient: proxy features (N, F), normaliser features
# (N, F, K), normaliser terms (N, K), proxy term (N,), total (N,).
_Residuals = tuple[jax.Array, jax.Array, jax.Array, jax.Array, jax.Array]


@jax.custom_vjp
def _log_normalised_rewards(
    scaled_weights: jax.Array, proxy_features: jax.Array, normaliser_features: jax.Array
) -> jax.Array:
    """β w·φ̄(w̃) − log Z(w) per observation (N,), from scaled weights βw (F,).

    Written as F fused multiply-adds over contiguous K-vectors followed by the exponentials, so
    XLA streams over each observation's normalisers once (a generic matrix-vector product with
    F = 6 plus a separate logsumexp was 5-15x slower), with a hand-written gradient that makes
    one more pass for Σ_k softmax_k φ̄(ŵ_k).
    """
    value, _ = _log_normalised_rewards_forward(scaled_weights, proxy_features, normaliser_features)
    return value


def _log_normalised_rewards_forward(
    scaled_weights: jax.Array, proxy_features: jax.Array, normaliser_features: jax.Array
) -> tuple[jax.Array, _Residuals]:
    num_features, num_normalisers = normaliser_features.shape[1], normaliser_features.shape[2]
    proxy_reward = proxy_features @ scaled_weights  # (N,)
    rewards = sum(normaliser_features[:, f, :] * scaled_weights[f] for f in range(num_features))  # (N, K)
    # The observed proxy's own term is part of Z (the paper's choice).
    peak = jnp.maximum(jnp.max(rewards, axis=1), proxy_reward)
    normaliser_terms = jnp.exp(rewards - peak[:, None])  # (N, K)
    proxy_term = jnp.exp(proxy_reward - peak)
    total = jnp.sum(normaliser_terms, axis=1) + proxy_term
    value = proxy_reward - (peak + jnp.log(total) - jnp.log(num_normalisers + 1.0))
    return value, (proxy_features, normaliser_features, normaliser_terms, proxy_term, total)


def _log_normalised_rewards_backward(residuals: _Residuals, cotangent: jax.Array) -> tuple[jax.Array, None, None]:
    proxy_features, normaliser_features, normaliser_terms, proxy_term, total = residuals
    # ∂/∂(βw) of the value: φ̄(w̃) − E_softmax[φ̄], the expectation over the K + 1 terms of Z
    # (a batched matrix-vector product here measured 2-5x faster than F separate reductions).
    expected = jnp.einsum("nk,nfk->nf", normaliser_terms, normaliser_features)  # (N, F)
    expected = (expected + proxy_term[:, None] * proxy_features) / total[:, None]
    gradient = jnp.sum(cotangent[:, None] * (proxy_features - expected), axis=0)
    return gradient, None, None


_log_normalised_rewards.defvjp(_log_normalised_rewards_forward, _log_normalised_rewards_backward)


def observation_log_likelihoods(log_weights: jax.Array, data: ObservationData, beta: float | jax.Array) -> jax.Array:
    """Per-observation IRD log likelihoods (N,) of θ (F,); padded rows give 0."""
    scaled_weights = beta * jnp.exp(log_weights)
    return data.mask * _log_normalised_rewards(scaled_weights, data.proxy_features, data.normaliser_features)


def log_likelihood(log_weights: jax.Array, data: ObservationData, beta: float | jax.Array) -> jax.Array:
    """Total IRD log likelihood () of θ (F,) over every observation at a fixed β."""
    return jnp.sum(observation_log_likelihoods(log_weights, data, beta))


def beta_log_likelihoods(log_weights: jax.Array, data: ObservationData, config: ModelConfig) -> jax.Array:
    """Σ_n log P(w̃_n | w, 𝓜_n, β_g) (G,) of θ (F,) at every β_g of `config.beta_grid()`."""
    betas, _ = config.beta_grid()
    per_beta: jax.Array = jax.vmap(lambda beta: log_likelihood(log_weights, data, beta))(
        jnp.asarray(betas, jnp.float32)
    )
    return per_beta


def model_log_likelihood(log_weights: jax.Array, data: ObservationData, config: ModelConfig) -> jax.Array:
    """log p(data | θ) () of θ (F,): the IRD likelihood at the fixed β, or with β integrated out
    over `config.beta_prior`'s grid: logsumexp_g [log p(β_g) + Σ_n log P(w̃_n | w, 𝓜_n, β_g)]."""
    if config.beta_prior is None:
        return log_likelihood(log_weights, data, config.beta)
    _, log_probabilities = config.beta_grid()
    return jax.nn.logsumexp(
        jnp.asarray(log_probabilities, jnp.float32) + beta_log_likelihoods(log_weights, data, config)
    )


def with_mask(data: ObservationData, mask: jax.Array) -> ObservationData:
    """`data` conditioned on the rows `mask` (N,) marks (and `data.mask` allows)."""
    return data._replace(mask=data.mask * mask)


def beta_posterior(
    log_weights: jax.Array, log_importance_weights: jax.Array, data: ObservationData, config: ModelConfig
) -> jax.Array:
    """p(β_g | data) (G,) from weighted draws of θ (S, F) with normalised log weights (S,).

    p(β_g | data) = Σ_s π_s p(β_g | θ_s, data), p(β_g | θ, data) ∝ p(β_g) Π_n P(w̃_n | w, β_g): the
    posterior over the grid given each draw, averaged over the draws.
    """
    _, log_probabilities = config.beta_grid()
    joint = jnp.asarray(log_probabilities, jnp.float32) + jax.vmap(
        lambda theta: beta_log_likelihoods(theta, data, config)
    )(log_weights)  # (S, G)
    conditional = jax.nn.softmax(joint, axis=-1)
    result: jax.Array = jnp.sum(jnp.exp(log_importance_weights)[:, None] * conditional, axis=0)
    return result


def log_posterior(log_weights: jax.Array, data: ObservationData, config: ModelConfig) -> jax.Array:
    """Unnormalised log posterior () of θ (F,)."""
    return log_prior(log_weights, config) + model_log_likelihood(log_weights, data, config)


def log_posterior_unconstrained(z: jax.Array, data: ObservationData, config: ModelConfig) -> jax.Array:
    """Unnormalised log posterior () of z (F,), the space the samplers move in."""
    return log_prior_unconstrained(z, config) + model_log_likelihood(to_log_weights(z, config), data, config)


def designer_model(data: ObservationData, config: ModelConfig) -> None:
    """The same model as a NumPyro program: a site `log_weights` (F,) and a factor for the designer."""
    num_features = data.proxy_features.shape[-1]
    log_weights = numpyro.sample(
        "log_weights",
        dist.Uniform(config.prior_low, config.prior_high).expand([num_features]).to_event(1),
    )
    numpyro.factor("designer", model_log_likelihood(log_weights, data, config))


def numpyro_log_density(log_weights: jax.Array, data: ObservationData, config: ModelConfig) -> jax.Array:
    """NumPyro's joint log density () of `designer_model` at θ (F,), in the constrained space."""
    from numpyro.infer.util import log_density

    value: jax.Array  # numpyro is untyped
    value, _ = log_density(designer_model, (data, config), {}, {"log_weights": log_weights})
    return value


def numpyro_potential_fn(
    data: ObservationData, config: ModelConfig
) -> tuple[Callable[[dict[str, jax.Array]], jax.Array], Callable[[dict[str, jax.Array]], dict[str, jax.Array]]]:
    """NumPyro's potential (negative log density in its unconstrained space) of `designer_model`.

    Returns:
      (potential_fn(params dict) -> (), postprocess_fn(params dict) -> constrained dict).
    """
    from numpyro.infer.util import initialize_model

    info = initialize_model(jax.random.key(0), designer_model, model_args=(data, config), dynamic_args=False)
    return info.potential_fn, info.postprocess_fn

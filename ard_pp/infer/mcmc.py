"""MCMC backends: BlackJAX NUTS with window adaptation on several chains, run until a target bulk
ESS (`NUTSConfig`), and the original code's random-walk Metropolis on log weights (docs/model.md:
proposal variance 3·0.7^(n−1), 200 warm-up, 40,000 draws, one chain) as the baseline.

Both have the kernel API of every backend (key first, pure, no hidden jit; leading axis of states
and infos: chains): NUTS `nuts_init(rng_key, data, model, config)` (best-of-candidates starts
and window adaptation) and `build_nuts_kernel(model, config)` -> `step(rng_key, state, data)`,
a block of `num_draws` draws per chain; RWM `rwm_init` and `build_rwm_kernel`, whose step is
`num_warmup` moves and then `num_draws` kept draws per chain. `nuts_algorithm` / `rwm_algorithm`
give the pairs as `Algorithm(init, step)`; `run_nuts` / `run_rwm` are the conveniences.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import partial
from typing import NamedTuple

import blackjax
import jax
import jax.numpy as jnp
import numpy as np
import scipy.fft
import scipy.special
import scipy.stats

from ard_pp.deprecation import renamed_attribute
from ard_pp.infer.common import Algorithm, check_positive, padded, prior_draws_unconstrained
from ard_pp.infer.posterior import Posterior
from ard_pp.model import ModelConfig, ObservationData, log_posterior, log_posterior_unconstrained, to_log_weights

__all__ = [
    "CHAIN_METHODS",
    "NUTSInfo",
    "NUTSConfig",
    "NUTSState",
    "RWMInfo",
    "RWMConfig",
    "RWMState",
    "build_nuts_kernel",
    "build_rwm_kernel",
    "nuts_algorithm",
    "nuts_init",
    "run_nuts",
    "run_rwm",
    "rwm_algorithm",
    "rwm_init",
]

CHAIN_METHODS = ("auto", "vectorized", "sequential")


@dataclass(frozen=True)
class NUTSConfig:
    """NUTS on several chains, run until every posterior mean is measured to a known precision.

    Each chain starts at the best of `num_init_candidates` prior draws, adapts its step size and
    mass matrix over `num_warmup` steps of window adaptation, then draws blocks of `num_draws`:
    blocks are added until the smallest bulk ESS over the features reaches `min_ess` (a posterior
    mean's Monte Carlo error is then at most sd/√min_ess, 0.032 sd for 1000), or until another
    block would take the chains past `max_draws` each (the run then stops short of the target,
    and `diagnostics.warnings` reports a low ESS). `min_ess=0` gives one block: a fixed length.

    The defaults, measured (benchmarks/nuts_defaults_study.py, results in
    benchmarks/results/nuts_defaults_study.json): on the highway world after feature augmentation
    (7 features, 3 observations, K = 1000 normalisers; 4 simulated designers × 8 seeds) against
    importance sampling from the prior with 2^22 draws, the worst error of a posterior mean was
    0.078 reference sd (sd within 4.1%), with 1 divergent transition in the 32 runs, after
    1500-3000 draws per chain: 7.5-23 s a run (median 14 s) on 2 shared CPU cores. The defaults
    of ard-pp <= 0.1 (1000 draws, target acceptance 0.8, vmapped chains) were up to 0.124 sd off,
    diverged in 27 of the 32 runs (up to 136 times) with bulk ESS down to 212, in 10-17 s (median
    14 s). The posterior's sharp upper edge in log weights (the likelihood falls like exp(θ))
    needs small steps, hence the 0.95 target; ESS per draw is then ~0.1, hence the ESS target
    rather than a fixed length.

    Attributes:
      num_chains: independent chains (R-hat needs at least 2).
      num_warmup: window-adaptation steps per chain.
      num_draws: draws per chain in each block (the least a run keeps).
      target_acceptance: the step-size adaptation's target.
      num_init_candidates: prior draws scored to pick each chain's start (the best one).
      dense_mass: adapt a dense mass matrix instead of a diagonal one.
      max_num_doublings: the bound on NUTS's tree depth (trajectories of at most 2^this - 1 steps).
      min_ess: the smallest bulk ESS over the features to stop at (0: one block, fixed length).
      max_draws: the most draws per chain (never fewer than num_draws).
      chain_method: "vectorized" (vmap: every chain waits for the longest trajectory of any),
        "sequential" (`lax.map`, one chain after another), or "auto": sequential on a CPU (in the
        study above 2.9x faster than vmap for the old settings' 4 chains), vectorized elsewhere.
    """

    num_chains: int = 4
    num_warmup: int = 400
    num_draws: int = 500
    target_acceptance: float = 0.95
    num_init_candidates: int = 256
    dense_mass: bool = False
    max_num_doublings: int = 10
    min_ess: float = 1000.0
    max_draws: int = 5000
    chain_method: str = "auto"

    def __post_init__(self) -> None:
        for name in ("num_chains", "num_warmup", "num_draws", "num_init_candidates", "max_draws"):
            check_positive(name, getattr(self, name))
        if not self.min_ess >= 0:
            raise ValueError(f"min_ess must be >= 0, got {self.min_ess}")
        if self.chain_method not in CHAIN_METHODS:
            raise ValueError(f"chain_method must be one of {CHAIN_METHODS}, got {self.chain_method!r}")


@dataclass(frozen=True)
class RWMConfig:
    """The original's random-walk Metropolis on θ with the box prior.

    Attributes:
      num_chains: chains (the original used one).
      num_warmup: discarded steps.
      num_draws: kept draws per chain.
      proposal_variance: variance of the Gaussian step after the first observation.
      proposal_decay: the variance is multiplied by this for every further observation.
    """

    num_chains: int = 1
    num_warmup: int = 200
    num_draws: int = 40_000
    proposal_variance: float = 3.0
    proposal_decay: float = 0.7

    def __post_init__(self) -> None:
        for name in ("num_chains", "num_warmup", "num_draws", "proposal_variance", "proposal_decay"):
            check_positive(name, getattr(self, name))


def _best_starts(
    rng_key: jax.Array,
    logdensity: Callable[[jax.Array], jax.Array],
    num_chains: int,
    num_candidates: int,
    num_features: int,
) -> jax.Array:
    """Each chain starts at the best of `num_candidates` prior draws (z-space) by log density."""
    candidates = prior_draws_unconstrained(rng_key, num_chains * num_candidates, num_features)
    scores = jax.vmap(logdensity)(candidates).reshape(num_chains, num_candidates)
    best = jnp.argmax(jnp.where(jnp.isfinite(scores), scores, -jnp.inf), axis=1)
    return candidates.reshape(num_chains, num_candidates, num_features)[jnp.arange(num_chains), best]


def _over_chains[ChainsT](config: NUTSConfig, chain_fn: Callable[..., ChainsT], *args: object) -> ChainsT:
    """`chain_fn` applied to each chain's slice of `args` (leading axis: chains), vectorised with
    vmap or one chain after another with `lax.map` (see `NUTSConfig.chain_method`)."""
    method = config.chain_method
    if method == "auto":
        method = "sequential" if jax.default_backend() == "cpu" else "vectorized"
    if method == "vectorized":
        vectorised: ChainsT = jax.vmap(chain_fn)(*args)
        return vectorised
    sequential: ChainsT = jax.lax.map(lambda chain_args: chain_fn(*chain_args), args)
    return sequential


class NUTSState(NamedTuple):
    """Every chain after window adaptation, where its last draw left it (leading axis: chains).

    Attributes:
      state: BlackJAX's HMCState of each chain (position z (C, F), ...).
      step_size: the adapted step sizes (C,).
      inverse_mass_matrix: the adapted inverse mass matrices (C, F), or (C, F, F) with a dense mass.
    """

    state: blackjax.mcmc.hmc.HMCState
    step_size: jax.Array
    inverse_mass_matrix: jax.Array


class NUTSInfo(NamedTuple):
    """One block of NUTS draws, each (C, num_draws) but `position` (C, num_draws, F), in z."""

    position: jax.Array
    acceptance_rate: jax.Array
    is_divergent: jax.Array
    num_integration_steps: jax.Array


def nuts_init(rng_key: jax.Array, data: ObservationData, model: ModelConfig, config: NUTSConfig) -> NUTSState:
    """Window adaptation of every chain from its best-of-candidates start (`data` padded)."""
    num_features = data.proxy_features.shape[-1]
    logdensity = lambda z: log_posterior_unconstrained(z, data, model)  # noqa: E731
    key_init, key_chains = jax.random.split(rng_key)
    starts = _best_starts(key_init, logdensity, config.num_chains, config.num_init_candidates, num_features)

    def chain(key: jax.Array, start: jax.Array) -> NUTSState:
        warmup = blackjax.window_adaptation(
            blackjax.nuts,
            logdensity,
            is_mass_matrix_diagonal=not config.dense_mass,
            target_acceptance_rate=config.target_acceptance,
            max_num_doublings=config.max_num_doublings,
        )
        (state, parameters), _ = warmup.run(key, start, num_steps=config.num_warmup)
        return NUTSState(state, parameters["step_size"], parameters["inverse_mass_matrix"])

    return _over_chains(config, chain, jax.random.split(key_chains, config.num_chains), starts)


def build_nuts_kernel(
    model: ModelConfig, config: NUTSConfig
) -> Callable[[jax.Array, NUTSState, ObservationData], tuple[NUTSState, NUTSInfo]]:
    """`step(rng_key, state, data) -> (NUTSState, NUTSInfo)`: `config.num_draws` NUTS draws per
    chain from where `state` left them, with its adapted step sizes and mass matrices."""

    def step(rng_key: jax.Array, adapted: NUTSState, data: ObservationData) -> tuple[NUTSState, NUTSInfo]:
        logdensity = lambda z: log_posterior_unconstrained(z, data, model)  # noqa: E731

        def chain(key: jax.Array, chain_state: NUTSState) -> tuple[NUTSState, NUTSInfo]:
            sampler = blackjax.nuts(
                logdensity,
                step_size=chain_state.step_size,
                inverse_mass_matrix=chain_state.inverse_mass_matrix,
                max_num_doublings=config.max_num_doublings,
            )

            def one(state: blackjax.mcmc.hmc.HMCState, key: jax.Array) -> tuple[blackjax.mcmc.hmc.HMCState, NUTSInfo]:
                state, info = sampler.step(key, state)
                return state, NUTSInfo(
                    state.position, info.acceptance_rate, info.is_divergent, info.num_integration_steps
                )

            state, outputs = jax.lax.scan(one, chain_state.state, jax.random.split(key, config.num_draws))
            return chain_state._replace(state=state), outputs

        return _over_chains(config, chain, jax.random.split(rng_key, config.num_chains), adapted)

    return step


def nuts_algorithm(model: ModelConfig, config: NUTSConfig) -> Algorithm[NUTSState, NUTSInfo]:
    """NUTS as an `(init, step)` pair: `init(rng_key, data)` adapts the chains, each
    `step(rng_key, state, data)` draws a block of `num_draws` per chain."""

    def init_fn(rng_key: jax.Array, data: ObservationData) -> NUTSState:
        return nuts_init(rng_key, data, model, config)

    return Algorithm(init_fn, build_nuts_kernel(model, config))


@partial(jax.jit, static_argnums=(0, 1))
def _warmup(model: ModelConfig, config: NUTSConfig, rng_key: jax.Array, data: ObservationData) -> NUTSState:
    return nuts_init(rng_key, data, model, config)


@partial(jax.jit, static_argnums=(0, 1))
def _draw_block(
    model: ModelConfig, config: NUTSConfig, rng_key: jax.Array, data: ObservationData, adapted: NUTSState
) -> tuple[NUTSState, NUTSInfo]:
    return build_nuts_kernel(model, config)(rng_key, adapted, data)


def _bulk_ess(draws: np.ndarray) -> np.ndarray:
    """Bulk ESS (F,) of draws (C, S, F): rank-normalised split chains (Vehtari et al. 2021) and
    Geyer's initial monotone sequence, the estimator of `blackjax.diagnostics.ess_bulk`.

    In NumPy because the stopping rule asks it of a sample that grows by a block at a time: a
    jitted estimator compiles again for every length (2-6 s each on a CPU), this takes ~10 ms.
    """
    half = draws.shape[1] // 2
    split = np.concatenate([draws[:, :half], draws[:, half : 2 * half]], axis=0).astype(np.float64)
    num_chains, num_samples, num_features = split.shape
    ranks = scipy.stats.rankdata(split.reshape(-1, num_features), axis=0)  # ties get their mean rank
    z = scipy.special.ndtri((ranks - 0.375) / (ranks.shape[0] + 0.25)).reshape(split.shape)
    chain_means = z.mean(axis=1, keepdims=True)
    size = scipy.fft.next_fast_len(2 * num_samples)
    spectrum = np.fft.rfft(z - chain_means, n=size, axis=1)
    autocov = np.fft.irfft(spectrum * np.conj(spectrum), n=size, axis=1)[:, :num_samples] / num_samples
    mean_autocov = autocov.mean(axis=0)  # (S, F)
    within = mean_autocov[0] * num_samples / (num_samples - 1.0)
    degenerate = ~(within > 0)
    pooled = within * (num_samples - 1.0) / num_samples + chain_means[:, 0].var(axis=0, ddof=1)
    pooled = np.where(degenerate, 1.0, pooled)
    even = num_samples - num_samples % 2
    rho = np.concatenate([np.ones((1, num_features)), 1.0 - (within - mean_autocov[1:even]) / pooled])
    rho_even, rho_odd = rho[0::2], rho[1::2]  # (E, F) each
    columns = np.arange(num_features)
    # Geyer's initial positive sequence: the pairs ρ_2t + ρ_2t+1 up to the first non-positive one,
    # and the even lag after them when positive.
    kept = np.cumprod(rho_even + rho_odd > 0, axis=0).astype(bool)
    after = np.maximum(kept.sum(axis=0) - 1, 0) + 1  # the index after the last kept pair
    kept_even = kept.copy()
    inside = after < len(rho_even)
    kept_even[after[inside], columns[inside]] = rho_even[after[inside], columns[inside]] > 0
    rho_even, rho_odd = np.where(kept_even, rho_even, 0.0), np.where(kept, rho_odd, 0.0)
    # ... made monotone (a pair larger than an earlier one is lowered to it, split evenly).
    pairs = rho_even + rho_odd
    lowest = np.minimum.accumulate(pairs, axis=0)
    lowered = lowest < pairs
    rho_even, rho_odd = np.where(lowered, lowest / 2, rho_even), np.where(lowered, lowest / 2, rho_odd)
    last_even = rho_even[np.minimum(after, len(rho_even) - 1), columns]
    tau = -1.0 + 2.0 * np.sum(rho_even + rho_odd, axis=0) - last_even
    tau = np.maximum(tau, 1.0 / np.log10(num_chains * num_samples))
    return np.where(degenerate, 0.0, num_chains * num_samples / tau)


def _nuts(
    model: ModelConfig, config: NUTSConfig, rng_key: jax.Array, data: ObservationData
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Warm up, then draw blocks of `num_draws` per chain until the smallest bulk ESS over the
    features reaches `min_ess` or another block would take the chains past `max_draws` each.

    The loop runs on the host between two compiled functions of fixed shapes, so a longer run never
    recompiles. Bulk ESS is rank-based: the same in z as in θ. Returns (z, acceptance, divergent,
    integration steps, step sizes).
    """
    cap = max(config.max_draws, config.num_draws)
    # The stopping rule's fields do not change the compiled code: leave them out of the jit key.
    compiled = replace(config, min_ess=0.0, max_draws=1)
    key_warmup, key_draws = jax.random.split(rng_key)
    adapted = _warmup(model, compiled, key_warmup, data)
    blocks: list[tuple[np.ndarray, ...]] = []
    while True:
        adapted, outputs = _draw_block(model, compiled, jax.random.fold_in(key_draws, len(blocks)), data, adapted)
        blocks.append(tuple(np.asarray(x) for x in outputs))
        z = np.concatenate([block[0] for block in blocks], axis=1)
        if config.min_ess == 0 or (len(blocks) + 1) * config.num_draws > cap:
            break
        if z.shape[1] >= 4 and float(np.min(_bulk_ess(z))) >= config.min_ess:  # split chains need 2 draws
            break
    acceptance, divergent, steps = (np.concatenate([block[i] for block in blocks], axis=1) for i in (1, 2, 3))
    return z, acceptance, divergent, steps, np.asarray(adapted.step_size)


def run_nuts(
    rng_key: jax.Array,
    data: ObservationData,
    model: ModelConfig,
    config: NUTSConfig,
    features: tuple[str, ...],
    previous: Posterior | None = None,
) -> Posterior:
    """NUTS draws (num_chains, S, F) of θ given every observation in `data`: S is a multiple of
    `config.num_draws`, at most `config.max_draws` (see `NUTSConfig`)."""
    z, acceptance, divergent, steps, step_size = _nuts(model, config, rng_key, padded(data))
    log_weights = np.asarray(to_log_weights(jnp.asarray(z), model))
    num = log_weights.shape[0] * log_weights.shape[1]
    return Posterior(
        log_reward_weights=log_weights,
        log_importance_weights=np.full(log_weights.shape[:2], -np.log(num)),
        backend="mcmc-nuts",
        features=features,
        num_observations=data.proxy_features.shape[0],
        info={
            "acceptance_rate": np.asarray(acceptance),
            "diverging": np.asarray(divergent),
            "num_integration_steps": np.asarray(steps),
            "step_size": np.asarray(step_size),
        },
    )


class RWMState(NamedTuple):
    """Every random-walk chain where it stands (leading axis: chains): BlackJAX's RWState, position
    θ (C, F) and its log density (C,)."""

    position: jax.Array
    logdensity: jax.Array


class RWMInfo(NamedTuple):
    """The kept draws of one step: θ (C, num_draws, F) and whether each move was accepted (C, num_draws)."""

    position: jax.Array
    is_accepted: jax.Array


def _rwm_sampler(model: ModelConfig, config: RWMConfig, data: ObservationData) -> blackjax.SamplingAlgorithm:
    """The original's random walk on θ given `data`, its step sd √(variance · decay^(n−1)) for the
    n unmasked observations (per feature)."""
    num_features = data.proxy_features.shape[-1]
    logdensity = lambda theta: log_posterior(theta, data, model)  # noqa: E731
    # One sd per possible n, computed in double precision as the host does (exact float32 values).
    variances = [config.proposal_variance * config.proposal_decay**i for i in range(data.mask.shape[0])]
    num_observations = jnp.sum(data.mask > 0).astype(jnp.int32)
    sigma = jnp.sqrt(jnp.asarray(variances, jnp.float32))[jnp.maximum(num_observations - 1, 0)]
    return blackjax.additive_step_random_walk.normal_random_walk(logdensity, sigma * jnp.ones(num_features))


def rwm_init(rng_key: jax.Array, data: ObservationData, model: ModelConfig, config: RWMConfig) -> RWMState:
    """Each chain at a prior draw of θ (`data` padded)."""
    num_features = data.proxy_features.shape[-1]
    starts = to_log_weights(prior_draws_unconstrained(rng_key, config.num_chains, num_features), model)
    state = jax.vmap(_rwm_sampler(model, config, data).init)(starts)
    return RWMState(state.position, state.logdensity)


def build_rwm_kernel(
    model: ModelConfig, config: RWMConfig
) -> Callable[[jax.Array, RWMState, ObservationData], tuple[RWMState, RWMInfo]]:
    """`step(rng_key, state, data) -> (RWMState, RWMInfo)`: per chain `num_warmup` moves, then
    `num_draws` kept ones (the original's run)."""

    def step(rng_key: jax.Array, state: RWMState, data: ObservationData) -> tuple[RWMState, RWMInfo]:
        sampler = _rwm_sampler(model, config, data)

        def chain(key: jax.Array, start: RWMState) -> tuple[RWMState, RWMInfo]:
            def one(
                state: blackjax.mcmc.random_walk.RWState, key: jax.Array
            ) -> tuple[blackjax.mcmc.random_walk.RWState, tuple[jax.Array, jax.Array]]:
                state, info = sampler.step(key, state)
                return state, (state.position, info.is_accepted)

            initial = blackjax.mcmc.random_walk.RWState(start.position, start.logdensity)
            last, (positions, accepted) = jax.lax.scan(
                one, initial, jax.random.split(key, config.num_warmup + config.num_draws)
            )
            kept = RWMInfo(positions[config.num_warmup :], accepted[config.num_warmup :])
            return RWMState(last.position, last.logdensity), kept

        moved: tuple[RWMState, RWMInfo] = jax.vmap(chain)(jax.random.split(rng_key, config.num_chains), state)
        return moved

    return step


def rwm_algorithm(model: ModelConfig, config: RWMConfig) -> Algorithm[RWMState, RWMInfo]:
    """The original's random-walk Metropolis as an `(init, step)` pair (see `build_rwm_kernel`)."""

    def init_fn(rng_key: jax.Array, data: ObservationData) -> RWMState:
        return rwm_init(rng_key, data, model, config)

    return Algorithm(init_fn, build_rwm_kernel(model, config))


@partial(jax.jit, static_argnums=(0, 1))
def _rwm(model: ModelConfig, config: RWMConfig, rng_key: jax.Array, data: ObservationData) -> RWMInfo:
    key_init, key_chains = jax.random.split(rng_key)
    _, info = build_rwm_kernel(model, config)(key_chains, rwm_init(key_init, data, model, config), data)
    return info


def run_rwm(
    rng_key: jax.Array,
    data: ObservationData,
    model: ModelConfig,
    config: RWMConfig,
    features: tuple[str, ...],
    previous: Posterior | None = None,
) -> Posterior:
    """The original's random-walk Metropolis given every observation in `data`."""
    num_observations = data.proxy_features.shape[0]
    variance = config.proposal_variance * config.proposal_decay ** (num_observations - 1)
    info = _rwm(model, config, rng_key, padded(data))
    positions = np.asarray(info.position)
    num = positions.shape[0] * positions.shape[1]
    return Posterior(
        log_reward_weights=positions,
        log_importance_weights=np.full(positions.shape[:2], -np.log(num)),
        backend="mcmc-rwm",
        features=features,
        num_observations=num_observations,
        info={"acceptance_rate": np.asarray(info.is_accepted).mean(axis=1), "proposal_variance": np.asarray(variance)},
    )


# The names of ard-pp <= 0.1 (pickles of them included), resolved for one release with a DeprecationWarning.
_RENAMED = {"NUTSSettings": "NUTSConfig", "RWMSettings": "RWMConfig"}


def __getattr__(name: str) -> object:
    return renamed_attribute(__name__, _RENAMED, name, globals())

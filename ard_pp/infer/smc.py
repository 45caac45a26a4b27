"""Adaptive tempered SMC from the prior to the posterior (BlackJAX), with inner move kernels
passed as values (`ard_pp.infer.moves`) whose parameters are fitted to the particles at every
tempering step.

Building blocks, BlackJAX-style (key first, pure, no hidden jit), with the kernel API of every
backend: `init(rng_key, data, model, config)` -> `SMCState`, `build_kernel(model, config)` ->
`step(rng_key, state, data)` -> `(SMCState, SMCInfo)`, one tempering step; `algorithm(model,
config)` gives the pair as an `Algorithm(init, step)`. `build_final_kernel(model, config)` ->
`final(rng_key, state, data)` is the closing resample-move step, and `sample` a whole run (pure).
`run_smc` jits `sample` and wraps the result as a `Posterior`. Tempering is along a fixed data
set: step with the `data` the state was initialised with (its particles cache their likelihood).

BlackJAX's tempered step resamples, moves the particles at the current temperature and then
reweights them to the next one, so the run ends on weighted particles at λ = 1;
`final_mcmc_steps` adds one resample-move step at λ = 1 that leaves them equally weighted and
fresh.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from blackjax.smc import adaptive_tempered, tempered
from blackjax.smc.base import extend_params
from blackjax.smc.resampling import systematic
from blackjax.smc.tempered import TemperedSMCState
from blackjax.smc.waste_free import waste_free_smc
from blackjax.types import ArrayTree

from ard_pp.deprecation import renamed_attribute
from ard_pp.infer.common import Algorithm, check_positive, padded, prior_draws_unconstrained
from ard_pp.infer.moves import (
    HistogramIMH,
    LogDensity,
    MoveKernel,
    MoveParts,
    Particle,
    WithLikelihood,
    check_kernel,
    kernel_from_name,
)
from ard_pp.infer.posterior import Posterior
from ard_pp.model import ModelConfig, ObservationData, log_prior_unconstrained, model_log_likelihood, to_log_weights

__all__ = [
    "SMCInfo",
    "SMCRunInfo",
    "SMCConfig",
    "SMCState",
    "algorithm",
    "build_final_kernel",
    "build_kernel",
    "init",
    "run_smc",
    "sample",
]


@dataclass(frozen=True)
class SMCConfig:
    """The tempering schedule and the inner moves of adaptive tempered SMC.

    The defaults (3000 particles, one histogram-IMH move per tempering step, target ESS 0.5, two
    final moves at λ = 1) were chosen on the highway world with benchmarks/bench_inference.py:
    after 2, 5 and 10 observations they reach 0.1 reference sd on every feature (8 of 8 seeds;
    worst 0.08) in about half the time of the original's random-walk MH. The other kernels need
    more moves per step: ~10 for `RandomWalk()`, ~5 for `StudentTIMH()` and `HMC()`.

    Attributes:
    num_particles: particles.
    kernel: the inner move kernel, a value with its own settings (`ard_pp.infer.moves`):
      `HistogramIMH()` (default), `RandomWalk()`, `StudentTIMH()`, `HMC()`, or your own.
    num_mcmc_steps: inner moves per tempering step.
    target_ess: the fraction of particles' ESS each tempering step keeps.
    max_tempering_steps: a bound on the number of tempering steps.
    final_mcmc_steps: moves of one extra resample-move step at λ = 1 (0: none, the run ends on
      the last reweighted particles).
    batch_size: particles moved per vectorised block (0: all at once). Blocks of 128 keep each
      likelihood evaluation's (particles × observations × K) intermediates in cache (measured
      2-3x faster than all at once with 2000 particles; the results are the same).
    waste_free_chain_length: P > 1 runs waste-free SMC (Dau & Chopin 2022, BlackJAX's
      `waste_free_smc`): num_particles / P resampled particles each start a chain of P − 1 moves
      and every state is kept; num_mcmc_steps is then unused. 0: off.

    A kernel given by name (`kernel="rmh"`, ard-pp <= 0.1) still works with a DeprecationWarning;
    use `moves.kernel_from_name` where names come from users.
    """

    num_particles: int = 3000
    kernel: MoveKernel = HistogramIMH()
    num_mcmc_steps: int = 1
    target_ess: float = 0.5
    max_tempering_steps: int = 200
    final_mcmc_steps: int = 2
    batch_size: int = 128
    waste_free_chain_length: int = 0

    def __post_init__(self) -> None:
        if isinstance(self.kernel, str):
            warnings.warn(
                f"SMCConfig(kernel={self.kernel!r}) is deprecated; pass a kernel value such as "
                f"moves.{type(kernel_from_name(self.kernel)).__name__}() (or moves.kernel_from_name)",
                DeprecationWarning,
                stacklevel=3,
            )
            object.__setattr__(self, "kernel", kernel_from_name(self.kernel))
        check_kernel(self.kernel, "SMCConfig.kernel")
        check_positive("num_particles", self.num_particles)
        check_positive("num_mcmc_steps", self.num_mcmc_steps)
        if not 0 < self.target_ess < 1:
            raise ValueError(f"target_ess must be in (0, 1), got {self.target_ess}")
        if self.final_mcmc_steps < 0:
            raise ValueError(f"final_mcmc_steps must be >= 0, got {self.final_mcmc_steps}")
        if self.waste_free_chain_length < 0 or self.waste_free_chain_length == 1:
            raise ValueError(f"waste_free_chain_length must be 0 (off) or >= 2, got {self.waste_free_chain_length}")
        if self.waste_free_chain_length and self.num_particles % self.waste_free_chain_length:
            raise ValueError(
                f"num_particles ({self.num_particles}) must be a multiple of waste_free_chain_length "
                f"({self.waste_free_chain_length})"
            )


class SMCState(NamedTuple):
    """Adaptive tempered SMC's state between steps.

    Attributes:
      tempered: BlackJAX's TemperedSMCState: particles (`Particle`s (N,) with their cached log
        likelihood, or z (N, F) for a kernel that moves plain z), weights (N,), tempering_param λ ().
      num_steps: tempering steps taken ().
      log_evidence: log Z estimate accumulated so far ().
      acceptance_sum: sum over steps of the inner moves' mean acceptance rate ().
    """

    tempered: TemperedSMCState
    num_steps: jax.Array
    log_evidence: jax.Array
    acceptance_sum: jax.Array


class SMCInfo(NamedTuple):
    """What one tempering step did.

    Attributes:
      log_likelihood_increment: the step's increment of the log evidence ().
      tempering_param: the λ it reached ().
      acceptance_rate: its inner moves' mean acceptance rate ().
      ancestors: the resampled particles' indices (N,).
    """

    log_likelihood_increment: jax.Array
    tempering_param: jax.Array
    acceptance_rate: jax.Array
    ancestors: jax.Array


class SMCRunInfo(NamedTuple):
    """What a whole run reports: tempering steps, the λ reached, log evidence, mean acceptance rate."""

    tempering_steps: jax.Array
    final_tempering_param: jax.Array
    log_evidence: jax.Array
    acceptance_rate: jax.Array


class _Parts(NamedTuple):
    """The pieces built from the data and settings that init and the steps share."""

    moves: MoveParts
    with_likelihood: WithLikelihood | None  # None: the kernel moves plain z
    log_prior_fn: LogDensity
    log_likelihood_fn: LogDensity
    positions_of: Callable[[ArrayTree], jax.Array]


def _parts(data: ObservationData, model: ModelConfig, config: SMCConfig) -> _Parts:
    def evaluate(z: jax.Array) -> jax.Array:
        return model_log_likelihood(to_log_weights(z, model), data, model)

    def with_likelihood(z: jax.Array) -> Particle:
        return Particle(z, evaluate(z))

    moves = config.kernel.build(with_likelihood)
    if config.kernel.moves_particles:

        def particle_log_prior(particle: Particle) -> jax.Array:
            return log_prior_unconstrained(particle.z, model)

        def particle_log_likelihood(particle: Particle) -> jax.Array:
            return particle.log_likelihood

        def particle_positions(particles: Particle) -> jax.Array:
            return particles.z

        return _Parts(moves, with_likelihood, particle_log_prior, particle_log_likelihood, particle_positions)

    def log_prior(z: jax.Array) -> jax.Array:
        return log_prior_unconstrained(z, model)

    def positions(z: jax.Array) -> jax.Array:
        return z

    return _Parts(moves, None, log_prior, evaluate, positions)


def _update_options(config: SMCConfig) -> dict[str, int | Callable[..., tuple[Callable[..., object], int]]]:
    chain_length = config.waste_free_chain_length
    strategy = {"update_strategy": waste_free_smc(config.num_particles, chain_length)} if chain_length else {}
    return dict(batch_size=config.batch_size, **strategy)


def init(rng_key: jax.Array, data: ObservationData, model: ModelConfig, config: SMCConfig) -> SMCState:
    """Particles from the prior at λ = 0 (with their log likelihoods when the kernel moves
    `Particle`s). `data` should be padded to a bucket (`ard_pp.infer.common.padded`)."""
    parts = _parts(data, model, config)
    num_features = data.proxy_features.shape[-1]
    prior_draws = prior_draws_unconstrained(rng_key, config.num_particles, num_features)
    particles: Particle | jax.Array
    if parts.with_likelihood is None:
        particles = prior_draws
    else:
        particles = jax.lax.map(parts.with_likelihood, prior_draws, batch_size=config.batch_size or None)
    zero = jnp.asarray(0.0, jnp.float32)  # not weakly typed: as a step returns it (one compiled step)
    return SMCState(adaptive_tempered.init(particles), jnp.asarray(0), zero, zero)


def build_kernel(
    model: ModelConfig, config: SMCConfig
) -> Callable[[jax.Array, SMCState, ObservationData], tuple[SMCState, SMCInfo]]:
    """`step(rng_key, state, data) -> (SMCState, SMCInfo)`: one adaptive tempering step (reweight
    to the next λ keeping `target_ess`, resample, `num_mcmc_steps` inner moves) towards the
    posterior of `data` (the data the state was initialised with). No jit: callers jit or vmap."""
    num_mcmc_steps = None if config.waste_free_chain_length else config.num_mcmc_steps
    options = _update_options(config)

    def step(rng_key: jax.Array, state: SMCState, data: ObservationData) -> tuple[SMCState, SMCInfo]:
        parts = _parts(data, model, config)
        kernel = adaptive_tempered.build_kernel(
            parts.log_prior_fn,
            parts.log_likelihood_fn,
            parts.moves.step,
            parts.moves.init,
            systematic,
            config.target_ess,
            **options,
        )
        current = state.tempered
        shared = extend_params(parts.moves.fit_parameters(parts.positions_of(current.particles), current.weights))
        current, info = kernel(rng_key, current, num_mcmc_steps, shared)
        rate = jnp.mean(info.update_info.acceptance_rate)
        new_state = SMCState(
            current,
            state.num_steps + 1,
            state.log_evidence + info.log_likelihood_increment,
            state.acceptance_sum + rate,
        )
        step_info = SMCInfo(info.log_likelihood_increment, jnp.asarray(current.tempering_param), rate, info.ancestors)
        return new_state, step_info

    return step


def algorithm(model: ModelConfig, config: SMCConfig) -> Algorithm[SMCState, SMCInfo]:
    """Adaptive tempered SMC as an `(init, step)` pair: `init(rng_key, data)` and
    `step(rng_key, state, data)`, one tempering step (see `sample` for a whole run)."""

    def init_fn(rng_key: jax.Array, data: ObservationData) -> SMCState:
        return init(rng_key, data, model, config)

    return Algorithm(init_fn, build_kernel(model, config))


def build_final_kernel(
    model: ModelConfig, config: SMCConfig
) -> Callable[[jax.Array, SMCState, ObservationData], SMCState]:
    """`final(rng_key, state, data) -> state`: resample and move `final_mcmc_steps` times at the
    λ reached; the increment is zero, so the particles come out equally weighted."""
    options = _update_options(config)
    final_steps = None if config.waste_free_chain_length else config.final_mcmc_steps

    def final(rng_key: jax.Array, state: SMCState, data: ObservationData) -> SMCState:
        parts = _parts(data, model, config)
        kernel = tempered.build_kernel(
            parts.log_prior_fn, parts.log_likelihood_fn, parts.moves.step, parts.moves.init, systematic, **options
        )
        current = state.tempered
        shared = extend_params(parts.moves.fit_parameters(parts.positions_of(current.particles), current.weights))
        moved, _ = kernel(rng_key, current, final_steps, current.tempering_param, shared)
        return state._replace(tempered=moved)

    return final


def sample(
    rng_key: jax.Array, data: ObservationData, model: ModelConfig, config: SMCConfig
) -> tuple[jax.Array, jax.Array, SMCRunInfo]:
    """A whole run: tempering steps until λ = 1 (or `max_tempering_steps`), then the final moves.

    Pure and not jitted (`run_smc` jits it). Returns (z (N, F), weights (N,), SMCRunInfo)."""
    key_init, key_loop, key_final = jax.random.split(rng_key, 3)
    step = build_kernel(model, config)

    def cond(carry: tuple[SMCState, jax.Array]) -> jax.Array:
        state, _ = carry
        going: jax.Array = (state.tempered.tempering_param < 1.0) & (state.num_steps < config.max_tempering_steps)
        return going

    def body(carry: tuple[SMCState, jax.Array]) -> tuple[SMCState, jax.Array]:
        state, key = carry
        key, key_step = jax.random.split(key)
        state, _ = step(key_step, state, data)
        return state, key

    state, _ = jax.lax.while_loop(cond, body, (init(key_init, data, model, config), key_loop))
    if config.final_mcmc_steps:
        state = build_final_kernel(model, config)(key_final, state, data)
    info = SMCRunInfo(
        tempering_steps=state.num_steps,
        final_tempering_param=state.tempered.tempering_param,
        log_evidence=state.log_evidence,
        acceptance_rate=state.acceptance_sum / jnp.maximum(state.num_steps, 1),
    )
    return _parts(data, model, config).positions_of(state.tempered.particles), state.tempered.weights, info


_sample_jit = jax.jit(sample, static_argnums=(2, 3))


def run_smc(
    rng_key: jax.Array,
    data: ObservationData,
    model: ModelConfig,
    config: SMCConfig,
    features: tuple[str, ...],
    previous: Posterior | None = None,
) -> Posterior:
    """The posterior given every observation in `data`, tempered from the prior (`previous` unused)."""
    z, weights, info = _sample_jit(rng_key, padded(data), model, config)
    log_p = np.log(np.maximum(np.asarray(weights, np.float64), 1e-300))
    return Posterior(
        log_reward_weights=np.asarray(to_log_weights(z, model))[None],
        log_importance_weights=(log_p - np.log(np.sum(np.exp(log_p))))[None],
        backend=f"smc-{config.kernel.name}",
        features=features,
        num_observations=data.proxy_features.shape[0],
        info={name: np.asarray(value) for name, value in info._asdict().items()},
    )


# The name of ard-pp <= 0.1 (pickles of it included), resolved for one release with a DeprecationWarning.
_RENAMED = {"SMCSettings": "SMCConfig"}


def __getattr__(name: str) -> object:
    return renamed_attribute(__name__, _RENAMED, name, globals())

"""Adaptive tempered SMC from the prior to the posterior (BlackJAX), with inner move kernels
passed as values (`ard_pp.infer.moves`) whose parameters are fitted to the particles at every
tempering step.

Building blocks, BlackJAX-style (key first, no hidden jit): `init(key, data, model, settings)`,
`build_kernel(data, model, settings)` -> `step(key, state)`, `build_final_kernel`, and `sample`
(a whole run, pure). `run_smc` jits `sample` and wraps the result as a `Posterior`.

BlackJAX's tempered step resamples, moves the particles at the current temperature and then
reweights them to the next one, so the run ends on weighted particles at λ = 1;
`final_mcmc_steps` adds one resample-move step at λ = 1 that leaves them equally weighted and
fresh.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from blackjax.smc import adaptive_tempered, tempered
from blackjax.smc.base import extend_params
from blackjax.smc.resampling import systematic
from blackjax.smc.waste_free import waste_free_smc

from ard_pp.infer.common import check_positive, padded, prior_draws_unconstrained
from ard_pp.infer.moves import HistogramIMH, MoveKernel, Particle, check_kernel, kernel_from_name
from ard_pp.infer.posterior import Posterior
from ard_pp.model import ModelConfig, ObservationData, log_likelihood, log_prior_unconstrained, to_log_weights


@dataclass(frozen=True)
class SMCSettings:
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
                f"SMCSettings(kernel={self.kernel!r}) is deprecated; pass a kernel value such as "
                f"moves.{type(kernel_from_name(self.kernel)).__name__}() (or moves.kernel_from_name)",
                DeprecationWarning,
                stacklevel=3,
            )
            object.__setattr__(self, "kernel", kernel_from_name(self.kernel))
        check_kernel(self.kernel, "SMCSettings.kernel")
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
      tempered: BlackJAX's TemperedSMCState (particles, weights (N,), tempering_param λ ()).
      num_steps: tempering steps taken ().
      log_evidence: log Z estimate accumulated so far ().
      acceptance_sum: sum over steps of the inner moves' mean acceptance rate ().
    """

    tempered: Any
    num_steps: jax.Array
    log_evidence: jax.Array
    acceptance_sum: jax.Array


class SMCInfo(NamedTuple):
    """What one run reports: tempering steps, the λ reached, log evidence, mean acceptance rate."""

    tempering_steps: jax.Array
    final_tempering_param: jax.Array
    log_evidence: jax.Array
    acceptance_rate: jax.Array


class _Parts(NamedTuple):
    """The pieces built from the data and settings that init and the steps share."""

    step_fn: Any
    init_fn: Any
    parameters_fn: Any
    with_likelihood: Any
    log_prior_fn: Any
    log_likelihood_fn: Any
    positions_of: Any


def _parts(data: ObservationData, model: ModelConfig, settings: SMCSettings) -> _Parts:
    def evaluate(z: jax.Array) -> jax.Array:
        return log_likelihood(to_log_weights(z, model), data, model.beta)

    def with_likelihood(z: jax.Array) -> Particle:
        return Particle(z, evaluate(z))

    step_fn, init_fn, parameters_fn = settings.kernel.build(with_likelihood)
    if settings.kernel.moves_particles:
        return _Parts(
            step_fn,
            init_fn,
            parameters_fn,
            with_likelihood,
            lambda particle: log_prior_unconstrained(particle.z, model),
            lambda particle: particle.log_likelihood,
            lambda particles: particles.z,
        )
    return _Parts(
        step_fn,
        init_fn,
        parameters_fn,
        None,
        lambda z: log_prior_unconstrained(z, model),
        evaluate,
        lambda particles: particles,
    )


def _update_options(settings: SMCSettings) -> dict[str, Any]:
    chain_length = settings.waste_free_chain_length
    strategy = {"update_strategy": waste_free_smc(settings.num_particles, chain_length)} if chain_length else {}
    return dict(batch_size=settings.batch_size, **strategy)


def init(rng_key: jax.Array, data: ObservationData, model: ModelConfig, settings: SMCSettings) -> SMCState:
    """Particles from the prior at λ = 0 (with their log likelihoods when the kernel moves
    `Particle`s). `data` should be padded to a bucket (`ard_pp.infer.common.padded`)."""
    parts = _parts(data, model, settings)
    num_features = data.proxy_features.shape[-1]
    prior_draws = prior_draws_unconstrained(rng_key, settings.num_particles, num_features)
    if parts.with_likelihood is None:
        particles = prior_draws
    else:
        particles = jax.lax.map(parts.with_likelihood, prior_draws, batch_size=settings.batch_size or None)
    zero = jnp.asarray(0.0)
    return SMCState(adaptive_tempered.init(particles), jnp.asarray(0), zero, zero)


def build_kernel(
    data: ObservationData, model: ModelConfig, settings: SMCSettings
) -> Callable[[jax.Array, SMCState], tuple[SMCState, Any]]:
    """`step(rng_key, state) -> (state, info)`: one adaptive tempering step (reweight to the next
    λ keeping `target_ess`, resample, `num_mcmc_steps` inner moves). No jit: callers jit or vmap."""
    parts = _parts(data, model, settings)
    kernel = adaptive_tempered.build_kernel(
        parts.log_prior_fn,
        parts.log_likelihood_fn,
        parts.step_fn,
        parts.init_fn,
        systematic,
        settings.target_ess,
        **_update_options(settings),
    )
    num_mcmc_steps = None if settings.waste_free_chain_length else settings.num_mcmc_steps

    def step(rng_key: jax.Array, state: SMCState) -> tuple[SMCState, Any]:
        current = state.tempered
        shared = extend_params(parts.parameters_fn(parts.positions_of(current.particles), current.weights))
        current, info = kernel(rng_key, current, num_mcmc_steps, shared)
        rate = jnp.mean(info.update_info.acceptance_rate)
        new_state = SMCState(
            current,
            state.num_steps + 1,
            state.log_evidence + info.log_likelihood_increment,
            state.acceptance_sum + rate,
        )
        return new_state, info

    return step


def build_final_kernel(
    data: ObservationData, model: ModelConfig, settings: SMCSettings
) -> Callable[[jax.Array, SMCState], SMCState]:
    """`final(rng_key, state) -> state`: resample and move `final_mcmc_steps` times at the λ
    reached; the increment is zero, so the particles come out equally weighted."""
    parts = _parts(data, model, settings)
    options = _update_options(settings)
    kernel = tempered.build_kernel(
        parts.log_prior_fn, parts.log_likelihood_fn, parts.step_fn, parts.init_fn, systematic, **options
    )
    final_steps = None if settings.waste_free_chain_length else settings.final_mcmc_steps

    def final(rng_key: jax.Array, state: SMCState) -> SMCState:
        current = state.tempered
        shared = extend_params(parts.parameters_fn(parts.positions_of(current.particles), current.weights))
        moved, _ = kernel(rng_key, current, final_steps, current.tempering_param, shared)
        return state._replace(tempered=moved)

    return final


def sample(
    rng_key: jax.Array, data: ObservationData, model: ModelConfig, settings: SMCSettings
) -> tuple[jax.Array, jax.Array, SMCInfo]:
    """A whole run: tempering steps until λ = 1 (or `max_tempering_steps`), then the final moves.

    Pure and not jitted (`run_smc` jits it). Returns (z (N, F), weights (N,), SMCInfo)."""
    key_init, key_loop, key_final = jax.random.split(rng_key, 3)
    step = build_kernel(data, model, settings)

    def cond(carry: tuple[SMCState, jax.Array]) -> jax.Array:
        state, _ = carry
        going: jax.Array = (state.tempered.tempering_param < 1.0) & (state.num_steps < settings.max_tempering_steps)
        return going

    def body(carry: tuple[SMCState, jax.Array]) -> tuple[SMCState, jax.Array]:
        state, key = carry
        key, key_step = jax.random.split(key)
        state, _ = step(key_step, state)
        return state, key

    state, _ = jax.lax.while_loop(cond, body, (init(key_init, data, model, settings), key_loop))
    if settings.final_mcmc_steps:
        state = build_final_kernel(data, model, settings)(key_final, state)
    info = SMCInfo(
        tempering_steps=state.num_steps,
        final_tempering_param=state.tempered.tempering_param,
        log_evidence=state.log_evidence,
        acceptance_rate=state.acceptance_sum / jnp.maximum(state.num_steps, 1),
    )
    return _parts(data, model, settings).positions_of(state.tempered.particles), state.tempered.weights, info


_sample_jit = jax.jit(sample, static_argnums=(2, 3))


def run_smc(
    rng_key: jax.Array,
    data: ObservationData,
    model: ModelConfig,
    settings: SMCSettings,
    features: tuple[str, ...],
    previous: Posterior | None = None,
) -> Posterior:
    """The posterior given every observation in `data`, tempered from the prior (`previous` unused)."""
    z, weights, info = _sample_jit(rng_key, padded(data), model, settings)
    log_p = np.log(np.maximum(np.asarray(weights, np.float64), 1e-300))
    return Posterior(
        log_reward_weights=np.asarray(to_log_weights(z, model))[None],
        log_importance_weights=(log_p - np.log(np.sum(np.exp(log_p))))[None],
        backend=f"smc-{settings.kernel.name}",
        features=features,
        num_observations=data.proxy_features.shape[0],
        info={name: np.asarray(value) for name, value in info._asdict().items()},
    )

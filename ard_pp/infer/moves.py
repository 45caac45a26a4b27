"""MCMC moves for the particle backends (SMC's inner kernel, SIR's rejuvenation), as values.

A move kernel is a small frozen dataclass holding its own settings (`RandomWalk`,
`StudentTIMH`, `HistogramIMH`, `HMC`); its class-level facts (`name`, `moves_particles`) are
`ClassVar`s, not settings. `kernel.build(with_likelihood)` returns a `MoveParts(step, init,
fit_parameters)`: BlackJAX's move step and init, and `fit_parameters(z (N, F), weights (N,))`,
which fits the shared parameters (step sizes, proposals) to the particles at every step. Pass your
own kernel with the same `build` to `SMCConfig(kernel=...)` or `SIRConfig(rejuvenation=...)`.

Every kernel but HMC moves `Particle`s, which carry their log likelihood so that only proposals
evaluate it; HMC needs gradients and moves plain z.

String names ("rmh", "imh", "imh-histogram", "hmc") are for the edges where users type them (CLI,
service, benchmarks): `kernel_from_name`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar, NamedTuple, Protocol

import blackjax
import jax
import jax.numpy as jnp
import numpy as np
from blackjax.types import ArrayTree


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


def histogram_imh(num_bins: int, floor: float, with_likelihood: WithLikelihood) -> MoveParts:
    """Independent MH moves from Π_f h_f, h_f a histogram of feature f's particles on the prior box,
    on `Particle`s: step(key, state, logdensity_fn, log_bin_probabilities), with
    fit_parameters(z, w) -> {"log_bin_probabilities": (F, num_bins)}."""
    imh_kernel = blackjax.irmh.build_kernel()

    def step(
        rng_key: jax.Array, state: MoveState, logdensity_fn: LogDensity, log_bin_probabilities: jax.Array
    ) -> tuple[MoveState, MoveInfo]:
        def propose(key: jax.Array) -> Particle:
            return with_likelihood(histogram_sample(key, log_bin_probabilities))

        def proposal_logdensity(from_state: ParticleState, to_state: ParticleState) -> jax.Array:
            return histogram_log_density(to_state.position.z, log_bin_probabilities)

        moved: tuple[MoveState, MoveInfo] = imh_kernel(rng_key, state, logdensity_fn, propose, proposal_logdensity)
        return moved

    def fit_parameters(z: jax.Array, weights: jax.Array) -> dict[str, jax.Array]:
        return {"log_bin_probabilities": histogram_fit(z, weights, num_bins, floor)}

    return MoveParts(step, blackjax.irmh.init, fit_parameters)


# --- Kernels as values -----------------------------------------------------------------------------

WithLikelihood = Callable[[jax.Array], Particle]
# A log density of a move's position: a `Particle` or a plain z (F,), as the kernel moves.
LogDensity = Callable[..., jax.Array]


class MoveState(Protocol):
    """A BlackJAX MCMC state as the backends read it (RWState, HMCState, ...)."""

    @property
    def position(self) -> ArrayTree: ...


class ParticleState(Protocol):
    """The state of a kernel that moves `Particle`s (what proposal densities read)."""

    @property
    def position(self) -> Particle: ...


class MoveInfo(Protocol):
    """A BlackJAX MCMC step's info as the backends read it."""

    @property
    def acceptance_rate(self) -> jax.Array: ...


class MoveParts(NamedTuple):
    """What a move kernel builds for the particle backends (BlackJAX's `mcmc_step_fn`,
    `mcmc_init_fn` and the parameters they share).

    Attributes:
      step: `step(rng_key, state, logdensity_fn, **parameters) -> (state, info)`, one move.
      init: `init(position, logdensity_fn) -> state`.
      fit_parameters: `fit_parameters(z (N, F), weights (N,)) -> parameters`: the keyword
        arguments of `step` (step sizes, proposals) fitted to the weighted particles.
    """

    step: Callable[..., tuple[MoveState, MoveInfo]]
    init: Callable[[ArrayTree, LogDensity], MoveState]
    fit_parameters: Callable[[jax.Array, jax.Array], dict[str, jax.Array]]


class MoveKernel(Protocol):
    """What the particle backends need of a move kernel.

    Attributes:
      name: a short name for reports (the backend's name is "smc-<name>").
      moves_particles: True: moves `Particle`s built with `with_likelihood`; False: moves plain
        z (F,) (HMC).
    """

    name: ClassVar[str]
    moves_particles: ClassVar[bool]

    def build(self, with_likelihood: WithLikelihood) -> MoveParts:
        """The move's `MoveParts(step, init, fit_parameters)`."""
        ...


def random_walk_scale(z: jax.Array, probabilities: jax.Array | None = None) -> jax.Array:
    """The random-walk step (F,) for particles z (N, F): 2.38/√F times their (weighted) sd."""
    if probabilities is None:
        probabilities = jnp.full(z.shape[0], 1.0 / z.shape[0])
    mean = probabilities @ z
    sd = jnp.sqrt(probabilities @ (z - mean) ** 2)
    scale: jax.Array = 2.38 / np.sqrt(z.shape[1]) * jnp.maximum(sd, 1e-3)
    return scale


@dataclass(frozen=True)
class RandomWalk:
    """Random-walk Metropolis with a Gaussian step 2.38/√F times the particles' sd per feature."""

    name: ClassVar[str] = "rmh"
    moves_particles: ClassVar[bool] = True

    def build(self, with_likelihood: WithLikelihood) -> MoveParts:
        rmh_kernel = blackjax.rmh.build_kernel()

        def step(
            rng_key: jax.Array, state: MoveState, logdensity_fn: LogDensity, sigma: jax.Array
        ) -> tuple[MoveState, MoveInfo]:
            def generate(key: jax.Array, particle: Particle) -> Particle:
                return with_likelihood(particle.z + sigma * jax.random.normal(key, sigma.shape))

            moved: tuple[MoveState, MoveInfo] = rmh_kernel(rng_key, state, logdensity_fn, generate)  # symmetric
            return moved

        return MoveParts(step, blackjax.rmh.init, lambda z, w: {"sigma": random_walk_scale(z, w)})


@dataclass(frozen=True)
class StudentTIMH:
    """Independent Metropolis-Hastings from a multivariate Student-t with the particles' mean and
    covariance (times `scale`), with `dof` degrees of freedom (heavier tails than the particles)."""

    scale: float = 1.3
    dof: float = 5.0
    name: ClassVar[str] = "imh"
    moves_particles: ClassVar[bool] = True

    def __post_init__(self) -> None:
        for field, value in (("scale", self.scale), ("dof", self.dof)):
            if not value > 0:
                raise ValueError(f"StudentTIMH.{field} must be positive, got {value}")

    def build(self, with_likelihood: WithLikelihood) -> MoveParts:
        imh_kernel = blackjax.irmh.build_kernel()
        dof = self.dof

        def log_density(z: jax.Array, mean: jax.Array, chol: jax.Array) -> jax.Array:
            # Multivariate t up to a constant (the constant cancels in the MH ratio).
            scaled = jax.scipy.linalg.solve_triangular(chol, z - mean, lower=True)
            return -0.5 * (dof + z.shape[-1]) * jnp.log1p(jnp.sum(scaled**2) / dof)

        def step(
            rng_key: jax.Array, state: MoveState, logdensity_fn: LogDensity, mean: jax.Array, chol: jax.Array
        ) -> tuple[MoveState, MoveInfo]:
            def propose(key: jax.Array) -> Particle:
                key_normal, key_chi2 = jax.random.split(key)
                normal = jax.random.normal(key_normal, mean.shape)
                mixing = jax.random.gamma(key_chi2, dof / 2.0) / (dof / 2.0)
                return with_likelihood(mean + chol @ normal / jnp.sqrt(mixing))

            def proposal_logdensity(from_state: ParticleState, to_state: ParticleState) -> jax.Array:
                return log_density(to_state.position.z, mean, chol)

            moved: tuple[MoveState, MoveInfo] = imh_kernel(rng_key, state, logdensity_fn, propose, proposal_logdensity)
            return moved

        def fit_parameters(z: jax.Array, weights: jax.Array) -> dict[str, jax.Array]:
            mean = weights @ z
            centred = z - mean
            covariance = (weights[:, None] * centred).T @ centred + 1e-6 * jnp.eye(z.shape[1])
            return {"mean": mean, "chol": self.scale * jnp.linalg.cholesky(covariance)}

        return MoveParts(step, blackjax.irmh.init, fit_parameters)


@dataclass(frozen=True)
class HistogramIMH:
    """Independent Metropolis-Hastings from a product over features of histograms of the particles
    on the prior box (`num_bins` equal bins in σ(z)), mixed with the uniform prior (weight
    `floor`, which keeps every bin reachable). A global move that fits this posterior's shape – a
    plateau ending in a steep wall per feature, weak correlations – so most proposals are accepted."""

    num_bins: int = 30
    floor: float = 0.05
    name: ClassVar[str] = "imh-histogram"
    moves_particles: ClassVar[bool] = True

    def __post_init__(self) -> None:
        check_histogram_settings(self.num_bins, self.floor)

    def build(self, with_likelihood: WithLikelihood) -> MoveParts:
        return histogram_imh(self.num_bins, self.floor, with_likelihood)


@dataclass(frozen=True)
class HMC:
    """HMC with the particles' variance as the inverse mass matrix; `step_size` in units of the
    particles' sd, `num_integration_steps` leapfrog steps per move. Moves plain z (it needs
    gradients of the likelihood, so it cannot use the cached one)."""

    step_size: float = 0.3
    num_integration_steps: int = 8
    name: ClassVar[str] = "hmc"
    moves_particles: ClassVar[bool] = False

    def __post_init__(self) -> None:
        if not self.step_size > 0 or not self.num_integration_steps > 0:
            raise ValueError(
                f"HMC needs a positive step_size and num_integration_steps, got {self.step_size}, "
                f"{self.num_integration_steps}"
            )

    def build(self, with_likelihood: WithLikelihood) -> MoveParts:
        hmc_kernel = blackjax.hmc.build_kernel()
        num_steps = self.num_integration_steps

        def step(
            rng_key: jax.Array,
            state: MoveState,
            logdensity_fn: LogDensity,
            step_size: jax.Array,
            inverse_mass_matrix: jax.Array,
        ) -> tuple[MoveState, MoveInfo]:
            moved: tuple[MoveState, MoveInfo] = hmc_kernel(
                rng_key, state, logdensity_fn, step_size, inverse_mass_matrix, num_steps
            )
            return moved

        def fit_parameters(z: jax.Array, weights: jax.Array) -> dict[str, jax.Array]:
            mean = weights @ z
            variance = jnp.maximum(weights @ (z - mean) ** 2, 1e-6)
            return {"step_size": jnp.asarray(self.step_size), "inverse_mass_matrix": variance}

        return MoveParts(step, blackjax.hmc.init, fit_parameters)


KERNELS: dict[str, Callable[..., MoveKernel]] = {
    "rmh": RandomWalk,
    "imh": StudentTIMH,
    "imh-histogram": HistogramIMH,
    "hmc": HMC,
}


def kernel_from_name(name: str, **settings: float | int) -> MoveKernel:
    """A move kernel from its name ("rmh", "imh", "imh-histogram", "hmc") and its own settings."""
    if name not in KERNELS:
        raise ValueError(f"unknown move kernel {name!r}; known: {', '.join(map(repr, KERNELS))}")
    return KERNELS[name](**settings)


def check_kernel(kernel: object, field: str) -> None:
    """A clear error when `kernel` is not a move kernel."""
    if not callable(getattr(kernel, "build", None)) or not isinstance(getattr(kernel, "moves_particles", None), bool):
        raise ValueError(
            f"{field} must be a move kernel (RandomWalk(), StudentTIMH(), HistogramIMH(), HMC() or one with "
            f"build(with_likelihood) and a class-level moves_particles), got {kernel!r}"
        )


__all__ = [
    "HMC",
    "KERNELS",
    "HistogramIMH",
    "LogDensity",
    "MoveInfo",
    "MoveKernel",
    "MoveParts",
    "MoveState",
    "Particle",
    "ParticleState",
    "RandomWalk",
    "StudentTIMH",
    "WithLikelihood",
    "check_histogram_settings",
    "check_kernel",
    "histogram_fit",
    "histogram_imh",
    "histogram_log_density",
    "histogram_sample",
    "kernel_from_name",
    "random_walk_scale",
]

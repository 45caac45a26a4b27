"""Inference backends behind one interface, all returning a `Posterior`.

    posterior = infer("smc", rng_key, data, model, features)          # default settings
    posterior = infer("sir", rng_key, data, model, features, previous=posterior)

Backends: "sir" (the paper's sequential importance resampling), "smc" (BlackJAX adaptive tempered
SMC; by default with independent-MH moves from per-feature histograms of the particles,
`SMCSettings(kernel=RandomWalk() | StudentTIMH() | HMC())` for other moves), "mcmc" (BlackJAX NUTS
with window adaptation, several chains) and "rwm" (the original's random-walk Metropolis baseline).

Under the convenience `infer`, every backend has the same BlackJAX-style kernel API (key first,
pure, no hidden jit): a state and a per-step info `NamedTuple`, `init(rng_key, data, ...)`, and
`build_kernel(model, settings)` -> `step(rng_key, state, data) -> (state, info)`, with a top-level
function giving the pair as an `Algorithm(init, step)`: `sir.algorithm`, `smc.algorithm`,
`mcmc.nuts_algorithm`, `mcmc.rwm_algorithm` (or `algorithm(model, settings)`, which picks the
backend from the settings' type). The move kernels are values in `ard_pp.infer.moves`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax

from ard_pp.errors import InvalidInputError
from ard_pp.infer import mcmc, moves, sir, smc
from ard_pp.infer.common import Algorithm
from ard_pp.infer.mcmc import NUTSSettings, RWMSettings, run_nuts, run_rwm
from ard_pp.infer.moves import HMC, HistogramIMH, MoveParts, RandomWalk, StudentTIMH, kernel_from_name
from ard_pp.infer.posterior import Posterior
from ard_pp.infer.sir import SIRSettings, run_sir
from ard_pp.infer.smc import SMCSettings, run_smc
from ard_pp.model import ModelConfig, ObservationData

# The settings of one backend; their type says which.
InferenceSettings = SIRSettings | SMCSettings | NUTSSettings | RWMSettings


class Backend(NamedTuple):
    """A backend as `infer` runs it: `run(rng_key, data, model, settings, features, previous)` and
    the type of its settings."""

    run: Callable[..., Posterior]
    settings_type: type[InferenceSettings]


BACKENDS: dict[str, Backend] = {
    "sir": Backend(run_sir, SIRSettings),
    "smc": Backend(run_smc, SMCSettings),
    "mcmc": Backend(run_nuts, NUTSSettings),
    "rwm": Backend(run_rwm, RWMSettings),
}


def default_settings(backend: str) -> InferenceSettings:
    """The default settings object of `backend`."""
    if backend not in BACKENDS:
        raise InvalidInputError(f"unknown backend {backend!r}; known: {sorted(BACKENDS)}", "backend")
    return BACKENDS[backend].settings_type()


def backend_of(settings: InferenceSettings) -> str:
    """The name of the backend `settings` are for ("sir", "smc", "mcmc" or "rwm").

    Raises:
      InvalidInputError: not the settings of any backend (a ValueError).
    """
    for name, backend in BACKENDS.items():
        if type(settings) is backend.settings_type:
            return name
    known = ", ".join(backend.settings_type.__name__ for backend in BACKENDS.values())
    raise InvalidInputError(f"inference settings must be one of {known}, got {type(settings).__name__}", "inference")


def algorithm(
    model: ModelConfig, settings: InferenceSettings
) -> (
    Algorithm[sir.SIRState, sir.SIRInfo]
    | Algorithm[smc.SMCState, smc.SMCInfo]
    | Algorithm[mcmc.NUTSState, mcmc.NUTSInfo]
    | Algorithm[mcmc.RWMState, mcmc.RWMInfo]
):
    """The `(init, step)` pair of the backend `settings` are for (see the backend modules)."""
    if isinstance(settings, SIRSettings):
        return sir.algorithm(model, settings)
    if isinstance(settings, SMCSettings):
        return smc.algorithm(model, settings)
    if isinstance(settings, NUTSSettings):
        return mcmc.nuts_algorithm(model, settings)
    if isinstance(settings, RWMSettings):
        return mcmc.rwm_algorithm(model, settings)
    raise InvalidInputError(f"no backend takes {type(settings).__name__}", "settings")


def infer(
    backend: str,
    rng_key: jax.Array,
    data: ObservationData,
    model: ModelConfig,
    features: tuple[str, ...],
    settings: InferenceSettings | None = None,
    previous: Posterior | None = None,
) -> Posterior:
    """The posterior over θ = log w given `data`.

    Args:
      backend: "sir", "smc", "mcmc" or "rwm" (`backend_of(settings)` names the one of settings).
      data: every observation so far, unpadded (N >= 1).
      features: feature names of the last axis (len F).
      settings: the backend's settings (its defaults when None).
      previous: the last posterior; SIR continues from it, the others start afresh.

    Raises:
      ValueError: unknown backend, settings of the wrong type (both InvalidInputError), or no
        observations.
    """
    if backend not in BACKENDS:
        raise InvalidInputError(f"unknown backend {backend!r}; known: {sorted(BACKENDS)}", "backend")
    run, settings_type = BACKENDS[backend]
    settings = settings_type() if settings is None else settings
    if not isinstance(settings, settings_type):
        raise InvalidInputError(
            f"backend {backend!r} takes {settings_type.__name__}, got {type(settings).__name__}", "settings"
        )
    if data.proxy_features.shape[0] < 1:
        raise ValueError("inference needs at least one observation")
    if data.proxy_features.shape[-1] != len(features):
        raise ValueError(f"data has {data.proxy_features.shape[-1]} features, names given for {len(features)}")
    return run(rng_key, data, model, settings, tuple(features), previous)


__all__ = [
    "Algorithm",
    "BACKENDS",
    "Backend",
    "HMC",
    "HistogramIMH",
    "InferenceSettings",
    "MoveParts",
    "RandomWalk",
    "StudentTIMH",
    "kernel_from_name",
    "mcmc",
    "moves",
    "sir",
    "smc",
    "NUTSSettings",
    "Posterior",
    "RWMSettings",
    "SIRSettings",
    "SMCSettings",
    "algorithm",
    "backend_of",
    "default_settings",
    "infer",
]

"""Inference backends behind one interface, all returning a `Posterior`.

    posterior = infer("smc", rng_key, data, model, features)          # default settings
    posterior = infer("sir", rng_key, data, model, features, previous=posterior)

Backends: "sir" (the paper's sequential importance resampling), "smc" (BlackJAX adaptive tempered
SMC; by default with independent-MH moves from per-feature histograms of the particles,
`SMCConfig(kernel=RandomWalk() | StudentTIMH() | HMC())` for other moves), "mcmc" (BlackJAX NUTS
with window adaptation, several chains) and "rwm" (the original's random-walk Metropolis baseline).

Under the convenience `infer`, every backend has the same BlackJAX-style kernel API (key first,
pure, no hidden jit): a state and a per-step info `NamedTuple`, `init(rng_key, data, ...)`, and
`build_kernel(model, config)` -> `step(rng_key, state, data) -> (state, info)`, with a top-level
function giving the pair as an `Algorithm(init, step)`: `sir.algorithm`, `smc.algorithm`,
`mcmc.nuts_algorithm`, `mcmc.rwm_algorithm` (or `algorithm(model, config)`, which picks the
backend from the config's type). The move kernels are values in `ard_pp.infer.moves`.

The names of ard-pp <= 0.1 (`SIRSettings`, `SMCSettings`, `NUTSSettings`, `RWMSettings`,
`InferenceSettings`, `default_settings`, `infer(..., settings=...)`) still work for one release,
with a DeprecationWarning.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import NamedTuple

import jax

from ard_pp.deprecation import renamed_attribute, renamed_keywords
from ard_pp.errors import InvalidInputError
from ard_pp.infer import mcmc, moves, sir, smc
from ard_pp.infer.common import Algorithm
from ard_pp.infer.mcmc import NUTSConfig, RWMConfig, run_nuts, run_rwm
from ard_pp.infer.moves import HMC, HistogramIMH, MoveParts, RandomWalk, StudentTIMH, kernel_from_name
from ard_pp.infer.posterior import Posterior
from ard_pp.infer.sir import SIRConfig, run_sir
from ard_pp.infer.smc import SMCConfig, run_smc
from ard_pp.model import ModelConfig, ObservationData

# The config of one backend; its type says which.
InferenceConfig = SIRConfig | SMCConfig | NUTSConfig | RWMConfig


class Backend(NamedTuple):
    """A backend as `infer` runs it: `run(rng_key, data, model, config, features, previous)` and
    the type of its config."""

    run: Callable[..., Posterior]
    config_type: type[InferenceConfig]

    @property
    def settings_type(self) -> type[InferenceConfig]:
        """Deprecated name of `config_type`."""
        warnings.warn(
            "Backend.settings_type is deprecated and will be removed in the next release; use Backend.config_type",
            DeprecationWarning,
            stacklevel=2,
        )
        return self.config_type


BACKENDS: dict[str, Backend] = {
    "sir": Backend(run_sir, SIRConfig),
    "smc": Backend(run_smc, SMCConfig),
    "mcmc": Backend(run_nuts, NUTSConfig),
    "rwm": Backend(run_rwm, RWMConfig),
}


def default_config(backend: str) -> InferenceConfig:
    """The default config of `backend`."""
    if backend not in BACKENDS:
        raise InvalidInputError(f"unknown backend {backend!r}; known: {sorted(BACKENDS)}", "backend")
    return BACKENDS[backend].config_type()


def backend_of(config: InferenceConfig) -> str:
    """The name of the backend `config` is for ("sir", "smc", "mcmc" or "rwm").

    Raises:
      InvalidInputError: not the settings of any backend (a ValueError).
    """
    for name, backend in BACKENDS.items():
        if type(config) is backend.config_type:
            return name
    known = ", ".join(backend.config_type.__name__ for backend in BACKENDS.values())
    raise InvalidInputError(f"inference settings must be one of {known}, got {type(config).__name__}", "inference")


def algorithm(
    model: ModelConfig, config: InferenceConfig
) -> (
    Algorithm[sir.SIRState, sir.SIRInfo]
    | Algorithm[smc.SMCState, smc.SMCInfo]
    | Algorithm[mcmc.NUTSState, mcmc.NUTSInfo]
    | Algorithm[mcmc.RWMState, mcmc.RWMInfo]
):
    """The `(init, step)` pair of the backend `config` is for (see the backend modules)."""
    if isinstance(config, SIRConfig):
        return sir.algorithm(model, config)
    if isinstance(config, SMCConfig):
        return smc.algorithm(model, config)
    if isinstance(config, NUTSConfig):
        return mcmc.nuts_algorithm(model, config)
    if isinstance(config, RWMConfig):
        return mcmc.rwm_algorithm(model, config)
    raise InvalidInputError(f"no backend takes {type(config).__name__}", "config")


@renamed_keywords(settings="config")
def infer(
    backend: str,
    rng_key: jax.Array,
    data: ObservationData,
    model: ModelConfig,
    features: tuple[str, ...],
    config: InferenceConfig | None = None,
    previous: Posterior | None = None,
) -> Posterior:
    """The posterior over θ = log w given `data`.

    Args:
      backend: "sir", "smc", "mcmc" or "rwm" (`backend_of(config)` names the one `config` is for).
      data: every observation so far, unpadded (N >= 1).
      features: feature names of the last axis (len F).
      config: the backend's config (its defaults when None); `settings=` (its name in ard-pp <= 0.1)
        still works, with a DeprecationWarning.
      previous: the last posterior; SIR continues from it, the others start afresh.

    Raises:
      ValueError: unknown backend, settings of the wrong type (both InvalidInputError), or no
        observations.
    """
    if backend not in BACKENDS:
        raise InvalidInputError(f"unknown backend {backend!r}; known: {sorted(BACKENDS)}", "backend")
    run, config_type = BACKENDS[backend]
    config = config_type() if config is None else config
    if not isinstance(config, config_type):
        raise InvalidInputError(
            f"backend {backend!r} takes {config_type.__name__}, got {type(config).__name__}", "config"
        )
    if data.proxy_features.shape[0] < 1:
        raise ValueError("inference needs at least one observation")
    if data.proxy_features.shape[-1] != len(features):
        raise ValueError(f"data has {data.proxy_features.shape[-1]} features, names given for {len(features)}")
    return run(rng_key, data, model, config, tuple(features), previous)


# Names of ard-pp <= 0.1, resolved for one release with a DeprecationWarning.
_RENAMED = {
    "SIRSettings": "SIRConfig",
    "SMCSettings": "SMCConfig",
    "NUTSSettings": "NUTSConfig",
    "RWMSettings": "RWMConfig",
    "InferenceSettings": "InferenceConfig",
    "default_settings": "default_config",
}


def __getattr__(name: str) -> object:
    return renamed_attribute(__name__, _RENAMED, name, globals())


__all__ = [
    "Algorithm",
    "BACKENDS",
    "Backend",
    "HMC",
    "HistogramIMH",
    "InferenceConfig",
    "MoveParts",
    "RandomWalk",
    "StudentTIMH",
    "kernel_from_name",
    "mcmc",
    "moves",
    "sir",
    "smc",
    "NUTSConfig",
    "Posterior",
    "RWMConfig",
    "SIRConfig",
    "SMCConfig",
    "algorithm",
    "backend_of",
    "default_config",
    "infer",
]

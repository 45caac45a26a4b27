"""Inference backends behind one interface, all returning a `Posterior`.

    posterior = infer("smc", rng_key, data, model, features)          # default settings
    posterior = infer("sir", rng_key, data, model, features, previous=posterior)

Backends: "sir" (the paper's sequential importance resampling), "smc" (BlackJAX adaptive tempered
SMC; by default with independent-MH moves from per-feature histograms of the particles,
`SMCSettings(kernel=RandomWalk() | StudentTIMH() | HMC())` for other moves), "mcmc" (BlackJAX NUTS
with window adaptation, several chains) and "rwm" (the original's random-walk Metropolis baseline).

Under the convenience `infer`, each backend module has BlackJAX-style pure building blocks (key
first, no hidden jit): `sir.init` / `sir.build_kernel`, `smc.init` / `smc.build_kernel` /
`smc.sample`; the move kernels are values in `ard_pp.infer.moves`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax

from ard_pp.infer import moves, sir, smc
from ard_pp.infer.mcmc import NUTSSettings, RWMSettings, run_nuts, run_rwm
from ard_pp.infer.moves import HMC, HistogramIMH, RandomWalk, StudentTIMH, kernel_from_name
from ard_pp.infer.posterior import Posterior
from ard_pp.infer.sir import SIRSettings, run_sir
from ard_pp.infer.smc import SMCSettings, run_smc
from ard_pp.model import ModelConfig, ObservationData

Backend = Callable[..., Posterior]  # run_*(rng_key, data, model, settings, features, previous)

BACKENDS: dict[str, tuple[Backend, type]] = {
    "sir": (run_sir, SIRSettings),
    "smc": (run_smc, SMCSettings),
    "mcmc": (run_nuts, NUTSSettings),
    "rwm": (run_rwm, RWMSettings),
}


def default_settings(backend: str) -> Any:
    """The default settings object of `backend`."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; known: {sorted(BACKENDS)}")
    return BACKENDS[backend][1]()


def infer(
    backend: str,
    rng_key: jax.Array,
    data: ObservationData,
    model: ModelConfig,
    features: tuple[str, ...],
    settings: Any = None,
    previous: Posterior | None = None,
) -> Posterior:
    """The posterior over θ = log w given `data`.

    Args:
      backend: "sir", "smc", "mcmc" or "rwm".
      data: every observation so far, unpadded (N >= 1).
      features: feature names of the last axis (len F).
      settings: the backend's settings (its defaults when None).
      previous: the last posterior; SIR continues from it, the others start afresh.

    Raises:
      ValueError: unknown backend, settings of the wrong type, or no observations.
    """
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; known: {sorted(BACKENDS)}")
    run, settings_type = BACKENDS[backend]
    settings = settings_type() if settings is None else settings
    if not isinstance(settings, settings_type):
        raise ValueError(f"backend {backend!r} takes {settings_type.__name__}, got {type(settings).__name__}")
    if data.proxy_features.shape[0] < 1:
        raise ValueError("inference needs at least one observation")
    if data.proxy_features.shape[-1] != len(features):
        raise ValueError(f"data has {data.proxy_features.shape[-1]} features, names given for {len(features)}")
    return run(rng_key, data, model, settings, tuple(features), previous)


__all__ = [
    "BACKENDS",
    "HMC",
    "HistogramIMH",
    "RandomWalk",
    "StudentTIMH",
    "kernel_from_name",
    "moves",
    "sir",
    "smc",
    "NUTSSettings",
    "Posterior",
    "RWMSettings",
    "SIRSettings",
    "SMCSettings",
    "default_settings",
    "infer",
]

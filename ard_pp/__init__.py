"""ard-pp: probabilistic inference for assisted reward design (He & Dragan, CoRL 2021).

The library is pure JAX: worlds found by name (`ard_pp.env`, `make_world`), batched planning on
any world (`ard_pp.plan`), the observation model, inference, acquisition, evaluation and the
design loop. It performs no I/O at import and changes no JAX setting: `enable_compilation_cache()`
turns JAX's persistent compilation cache on when an application asks. Long calls report progress
to the `ard_pp` loggers at INFO (`logging.basicConfig(level=logging.INFO)` shows it).
"""

from importlib import import_module
from importlib.metadata import PackageNotFoundError, version
from typing import Any

try:
    __version__ = version("ard-pp")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

# Exported lazily (PEP 562), so that `import ard_pp.cli` (and `ard --help`) need not import JAX.
_EXPORTS = {
    "DEFAULT_WORLD": "ard_pp.names",
    "enable_compilation_cache": "ard_pp.compilation_cache",
    "World": "ard_pp.env",
    "installed_worlds": "ard_pp.env",
    "make_world": "ard_pp.env",
    "PlannerConfig": "ard_pp.mpc",
    "PlanResult": "ard_pp.plan",
    "plan_trajectories": "ard_pp.plan",
}


def __getattr__(name: str) -> Any:  # any of the lazily exported objects: a class, a function, a config
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    if name == "PAPER":  # deprecated for one release: the highway's preset, not the library's
        import warnings

        warnings.warn(
            "ard_pp.PAPER is the highway's paper planner and moved to ard_pp.env.highway.PAPER",
            DeprecationWarning,
            stacklevel=2,
        )
        return import_module("ard_pp.env.highway").PAPER
    raise AttributeError(f"module 'ard_pp' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(list(globals()) + list(_EXPORTS))


__all__ = [
    "DEFAULT_WORLD",
    "PlanResult",
    "PlannerConfig",
    "World",
    "enable_compilation_cache",
    "installed_worlds",
    "make_world",
    "plan_trajectories",
]

"""ard-pp: probabilistic inference for assisted reward design (He & Dragan, CoRL 2021).

The library is pure JAX: worlds found by name (`ard_pp.env`, `make_world`), batched planning on
any world (`ard_pp.plan`), the observation model, inference, acquisition, evaluation and the
design loop. It performs no I/O at import.
"""

from ard_pp.env import DEFAULT_WORLD, World, installed_worlds, make_world
from ard_pp.plan import PAPER, PlannerConfig, PlanResult, plan_trajectories

__version__ = "0.1.0"

__all__ = [
    "DEFAULT_WORLD",
    "PAPER",
    "PlanResult",
    "PlannerConfig",
    "World",
    "installed_worlds",
    "make_world",
    "plan_trajectories",
]

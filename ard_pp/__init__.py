"""ard-pp: probabilistic inference for assisted reward design (He & Dragan, CoRL 2021).

The library is pure JAX: worlds (`ard_pp.env`), the batched planner (`ard_pp.plan`) and
pictures (`ard_pp.render`). It performs no I/O at import.
"""

from ard_pp.env import HighwayWorld, World, make_world
from ard_pp.plan import PAPER, PlannerConfig, PlanResult, plan_trajectories

__version__ = "0.1.0"

__all__ = ["PAPER", "HighwayWorld", "PlanResult", "PlannerConfig", "World", "make_world", "plan_trajectories"]

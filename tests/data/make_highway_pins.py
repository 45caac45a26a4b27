"""Writes highway_pins.json: plan, posterior and proposal values of the highway world at fixed seeds.

The pins were taken from the code before the world contract (commit a9743c2) so that
tests/test_highway_pinned.py can prove the highway behaves exactly as before. Re-running this
script on later code overwrites the pins: do so only when a change of the highway is intended.

    .venv/bin/python tests/data/make_highway_pins.py
"""

from __future__ import annotations

import json
import os

import numpy as np

from ard_pp import design
from ard_pp.acquire import AcquisitionConfig
from ard_pp.env.highway import DEFAULT_PLANNER as DEFAULT
from ard_pp.env.highway import INITIAL_TASKS, PAPER, PRESETS, TRUE_WEIGHTS, HighwayWorld
from ard_pp.infer import SIRConfig, SMCConfig
from ard_pp.model import ModelConfig
from ard_pp.plan import plan_trajectories

FAST = PRESETS["quick"]  # the paper's optimiser for 20 steps, as when the pins were written (buckets aside)
PARTICLES = {"sir": 500, "smc": 3000}  # 3000: SMCConfig's default, which wrote the pins


def pins() -> dict:
    world = HighwayWorld()
    tasks = np.concatenate([INITIAL_TASKS, world.deploy_tasks()[[11, 40000]]])
    weights = np.stack([TRUE_WEIGHTS, TRUE_WEIGHTS * np.array([1, 2, 1, 0.1, 1, 3], np.float32)] * 2)
    out = {}
    for name, planner in (("paper", PAPER), ("default", DEFAULT)):
        plans = plan_trajectories(weights, tasks, planner, world)
        out[f"plan_{name}"] = {
            "weights": weights.tolist(),
            "tasks": tasks.tolist(),
            "features": plans.features.tolist(),
            "controls": plans.controls.tolist(),
            "violations": {k: v.tolist() for k, v in plans.violations.items()},
        }
    for backend, settings in (
        ("sir", SIRConfig(num_particles=PARTICLES["sir"], rejuvenation_steps=2)),
        ("smc", SMCConfig(num_particles=PARTICLES["smc"])),
    ):
        config = design.DesignConfig(
            world=world,
            model=ModelConfig(num_normalisers=200, mode="joint"),
            planner=FAST,
            inference=settings,
            acquisition=AcquisitionConfig(num_candidates=8, num_particles=32),
        )
        session = design.start_session(config, seed=5)
        for task in INITIAL_TASKS:
            session = design.simulated_update(session, task[None])
        proposal = design.propose(session, "max_info", top_k=3)
        out[f"session_{backend}"] = {
            "proxies": [record.proxy.tolist() for record in session.history],
            "posterior_mean": session.posterior.mean().tolist(),
            "posterior_sd": session.posterior.sd().tolist(),
            "proposal_tasks": proposal.tasks.tolist(),
            "proposal_scores": proposal.scores.tolist(),
            "proposal_standard_errors": proposal.standard_errors.tolist(),
        }
    return out


if __name__ == "__main__":
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "highway_pins.json")
    with open(path, "w") as handle:
        json.dump(pins(), handle)
    print(f"wrote {path}")

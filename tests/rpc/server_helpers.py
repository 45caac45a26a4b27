"""Booting the real server (`ard serve`) on a free port for the service tests."""

from __future__ import annotations

import os

from ard_pp.env.highway import FEATURES, INITIAL_TASKS, TRUE_WEIGHTS
from service.launcher import RunningServer, start_server  # noqa: F401  (re-exported for the tests)

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SMALL_SESSION = {
    "mode": "joint",
    "num_normalisers": 60,
    "num_particles": 400,
    "rejuvenation_steps": 2,
    "num_candidates": 4,
    "num_proposal_particles": 8,
    "seed": 7,
    "initial_environments": INITIAL_TASKS.tolist(),
}
TRUE_PROXY = dict(zip(FEATURES, TRUE_WEIGHTS.tolist()))

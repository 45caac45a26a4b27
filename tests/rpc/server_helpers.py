"""Booting the real server (`ard serve`) on a free port for the service tests."""

from __future__ import annotations

import os

from ard_pp.env.highway import FEATURES, INITIAL_TASKS, TRUE_WEIGHTS
from ard_pp_service.launcher import SMALL_SESSION as SMALL
from ard_pp_service.launcher import RunningServer, start_server  # noqa: F401  (re-exported for the tests)

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
# The highway's `quick` planner (tests/conftest.py's fast_planner): the tests exercise the service,
# not the default planner's plans, and share its compiled programs with the in-process tests.
SMALL_SESSION = {**SMALL, "mode": "joint", "initial_environments": INITIAL_TASKS.tolist(), "planner": "quick"}
TRUE_PROXY = dict(zip(FEATURES, TRUE_WEIGHTS.tolist()))

"""Lavaland whose every chunk takes `DELAY_S` longer (a pause before planning): a chunk that is
certainly still running when a test kills its worker (tests/test_process_executor.py). Importable
by name, so spawned worker processes can unpickle it."""

import time
from dataclasses import dataclass

from ard_pp.env.lavaland import LavalandWorld

DELAY_S = 1.5


@dataclass(frozen=True)
class SlowLavaland(LavalandWorld):
    def plan_chunk(self, planner, weights, tasks):
        time.sleep(DELAY_S)
        return super().plan_chunk(planner, weights, tasks)

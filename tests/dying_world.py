"""A test-only world whose first planned chunk kills its process, for the executors' fault tests.

It lives in its own small module (not a test file) so Ray workers can import it by reference
(`tests.dying_world`, with the project root on their PYTHONPATH) without importing pytest's tests.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class DiesOnceWorld:
    """Plans exactly like `world`, except that the first chunk planned by any process creates
    `marker` (holding its pid) and ends that process with `os._exit(1)`: a worker lost mid-task.
    Every later chunk (the retried one included) finds the marker and plans normally.

    Attributes:
      world: the world planned (everything but `plan_chunk` is its own).
      marker: a path that does not exist yet; created atomically, so exactly one chunk dies.
    """

    world: Any
    marker: str

    def __getattr__(self, name: str):
        # Only reached for names the wrapper lacks; never during unpickling's dunder look-ups.
        if name.startswith("__") or name in ("world", "marker"):
            raise AttributeError(name)
        return getattr(self.world, name)

    def plan_chunk(self, planner, weights, tasks):
        try:
            descriptor = os.open(self.marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            return self.world.plan_chunk(planner, weights, tasks)
        os.write(descriptor, str(os.getpid()).encode())
        os.close(descriptor)
        os._exit(1)

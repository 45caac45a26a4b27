"""The servers' heap and Python's cyclic garbage collector.

A full collection scans every tracked object: in a server that has imported JAX and compiled its
planners that is ~300,000 objects, and each full collection held the GIL for 15-50 ms, every
request of the process waiting (seen as 100 ms+ slider redraws with 8 participants at once). The
objects alive once a server has started (modules, JAX's traced and compiled functions) live as long
as it does, so they are moved out of the collector's sight (`gc.freeze`); what requests create is
collected as before.
"""

from __future__ import annotations

import gc
import logging
import time

log = logging.getLogger(__name__)


def freeze_startup_heap(stage: str) -> int:
    """Collect once, then exempt every object alive now from later collections (`gc.freeze`);
    returns how many objects are exempt. Call it from a server's main program once it has started
    (and again after its warm-up), never from the library: it concerns the whole process."""
    started = time.perf_counter()
    gc.collect()
    gc.freeze()
    frozen = gc.get_freeze_count()
    milliseconds = 1000 * (time.perf_counter() - started)
    log.debug("%s: %d objects exempt from garbage collection (%.0f ms)", stage, frozen, milliseconds)
    return frozen

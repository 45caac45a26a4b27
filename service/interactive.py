"""Where interactive plans run: inline, on the calling (interactive) thread.

A PlanTrajectories call plans a handful of pairs. The local executor's per-call thread pool costs
more than planning one pair does (measured: Lavaland 1.4 ms -> 0.35 ms a plan, the highway's default
planner 3.6 ms -> 0.8 ms in-process), and the interactive pool's threads already run calls side by
side. Chunks are cut as for any executor (`ard_pp.plan.chunk_plan`, one piece): a single pair runs
in the planner's smallest bucket, and per-row results do not depend on the bucket.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from numpy.typing import NDArray

from ard_pp.env import World
from ard_pp.executors import Chunk, ChunkOutputs, padded_rows, run_chunk


class InlineExecutor:
    """An `ard_pp.executors.Executor` that plans every chunk in turn on the calling thread."""

    name = "inline"

    @property
    def parallelism(self) -> int:
        return 1

    def pieces_for(self, planner: Any) -> int:
        return 1

    def map_chunks(
        self,
        world: World,
        planner: Any,
        weights: NDArray[Any],
        tasks: NDArray[Any],
        chunks: Sequence[Chunk],
        on_chunk_done: Callable[[int], None] | None = None,
    ) -> list[ChunkOutputs]:
        outputs: list[ChunkOutputs] = []
        for index, (start, stop, bucket) in enumerate(chunks):
            rows = padded_rows(weights, start, stop, bucket), padded_rows(tasks, start, stop, bucket)
            outputs.append(run_chunk(world, planner, *rows, stop - start))
            if on_chunk_done is not None:
                on_chunk_done(index)
        return outputs

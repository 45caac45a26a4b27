"""Planning on a remote world: batches cut into Plan requests, a few in flight, every streamed
reply block checked before a number is kept.

A Plan stream cut short by UNAVAILABLE is asked again from its first row (Plan is idempotent by
contract), under the connection's `WorldCallPolicy`.
"""

from __future__ import annotations

import contextvars
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ard_pp.env.base import check_chunk_sizes
from ard_pp_service.ard.v1 import world_pb2 as wpb
from ard_pp_service.remote_calls import WorldReplyError
from ard_pp_service.remote_connection import WorldConnection

# One Plan request to send: (make the request for rows start:stop, (start, stop), rows it answers).
PlanJob = tuple[Callable[[int, int], wpb.PlanRequest], tuple[int, int], int]


@dataclass(frozen=True)
class RemotePlanner:
    """How a remote world's planning is cut into requests (the world plans as it likes).

    Timeouts and retries are the connection's (`WorldCallPolicy`), not the planner's.

    Attributes:
      max_pairs_per_request: rows per Plan request (keeps messages far below gRPC's limits).
      max_in_flight: Plan requests outstanding at once.
      chunk_sizes: the contract's batch buckets (one: a request).
      name: "remote".
    """

    max_pairs_per_request: int = 4096
    max_in_flight: int = 2
    name: str = "remote"

    @property
    def chunk_sizes(self) -> tuple[int, ...]:
        return (self.max_pairs_per_request,)

    def __post_init__(self) -> None:
        check_chunk_sizes(self.chunk_sizes)
        if self.max_in_flight < 1:
            raise ValueError(f"max_in_flight must be >= 1, got {self.max_in_flight}")


def check_block(
    endpoint: str, block: wpb.PlanResponse, done: int, num_rows: int, features: tuple[str, ...], num_violations: int
) -> None:
    """WorldReplyError unless a PlanResponse block continues the reply with well-formed arrays."""
    where = f"world endpoint {endpoint}"
    if tuple(block.features) != features:
        raise WorldReplyError(f"{where} answered feature(s) {list(block.features)[:20]}, asked for {list(features)}")
    if block.first_row != done or not 1 <= block.num_rows <= num_rows - done:
        raise WorldReplyError(
            f"{where} sent rows {block.first_row}..{block.first_row + block.num_rows - 1} "
            f"where rows {done}..{num_rows - 1} were due"
        )
    if len(block.feature_sums) != block.num_rows * len(features):
        raise WorldReplyError(
            f"{where} sent {len(block.feature_sums)} feature sums for {block.num_rows} rows x {len(features)} features"
        )
    if len(block.violation_counts) != block.num_rows * num_violations:
        raise WorldReplyError(
            f"{where} sent {len(block.violation_counts)} violation counts for {block.num_rows} rows x "
            f"{num_violations} violations"
        )


def plan_rows(
    connection: WorldConnection, request: wpb.PlanRequest, num_rows: int, num_violations: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Send one Plan request and gather its streamed blocks: (sums (R, F), violation counts (R, V))."""
    num_features = len(request.features)

    def gather() -> tuple[NDArray[np.float64], NDArray[np.float64], int]:
        sums = np.empty((num_rows, num_features))
        counts = np.empty((num_rows, num_violations))
        done = 0
        stream = connection.stub.Plan(
            request, timeout=connection.timeout(connection.policy.plan_timeout_s), metadata=connection.metadata
        )
        for block in stream:
            check_block(connection.endpoint, block, done, num_rows, tuple(request.features), num_violations)
            rows = slice(done, done + block.num_rows)
            sums[rows] = np.asarray(block.feature_sums).reshape(block.num_rows, num_features)
            counts[rows] = np.asarray(block.violation_counts).reshape(block.num_rows, num_violations)
            done += block.num_rows
        return sums, counts, done

    sums, counts, done = connection.retrying("Plan", gather)
    where = f"world endpoint {connection.endpoint}"
    if done != num_rows:
        raise WorldReplyError(f"{where} answered {done} of {num_rows} planned rows")
    bad = ~np.isfinite(sums)
    if bad.any() or not np.isfinite(counts).all():
        row = int(np.argwhere(bad)[0][0]) if bad.any() else 0
        raise WorldReplyError(f"{where} answered non-finite numbers (row {row})")
    if (counts < 0).any():
        raise WorldReplyError(f"{where} answered negative violation counts")
    return sums, counts


def run_jobs(
    connection: WorldConnection,
    planner: RemotePlanner,
    jobs: list[PlanJob],
    total_rows: int,
    num_violations: int,
    progress: Callable[[int, int], None] | None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Run the Plan requests `jobs`, `planner.max_in_flight` at a time, in the caller's context (its
    deadline included); their sums and counts in job order. The first failure stops the rest."""
    context = contextvars.copy_context()  # the deadline reaches the request threads
    done = 0
    lock = threading.Lock()

    def run(job: PlanJob) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        nonlocal done
        make, (start, stop), rows = job
        result = plan_rows(connection, make(start, stop), rows, num_violations)
        with lock:
            done += rows
            if progress is not None:
                progress(done, total_rows)
        return result

    with ThreadPoolExecutor(max_workers=min(planner.max_in_flight, len(jobs))) as pool:
        futures = [pool.submit(context.copy().run, run, job) for job in jobs]
        try:
            parts = [f.result() for f in futures]
        except BaseException:
            for f in futures:
                f.cancel()  # stop asking the world: nothing queued is sent
            raise
    sums: NDArray[Any] = np.concatenate([p[0] for p in parts])
    counts: NDArray[Any] = np.concatenate([p[1] for p in parts])
    return sums, counts

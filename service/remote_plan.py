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
# What planned rows come back as: feature sums (R, F), violation counts (R, V) and, when asked for,
# scene positions (R, K, 2) (K = H + 1 positions per row), else None.
PlannedRows = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64] | None]


@dataclass(frozen=True)
class RemotePlanner:
    """How a remote world's planning is cut into requests (the world plans as it likes).

    Timeouts and retries are the connection's (`WorldCallPolicy`), not the planner's.

    Attributes:
      max_pairs_per_request: rows per Plan request (keeps messages far below gRPC's limits).
      max_in_flight: Plan requests outstanding at once.
      include_positions: also ask for each row's scene positions (PlanRequest.include_positions; only
        of a world with a scene): the plan's states are then those positions (B, H + 1, 2).
        Interactive plans ask for them; the many rows of a proposal do not.
      chunk_sizes: the contract's batch buckets (one: a request).
      name: "remote".
    """

    max_pairs_per_request: int = 4096
    max_in_flight: int = 2
    include_positions: bool = False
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


def block_positions(endpoint: str, block: wpb.PlanResponse, steps: int | None) -> NDArray[np.float64]:
    """A block's positions (rows, K, 2), K the same in every block (`steps`, once known).

    Raises:
      WorldReplyError: positions that are not (x, y) pairs of K >= 1 steps per row, or not finite.
    """
    where = f"world endpoint {endpoint}"
    per_row, remainder = divmod(len(block.positions), 2 * block.num_rows)
    if remainder or per_row < 1 or (steps is not None and per_row != steps):
        expected = f"{steps} steps" if steps is not None else "the same number of (x, y) steps"
        raise WorldReplyError(
            f"{where} sent {len(block.positions)} position numbers for {block.num_rows} rows ({expected} per row)"
        )
    positions = np.asarray(block.positions, np.float64).reshape(block.num_rows, per_row, 2)
    if not np.isfinite(positions).all():
        raise WorldReplyError(f"{where} sent non-finite positions")
    return positions


def plan_rows(connection: WorldConnection, request: wpb.PlanRequest, num_rows: int, num_violations: int) -> PlannedRows:
    """Send one Plan request and gather its streamed blocks: sums (R, F), violation counts (R, V)
    and, where the request includes positions, positions (R, K, 2)."""
    num_features = len(request.features)

    def gather() -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64] | None, int]:
        sums = np.empty((num_rows, num_features))
        counts = np.empty((num_rows, num_violations))
        positions: list[NDArray[np.float64]] = []
        done = 0
        stream = connection.stub.Plan(
            request, timeout=connection.timeout(connection.policy.plan_timeout_s), metadata=connection.metadata
        )
        for block in stream:
            check_block(connection.endpoint, block, done, num_rows, tuple(request.features), num_violations)
            rows = slice(done, done + block.num_rows)
            sums[rows] = np.asarray(block.feature_sums).reshape(block.num_rows, num_features)
            counts[rows] = np.asarray(block.violation_counts).reshape(block.num_rows, num_violations)
            if request.include_positions:
                steps = positions[0].shape[1] if positions else None
                positions.append(block_positions(connection.endpoint, block, steps))
            done += block.num_rows
        return sums, counts, np.concatenate(positions) if positions else None, done

    sums, counts, positions, done = connection.retrying("Plan", gather)
    where = f"world endpoint {connection.endpoint}"
    if done != num_rows:
        raise WorldReplyError(f"{where} answered {done} of {num_rows} planned rows")
    bad = ~np.isfinite(sums)
    if bad.any() or not np.isfinite(counts).all():
        row = int(np.argwhere(bad)[0][0]) if bad.any() else 0
        raise WorldReplyError(f"{where} answered non-finite numbers (row {row})")
    if (counts < 0).any():
        raise WorldReplyError(f"{where} answered negative violation counts")
    return sums, counts, positions


def run_jobs(
    connection: WorldConnection,
    planner: RemotePlanner,
    jobs: list[PlanJob],
    total_rows: int,
    num_violations: int,
    progress: Callable[[int, int], None] | None,
) -> PlannedRows:
    """Run the Plan requests `jobs`, `planner.max_in_flight` at a time, in the caller's context (its
    deadline included); their sums, counts and positions in job order. The first failure stops the rest.

    Raises:
      WorldReplyError: also where positions were asked for and blocks differ in their steps per row.
    """
    context = contextvars.copy_context()  # the deadline reaches the request threads
    done = 0
    lock = threading.Lock()

    def run(job: PlanJob) -> PlannedRows:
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
    located = [p[2] for p in parts if p[2] is not None]
    if not located:
        return sums, counts, None
    if len(located) != len(parts) or len({p.shape[1] for p in located}) != 1:
        raise WorldReplyError(f"world endpoint {connection.endpoint} sent positions of differing lengths")
    return sums, counts, np.concatenate(located)

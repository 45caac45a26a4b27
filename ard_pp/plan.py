"""Batched planning on any world: (weights, environment) pairs in, trajectories and feature sums out.

`plan_trajectories` cuts a batch of any size into the fixed-size chunks the world's planner is
compiled for (`chunk_plan`) and hands them to an executor (`ard_pp.executors`: threads and local
devices, or Ray), passed explicitly as `executor=` (a fresh `LocalExecutor()` without one). Each
chunk is planned by the world itself (`World.plan_chunk`): the highway with the MPC of
`ard_pp.mpc`, Lavaland exactly by dynamic programming, a remote world over gRPC.

Progress goes to the `ard_pp.plan` logger at INFO (never printed): a line when a batch starts, a
line each time another 1/`PROGRESS_STEPS` of it is done, and one with the total time (at most
`PROGRESS_STEPS` + 1 lines a call). The library adds no handler;
`logging.basicConfig(level=logging.INFO)` shows them.

Planning is typed by the world's planner: `plan_trajectories(weights, tasks, planner, world)` takes
the settings of *that* world's planner (`World[P]` and a `P`; `world.default_planner` when
omitted). This module knows no planner of its own: the MPC's `PlannerConfig` and its builders are
in `ard_pp.mpc`, the highway's presets in `ard_pp.env.highway` (the names once re-exported here
still resolve for one release, with a DeprecationWarning).
"""

from __future__ import annotations

import importlib
import logging
import time
import warnings
from collections.abc import Callable, Iterable
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ard_pp.deprecation import renamed_keywords
from ard_pp.env.base import (
    BatchPlanningWorld,
    HostOrDeviceArray,
    Planner,
    ProductPlanningWorld,
    World,
    plans_batches,
    plans_products,
)
from ard_pp.executors import Executor, resolve_executor
from ard_pp.validation import check_same_batch, check_tasks, check_weights

log = logging.getLogger(__name__)
PROGRESS_STEPS = 8  # a planning call logs its progress in eighths: at most 7 lines between start and end
# Calls of fewer pairs (a slider's re-plan, a fan of posterior draws: the service plans one per
# slider release) log at DEBUG, unless they take LONG_CALL_S (a first compilation); larger ones at INFO.
INFO_FROM_PAIRS = 16
LONG_CALL_S = 1.0


class PlanResult(NamedTuple):
    """Planned trajectories of a batch of (weights, environment) pairs.

    Attributes:
      controls: executed controls (B, H, control_dim) (Lavaland: the action index).
      states: visited states (B, H + 1, state_dim), start state first (Lavaland: (row, col)).
      features: summed features Φ (B, num_features).
      violations: violation name -> per-trajectory step counts (B,) int32.
    """

    controls: NDArray[Any]
    states: NDArray[Any]
    features: NDArray[Any]
    violations: dict[str, NDArray[Any]]

    def rewards(self, weights: ArrayLike) -> NDArray[Any]:
        """Rewards w·Φ (B,) of these trajectories under `weights` (num_features,) or (B, num_features)."""
        rewards: NDArray[Any] = np.sum(np.asarray(weights, dtype=np.float32) * self.features, axis=-1)
        return rewards


def chunk_plan(batch_size: int, chunk_sizes: tuple[int, ...], num_pieces: int = 1) -> list[tuple[int, int, int]]:
    """How a batch is cut into compiled buckets: a list of (start, stop, bucket) rows.

    The batch is first split into `num_pieces` near-equal pieces (one per worker thread), then each
    piece into chunks of the smallest bucket that holds the rest of it, or of the largest bucket.
    Each chunk runs padded to its bucket.
    """
    piece = -(-batch_size // max(1, min(num_pieces, batch_size)))
    chunks: list[tuple[int, int, int]] = []
    for piece_start in range(0, batch_size, piece):
        piece_stop = min(piece_start + piece, batch_size)
        start = piece_start
        while start < piece_stop:
            remaining = piece_stop - start
            bucket = next((size for size in chunk_sizes if size >= remaining), chunk_sizes[-1])
            stop = min(start + bucket, piece_stop)
            chunks.append((start, stop, bucket))
            start = stop
    return chunks


@renamed_keywords(config="planner")
def plan_trajectories[P: Planner](
    weights: ArrayLike,
    tasks: ArrayLike,
    planner: P | None = None,
    world: World[P] | None = None,
    progress: Callable[[int, int], None] | None = None,
    executor: Executor | None = None,
) -> PlanResult:
    """Plan one trajectory per (weights[i], tasks[i]) pair on `world`.

    Args:
      weights: reward weights (B, F) in the world's feature order (or (F,) for one pair).
      tasks: environments (B, task_dim) (or (task_dim,)).
      planner: the world's planner settings; `world.default_planner` when omitted (`config=`, its
        name in ard-pp <= 0.1, still works with a DeprecationWarning).
      world: the world; the default world (`ard_pp.env.DEFAULT_WORLD`) when omitted.
      progress: optional callback(done, total) called as chunks finish (it may raise to cancel).
        Progress is also logged to the `ard_pp.plan` logger at INFO.
      executor: where the chunks run (`ard_pp.executors`); a fresh `LocalExecutor()` (threads
        over the local devices) when omitted.

    Returns:
      PlanResult with NumPy arrays of batch size B.

    Raises:
      ValueError: on wrong shapes, mismatched batch sizes, non-finite inputs or environments the
        world does not accept.
    """
    world, planner = _world_and_planner(world, planner)
    weights = check_weights(world, weights)
    tasks = check_tasks(world, tasks)
    check_same_batch(weights=weights, tasks=tasks)
    return _plan_checked(weights, tasks, planner, world, progress, executor)


def _world_and_planner[P: Planner](world: World[P] | None, planner: P | None) -> tuple[World[P], P]:
    from ard_pp.env import default_world

    chosen: World[P] = world if world is not None else default_world()
    return chosen, (planner if planner is not None else chosen.default_planner)


def build_progress_fn(
    world: World, total: int, progress: Callable[[int, int], None] | None = None, num_chunks: int | None = None
) -> tuple[Callable[[int, int], None], Callable[[], None]]:
    """Logging for one planning call of `total` pairs on `world`: logs its start line at once and
    returns (on_progress(done, total), finish()). Calls of fewer than `INFO_FROM_PAIRS` pairs log
    at DEBUG (their end line at INFO if they took `LONG_CALL_S` or more).

    `on_progress` logs a line when `done` passes the next 1/`PROGRESS_STEPS` of the batch (not at
    the end: `finish` has that line, with the total time), then calls `progress`.
    """
    started = time.perf_counter()
    chunks = f" in {num_chunks} chunk{'s' if num_chunks != 1 else ''}" if num_chunks is not None else ""
    level = logging.INFO if total >= INFO_FROM_PAIRS else logging.DEBUG
    log.log(level, "planning %d pairs on %s%s", total, world.name, chunks)
    reported = 0

    def on_progress(done: int, of: int) -> None:
        nonlocal reported
        step = done * PROGRESS_STEPS // max(of, 1)
        if step > reported and done < of:
            reported = step
            log.log(level, "planning %d pairs on %s: %d/%d", of, world.name, done, of)
        if progress is not None:
            progress(done, of)

    def finish() -> None:
        seconds = time.perf_counter() - started
        end_level = logging.INFO if seconds >= LONG_CALL_S else level
        log.log(end_level, "planned %d pairs on %s in %.1f s", total, world.name, seconds)

    return on_progress, finish


def _plan_checked[P: Planner](
    weights: NDArray[np.float32],
    tasks: NDArray[np.float32],
    planner: P,
    world: World[P],
    progress: Callable[[int, int], None] | None,
    executor: Executor | None,
) -> PlanResult:
    """`plan_trajectories` on arrays already checked against the world (no second validation)."""
    batch_size = len(weights)
    if plans_batches(world):
        # A world that cuts batches itself (a remote world: into messages).
        on_progress, finish = build_progress_fn(world, batch_size, progress)
        result = _result(world, world.plan_batch(planner, weights, tasks, on_progress))
        finish()
        return result
    executor = resolve_executor(executor)
    chunks = chunk_plan(batch_size, tuple(planner.chunk_sizes), executor.pieces_for(planner))
    on_progress, finish = build_progress_fn(world, batch_size, progress, len(chunks))
    done_rows = 0

    def on_chunk_done(index: int) -> None:
        nonlocal done_rows
        start, stop, _ = chunks[index]
        done_rows += stop - start
        on_progress(done_rows, batch_size)

    parts = executor.map_chunks(world, planner, weights, tasks, chunks, on_chunk_done)
    result = _result(world, [np.concatenate(column) for column in zip(*parts)])
    finish()
    return result


def _result(world: World, outputs: Iterable[HostOrDeviceArray]) -> PlanResult:
    controls, states, features, counts = (np.asarray(x) for x in outputs)
    violations = {name: counts[:, i] for i, name in enumerate(world.violation_names)}
    return PlanResult(controls=controls, states=states, features=features, violations=violations)


@renamed_keywords(config="planner")
def plan_product[P: Planner](
    weights: ArrayLike,
    tasks: ArrayLike,
    planner: P | None = None,
    world: World[P] | None = None,
    progress: Callable[[int, int], None] | None = None,
    executor: Executor | None = None,
    task_major: bool = True,
) -> PlanResult:
    """Plan every (weights p, environment c) pair of P weight vectors and C environments.

    A world with a `plan_product` method (a remote one) gets the product as such, so each
    environment is sent once; any other world plans the P * C explicit pairs.

    Args:
      weights: (P, F); tasks: (C, task_dim); planner, world, progress, executor: as `plan_trajectories`.
      task_major: rows ordered c * P + p (True) or p * C + c (False).

    Returns:
      PlanResult of batch size P * C.
    """
    world, planner = _world_and_planner(world, planner)
    weights = check_weights(world, weights)
    tasks = check_tasks(world, tasks)
    num_weights, num_tasks = len(weights), len(tasks)
    if plans_products(world):
        on_progress, finish = build_progress_fn(world, num_weights * num_tasks, progress)
        outputs = [np.asarray(x) for x in world.plan_product(planner, weights, tasks, on_progress)]
        finish()
        if not task_major:
            order = (np.arange(num_tasks)[None, :] * num_weights + np.arange(num_weights)[:, None]).reshape(-1)
            outputs = [x[order] for x in outputs]
        return _result(world, outputs)
    if task_major:
        pairs = np.tile(weights, (num_tasks, 1)), np.repeat(tasks, num_weights, axis=0)
    else:
        pairs = np.repeat(weights, num_tasks, axis=0), np.tile(tasks, (num_weights, 1))
    # The rows are tilings of checked arrays: planned without checking them again.
    return _plan_checked(*pairs, planner, world, progress, executor)


# Names this module re-exported before it was generic: (module, name there). They resolve for one
# release with a DeprecationWarning; import them from where they live.
_MOVED = {
    "DEFAULT": ("ard_pp.env.highway", "DEFAULT_PLANNER"),
    "PAPER": ("ard_pp.env.highway", "PAPER"),
    "PRESETS": ("ard_pp.env.highway", "PRESETS"),
    "SCREENED": ("ard_pp.env.highway", "SCREENED"),
    "SCREENED_FAST": ("ard_pp.env.highway", "SCREENED_FAST"),
    "MULTISTART_4": ("ard_pp.env.highway", "MULTISTART_4"),
    "MULTISTART_7": ("ard_pp.env.highway", "MULTISTART_7"),
    "PlannerConfig": ("ard_pp.mpc", "PlannerConfig"),
    "build_multistart_solve_fn": ("ard_pp.mpc", "build_multistart_solve_fn"),
    "build_solve_fn": ("ard_pp.mpc", "build_solve_fn"),
    "build_trajectory_fn": ("ard_pp.mpc", "build_trajectory_fn"),
    "compiled_chunk_count": ("ard_pp.mpc", "compiled_chunk_count"),
    "starting_sequences": ("ard_pp.mpc", "starting_sequences"),
}


def __getattr__(name: str) -> object:
    """Deprecated aliases (one release) of the highway's presets and the MPC's names."""
    if name in _MOVED:
        module, new_name = _MOVED[name]
        warnings.warn(
            f"ard_pp.plan.{name} moved to {module}.{new_name} (ard_pp.plan is generic over worlds and their planners)",
            DeprecationWarning,
            stacklevel=2,
        )
        moved: object = getattr(importlib.import_module(module), new_name)
        return moved
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "PROGRESS_STEPS",
    "BatchPlanningWorld",
    "PlanResult",
    "ProductPlanningWorld",
    "build_progress_fn",
    "chunk_plan",
    "plan_product",
    "plan_trajectories",
    "plans_batches",
    "plans_products",
]

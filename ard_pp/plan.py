"""The model-predictive shooting planner of SPEC §3, batched over (weights, task) pairs.

One *solve* optimises an open-loop control sequence over the world's horizon by gradient ascent
on the reward w·Φ(ξ) with an optax optimiser. One *trajectory* executes the first `replan_every`
controls of a solve, re-plans from the true state reached, and so on until the horizon is filled
(the paper preset: plan 10, execute 5, re-plan 10, execute 5).

`build_trajectory_fn` gives the pure function for one (weights, task) pair; `plan_trajectories`
vmaps it in one place and runs it over fixed-size chunks so any batch size reuses the same
compiled code.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ard_pp.env.base import World, rollout, rollout_reward, summed_features, violation_counts
from ard_pp.env.highway import HighwayWorld
from ard_pp.validation import check_same_batch, check_tasks, check_weights


@dataclass(frozen=True)
class PlannerConfig:
    """Static settings of the planner (hashable: a jit static argument).

    Attributes:
      optimizer: the optax transform that drives each solve (it *minimises* the negative reward).
        Reuse one config object: a fresh optimizer instance compiles anew.
      num_steps: optimiser steps per solve.
      replan_every: controls executed from each solve before re-planning; must divide the horizon.
      init_control: the constant initial guess of every control entry (always one start).
      initial_guesses: names of the world's extra starting control sequences
        (`world.control_guesses`); every solve optimises all starts in the same batch and keeps
        the one with the highest planned reward.
      warm_start: re-plans also start from the previous plan shifted by the executed steps.
      replan_num_steps: optimiser steps of the re-plans (None: `num_steps`).
      chunk_sizes: the batch buckets the planner is compiled for, ascending; a batch runs as
        chunks of the smallest bucket that holds it, or of the largest one repeated.
      num_threads: chunks planned concurrently (XLA runs one chunk on one core); None = all cores.
        Not part of the compiled identity: changing it never recompiles.
      name: a label for tables and logs.
    """

    optimizer: optax.GradientTransformation
    num_steps: int = 200
    replan_every: int = 5
    init_control: float = 1e-5
    initial_guesses: tuple[str, ...] = ()
    warm_start: bool = False
    replan_num_steps: int | None = None
    chunk_sizes: tuple[int, ...] = (1, 16, 64, 256)
    num_threads: int | None = field(default=None, compare=False)
    name: str = "custom"

    def __post_init__(self) -> None:
        if self.num_steps < 1:
            raise ValueError(f"num_steps must be >= 1, got {self.num_steps}")
        if self.replan_num_steps is not None and self.replan_num_steps < 1:
            raise ValueError(f"replan_num_steps must be >= 1 or None, got {self.replan_num_steps}")
        if self.replan_every < 1:
            raise ValueError(f"replan_every must be >= 1, got {self.replan_every}")
        if self.num_threads is not None and self.num_threads < 1:
            raise ValueError(f"num_threads must be >= 1 or None, got {self.num_threads}")
        if not self.chunk_sizes or list(self.chunk_sizes) != sorted(set(self.chunk_sizes)) or self.chunk_sizes[0] < 1:
            raise ValueError(f"chunk_sizes must be ascending positive integers, got {self.chunk_sizes}")


# The paper's settings (SPEC §3): Adam(lr 0.03, b1 0.9, b2 0.99, eps 1e-8), 200 steps, start at 1e-5.
PAPER = PlannerConfig(
    optimizer=optax.adam(learning_rate=0.03, b1=0.9, b2=0.99, eps=1e-8),
    num_steps=200,
    replan_every=5,
    init_control=1e-5,
    name="paper",
)
# Candidates for closing the paper preset's optimality gap (issue 6), measured side by side by
# benchmarks/bench_planner.py. Neither reaches the long solve's quality at the paper's cost yet,
# so the paper preset stays the default.
MULTISTART_4 = PlannerConfig(
    optimizer=optax.adam(learning_rate=0.1, b1=0.9, b2=0.99, eps=1e-8),
    num_steps=50,
    initial_guesses=("merge_left_brake", "merge_left_accelerate", "accelerate"),
    name="multistart-4x50",
)
MULTISTART_7 = PlannerConfig(
    optimizer=optax.adam(learning_rate=0.1, b1=0.9, b2=0.99, eps=1e-8),
    num_steps=200,
    initial_guesses=("brake", "accelerate", "merge_left", "merge_right", "merge_left_accelerate", "merge_left_brake"),
    name="multistart-7x200",
)
PRESETS: dict[str, PlannerConfig] = {c.name: c for c in (PAPER, MULTISTART_4, MULTISTART_7)}
DEFAULT = PAPER


class PlanResult(NamedTuple):
    """Planned trajectories of a batch of (weights, task) pairs.

    Attributes:
      controls: executed controls (B, H, control_dim).
      states: visited states (B, H + 1, state_dim), start state first.
      features: summed features Φ (B, num_features).
      violations: violation name -> per-trajectory step counts (B,) int32.
    """

    controls: np.ndarray
    states: np.ndarray
    features: np.ndarray
    violations: dict[str, np.ndarray]

    def rewards(self, weights) -> np.ndarray:
        """Rewards w·Φ (B,) of these trajectories under `weights` (num_features,) or (B, num_features)."""
        return np.sum(np.asarray(weights, dtype=np.float32) * self.features, axis=-1)


def build_solve_fn(world: World, config: PlannerConfig, num_steps: int | None = None) -> Callable:
    """The open-loop solve for one (weights, task) pair from one starting control sequence.

    Returns:
      solve(weights (F,), task (task_dim,), state (state_dim,), start_time (), init (H, control_dim))
        -> optimised controls (H, control_dim).
    """
    optimizer = config.optimizer
    num_steps = num_steps or config.num_steps

    def negative_reward(controls, weights, task, state, start_time):
        return -rollout_reward(world, weights, task, state, controls, start_time)

    gradient_fn = jax.grad(negative_reward)

    def solve(weights, task, state, start_time, init):
        def step(carry, _):
            controls, opt_state = carry
            grads = gradient_fn(controls, weights, task, state, start_time)
            updates, opt_state = optimizer.update(grads, opt_state, controls)
            return (optax.apply_updates(controls, updates), opt_state), None

        (controls, _), _ = jax.lax.scan(step, (init, optimizer.init(init)), None, length=num_steps)
        return controls

    return solve


def build_multistart_solve_fn(world: World, config: PlannerConfig, num_steps: int | None = None) -> Callable:
    """Solve from several starting sequences at once and keep the best by the planned reward.

    Returns:
      solve(weights (F,), task, state, start_time, inits (K, H, control_dim))
        -> (best controls (H, control_dim), planned rewards of all K solutions (K,)).
    """
    solve = build_solve_fn(world, config, num_steps)

    def multistart(weights, task, state, start_time, inits):
        plans = jax.vmap(solve, in_axes=(None, None, None, None, 0))(weights, task, state, start_time, inits)
        rewards = jax.vmap(lambda plan: rollout_reward(world, weights, task, state, plan, start_time))(plans)
        return plans[jnp.argmax(rewards)], rewards

    return multistart


def starting_sequences(world: World, config: PlannerConfig, dtype=jnp.float32) -> jax.Array:
    """The starts every solve uses: the constant `init_control`, then the named world guesses.

    Returns:
      (1 + len(config.initial_guesses), H, control_dim).
    """
    constant = jnp.full((1, world.horizon, world.control_dim), config.init_control, dtype=dtype)
    if not config.initial_guesses:
        return constant
    guesses = jnp.asarray(world.control_guesses(config.initial_guesses), dtype=dtype)
    return jnp.concatenate([constant, guesses], axis=0)


def build_trajectory_fn(world: World, config: PlannerConfig) -> Callable:
    """The model-predictive trajectory for one (weights, task) pair.

    Returns:
      trajectory(weights (F,), task (task_dim,)) -> (controls (H, control_dim), states (H + 1, state_dim)).
    """
    horizon, execute = world.horizon, config.replan_every
    if horizon % execute:
        raise ValueError(f"replan_every={execute} must divide the horizon {horizon}")
    first_solve = build_multistart_solve_fn(world, config)
    replan_solve = build_multistart_solve_fn(world, config, config.replan_num_steps)

    def trajectory(weights, task):
        state = world.initial_state(task)
        dtype = state.dtype
        starts = starting_sequences(world, config, dtype)
        executed = []
        plan = None
        for start in range(0, horizon, execute):
            inits = starts
            if config.warm_start and plan is not None:
                # The rest of the previous plan, its last control held for the new tail.
                shifted = jnp.concatenate([plan[execute:], jnp.repeat(plan[-1:], execute, axis=0)])
                inits = jnp.concatenate([starts, shifted[None]], axis=0)
            solve = first_solve if start == 0 else replan_solve
            plan, _ = solve(weights, task, state, jnp.asarray(start, dtype=dtype), inits)
            # Re-plan from the true state reached by the executed part of this plan.
            state = rollout(world, state, plan[:execute])[-1]
            executed.append(plan[:execute])
        controls = jnp.concatenate(executed, axis=0)
        return controls, rollout(world, world.initial_state(task), controls)

    return trajectory


@partial(jax.jit, static_argnums=(0, 1))
def _plan_chunk(world: World, config: PlannerConfig, weights: jax.Array, tasks: jax.Array):
    """Batched planning of one chunk: weights (C, F), tasks (C, task_dim), C a bucket size."""
    trajectory = build_trajectory_fn(world, config)

    def one(weights, task):
        controls, states = trajectory(weights, task)
        features = summed_features(world, task, states, controls)
        return controls, states, features, violation_counts(world, task, states, controls)

    return jax.vmap(one)(weights, tasks)


def chunk_plan(batch_size: int, chunk_sizes: tuple[int, ...], num_pieces: int = 1) -> list[tuple[int, int, int]]:
    """How a batch is cut into compiled buckets: a list of (start, stop, bucket) rows.

    The batch is first split into `num_pieces` near-equal pieces (one per worker thread), then each
    piece into chunks of the smallest bucket that holds the rest of it, or of the largest bucket.
    Each chunk runs padded to its bucket.
    """
    piece = -(-batch_size // max(1, min(num_pieces, batch_size)))
    chunks = []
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


def _padded(array: np.ndarray, start: int, stop: int, bucket: int) -> np.ndarray:
    """Rows start:stop of `array`, padded to `bucket` rows by repeating the last real row."""
    rows = array[start:stop]
    pad = np.repeat(array[stop - 1 : stop], bucket - (stop - start), axis=0)
    return np.concatenate([rows, pad])


def plan_trajectories(
    weights,
    tasks,
    config: PlannerConfig | None = None,
    world: World | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> PlanResult:
    """Plan one trajectory per (weights[i], tasks[i]) pair.

    Args:
      weights: reward weights (B, F) in the world's feature order (or (F,) for one pair).
      tasks: environments (B, task_dim) (or (task_dim,)).
      config: planner settings; `PAPER` when omitted.
      world: the world; the highway world with its six core features when omitted.
      progress: optional callback(done, total) called after each chunk.

    Returns:
      PlanResult with NumPy arrays of batch size B.

    Raises:
      ValueError: on wrong shapes, mismatched batch sizes or non-finite inputs.
    """
    config = config or DEFAULT
    world = world or HighwayWorld()
    weights = check_weights(world, weights)
    tasks = check_tasks(world, tasks)
    batch_size = check_same_batch(weights=weights, tasks=tasks)

    # Chunks go round-robin to the local devices (1 CPU, several host devices, or GPUs), and run
    # concurrently from threads: compiled XLA code releases the GIL.
    devices = jax.local_devices()
    num_threads = max(config.num_threads or os.cpu_count() or 1, len(devices))
    chunks = chunk_plan(batch_size, config.chunk_sizes, num_threads)

    def run(index: int) -> list[np.ndarray]:
        start, stop, bucket = chunks[index]
        placement = devices[index % len(devices)]
        weights_chunk = jax.device_put(_padded(weights, start, stop, bucket), placement)
        tasks_chunk = jax.device_put(_padded(tasks, start, stop, bucket), placement)
        out = _plan_chunk(world, config, weights_chunk, tasks_chunk)
        return [np.asarray(x)[: stop - start] for x in out]

    with ThreadPoolExecutor(max_workers=min(num_threads, len(chunks))) as pool:
        futures = [pool.submit(run, index) for index in range(len(chunks))]
        parts = []
        for future, (_, stop, _) in zip(futures, chunks):
            parts.append(future.result())
            if progress is not None:
                progress(stop, batch_size)

    controls, states, features, counts = (np.concatenate(column) for column in zip(*parts))
    violations = {name: counts[:, i] for i, name in enumerate(world.violation_names)}
    return PlanResult(controls=controls, states=states, features=features, violations=violations)


def compiled_chunk_count() -> int:
    """How many (world, config, bucket) variants of the chunk planner have been compiled so far."""
    return _plan_chunk._cache_size()

"""The model-predictive shooting planner (docs/highway.md, "The planner") for any world with differentiable dynamics.

One *solve* optimises an open-loop control sequence over the world's horizon by gradient ascent
on the reward w·Φ(ξ) with an optax optimiser. One *trajectory* executes the first `replan_every`
controls of a solve, re-plans from the true state reached, and so on until the horizon is filled
(the paper preset: plan 10, execute 5, re-plan 10, execute 5).

A `DynamicsWorld` (dynamics, per-step features and violations; optionally named control
guesses) whose planner settings are a `PlannerConfig` (an `MPCWorld`) plans through
`plan_chunk(world, config, weights, tasks)`, the jitted, fixed-shape batch its `World.plan_chunk`
delegates to; `build_trajectory_fn` gives the pure batched function.

This module has no presets of its own: the settings that solve one world well (step counts,
learning rate, which of its named control guesses to start from) are that world's, so an MPC
world supplies its own `PlannerConfig`s as `default_planner` and `planner_presets` (the highway's
are in `ard_pp.env.highway`, the point-mass example's in its module). `PlannerConfig`'s own
defaults are generic: one start from `init_control`, no named guesses, no screening.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import Any, cast

import jax
import jax.numpy as jnp
import optax
from jax.typing import DTypeLike

from ard_pp.env.base import (
    DynamicsWorld,
    check_chunk_sizes,
    has_control_guesses,
    rollout,
    rollout_reward,
    summed_features,
    violation_counts,
)

# solve(weights (F,), task (task_dim,), state (state_dim,), start_time (), init (H, control_dim))
#   -> controls (H, control_dim).
SolveFn = Callable[[jax.Array, jax.Array, jax.Array, jax.Array, jax.Array], jax.Array]
# multistart(weights (C, F), tasks (C, task_dim), states (C, state_dim), start_time (),
#            inits (C, K, H, control_dim)) -> (controls (C, H, control_dim), rewards (C, K')).
MultistartSolveFn = Callable[[jax.Array, jax.Array, jax.Array, jax.Array, jax.Array], tuple[jax.Array, jax.Array]]
# trajectory(weights (C, F), tasks (C, task_dim)) -> (controls (C, H, control_dim), states (C, H + 1, state_dim)).
TrajectoryFn = Callable[[jax.Array, jax.Array], tuple[jax.Array, jax.Array]]
# plan_chunk's outputs: controls (C, H, control_dim), states (C, H + 1, state_dim), feature sums
# (C, F), violation counts (C, V).
ChunkArrays = tuple[jax.Array, jax.Array, jax.Array, jax.Array]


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
      screen_steps, keep_starts: successive halving over the starts. With `keep_starts` set, all
        starts run `screen_steps` steps and only the `keep_starts` best continue to the full count.
      chunk_sizes: the batch buckets the planner is compiled for, ascending; a batch runs as
        chunks of the smallest bucket that holds it, or of the largest one repeated.
      num_threads: chunks planned concurrently (XLA runs one chunk on one core); None = all cores.
        Not part of the compiled identity: changing it never recompiles.
      name: a label for tables and logs (not compared: renaming a planner never recompiles it).
    """

    optimizer: optax.GradientTransformation
    num_steps: int = 200
    replan_every: int = 5
    init_control: float = 1e-5
    initial_guesses: tuple[str, ...] = ()
    warm_start: bool = False
    replan_num_steps: int | None = None
    screen_steps: int = 0
    keep_starts: int | None = None
    chunk_sizes: tuple[int, ...] = (1, 16, 64, 256)
    num_threads: int | None = field(default=None, compare=False)
    # A label only: not part of equality or the hash, so equal planners share one compilation.
    name: str = field(default="custom", compare=False)

    def __post_init__(self) -> None:
        if self.num_steps < 1:
            raise ValueError(f"num_steps must be >= 1, got {self.num_steps}")
        if self.replan_num_steps is not None and self.replan_num_steps < 1:
            raise ValueError(f"replan_num_steps must be >= 1 or None, got {self.replan_num_steps}")
        if self.replan_every < 1:
            raise ValueError(f"replan_every must be >= 1, got {self.replan_every}")
        if self.screen_steps < 0:
            raise ValueError(f"screen_steps must be >= 0, got {self.screen_steps}")
        if self.keep_starts is not None and self.keep_starts < 1:
            raise ValueError(f"keep_starts must be >= 1 or None, got {self.keep_starts}")
        if self.num_threads is not None and self.num_threads < 1:
            raise ValueError(f"num_threads must be >= 1 or None, got {self.num_threads}")
        check_chunk_sizes(self.chunk_sizes)


# A world the MPC plans: dynamics, and planner settings that are a PlannerConfig.
type MPCWorld = DynamicsWorld[PlannerConfig]

# The highway's presets (`PAPER`, `SCREENED`, `DEFAULT`, ...) lived here; they are the highway's
# and now live in `ard_pp.env.highway`. The old names still resolve for one release, with a warning.
_MOVED_TO_HIGHWAY = {
    "PAPER": "PAPER",
    "MULTISTART_4": "MULTISTART_4",
    "MULTISTART_7": "MULTISTART_7",
    "SCREENED": "SCREENED",
    "SCREENED_FAST": "SCREENED_FAST",
    "PRESETS": "PRESETS",
    "DEFAULT": "DEFAULT_PLANNER",
}


def __getattr__(name: str) -> object:
    """Deprecated aliases (one release): the highway's presets and `World` (now `DynamicsWorld`)."""
    if name in _MOVED_TO_HIGHWAY:
        from ard_pp.env import highway

        new_name = _MOVED_TO_HIGHWAY[name]
        warnings.warn(
            f"ard_pp.mpc.{name} is the highway's planner preset and moved to ard_pp.env.highway.{new_name}; "
            "a world that plans with the MPC supplies its own PlannerConfig",
            DeprecationWarning,
            stacklevel=2,
        )
        preset: object = getattr(highway, new_name)
        return preset
    if name == "World":
        warnings.warn(
            "ard_pp.mpc.World is ard_pp.env.base.DynamicsWorld (the contract's World is ard_pp.env.World)",
            DeprecationWarning,
            stacklevel=2,
        )
        return DynamicsWorld
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def build_solve_fn(world: MPCWorld, config: PlannerConfig, num_steps: int | None = None) -> SolveFn:
    """The open-loop solve for one (weights, task) pair from one starting control sequence.

    Returns:
      solve(weights (F,), task (task_dim,), state (state_dim,), start_time (), init (H, control_dim))
        -> optimised controls (H, control_dim).
    """
    optimizer = config.optimizer
    num_steps = num_steps or config.num_steps

    def negative_reward(
        controls: jax.Array, weights: jax.Array, task: jax.Array, state: jax.Array, start_time: jax.Array
    ) -> jax.Array:
        return -rollout_reward(world, weights, task, state, controls, start_time)

    gradient_fn = jax.grad(negative_reward)

    def solve(
        weights: jax.Array, task: jax.Array, state: jax.Array, start_time: jax.Array, init: jax.Array
    ) -> jax.Array:
        def step(carry: tuple[jax.Array, optax.OptState], _: None) -> tuple[tuple[jax.Array, optax.OptState], None]:
            controls, opt_state = carry
            grads = gradient_fn(controls, weights, task, state, start_time)
            updates, opt_state = optimizer.update(grads, opt_state, controls)
            return (optax.apply_updates(controls, updates), opt_state), None

        (controls, _), _ = jax.lax.scan(step, (init, optimizer.init(init)), None, length=num_steps)
        return controls

    return solve


def build_multistart_solve_fn(
    world: MPCWorld, config: PlannerConfig, num_steps: int | None = None
) -> MultistartSolveFn:
    """Solve a batch of pairs from several starting sequences each and keep each pair's best.

    With `config.keep_starts` set, every start first runs `config.screen_steps` steps, then only
    the `keep_starts` best of each pair (by planned reward) run the remaining steps, from a fresh
    optimiser state: many starts explore, few pay for the full solve.

    The (pair, start) problems are flattened into one batch axis before the solve is vmapped:
    nesting a vmap over starts inside the vmap over pairs compiles to code that is several times
    slower per problem (measured: 2 starts cost 4x one start).

    Returns:
      solve(weights (C, F), tasks (C, task_dim), states (C, state_dim), start_time (),
            inits (C, K, H, control_dim))
        -> (best controls (C, H, control_dim), planned rewards of the finished starts (C, K')),
        K' = min(K, keep_starts) when screening, else K.
    """
    total_steps = num_steps or config.num_steps
    screening = config.keep_starts is not None and 0 < config.screen_steps < total_steps
    planned_reward = jax.vmap(partial(rollout_reward, world), in_axes=(0, 0, 0, 0, None))

    def solve_all(steps: int) -> MultistartSolveFn:
        solve = jax.vmap(build_solve_fn(world, config, steps), in_axes=(0, 0, 0, None, 0))

        def run(
            weights: jax.Array, tasks: jax.Array, states: jax.Array, start_time: jax.Array, inits: jax.Array
        ) -> tuple[jax.Array, jax.Array]:
            pairs, starts = inits.shape[:2]

            def flat(x: jax.Array) -> jax.Array:  # (C, ...) -> (C * K, ...), each pair repeated once per start
                return jnp.repeat(x, starts, axis=0)

            flat_inits = inits.reshape((pairs * starts, *inits.shape[2:]))
            plans = solve(flat(weights), flat(tasks), flat(states), start_time, flat_inits)
            rewards = planned_reward(flat(weights), flat(tasks), flat(states), plans, start_time)
            return plans.reshape(inits.shape), rewards.reshape(pairs, starts)

        return run

    if screening:
        screen, finish = solve_all(config.screen_steps), solve_all(total_steps - config.screen_steps)
    else:
        finish = solve_all(total_steps)

    def multistart(
        weights: jax.Array, tasks: jax.Array, states: jax.Array, start_time: jax.Array, inits: jax.Array
    ) -> tuple[jax.Array, jax.Array]:
        if screening:  # with keep_starts >= K every start survives and still gets all its steps
            screened, rewards = screen(weights, tasks, states, start_time, inits)
            keep_starts = cast(int, config.keep_starts)  # screening implies it is set
            _, survivors = jax.lax.top_k(rewards, min(keep_starts, inits.shape[1]))  # (C, K')
            inits = jnp.take_along_axis(screened, survivors[:, :, None, None], axis=1)
        plans, rewards = finish(weights, tasks, states, start_time, inits)
        best = jnp.argmax(rewards, axis=1)
        return plans[jnp.arange(plans.shape[0]), best], rewards

    return multistart


def starting_sequences(world: MPCWorld, config: PlannerConfig, dtype: DTypeLike = jnp.float32) -> jax.Array:
    """The starts every solve uses: the constant `init_control`, then the named world guesses.

    Returns:
      (1 + len(config.initial_guesses), H, control_dim).
    """
    constant = jnp.full((1, world.horizon, world.control_dim), config.init_control, dtype=dtype)
    if not config.initial_guesses:
        return constant
    if not has_control_guesses(world):
        raise ValueError(
            f"planner {config.name!r} starts from named control guesses {list(config.initial_guesses)}, but world "
            f"{world.name!r} names none (it has no control_guesses)"
        )
    guesses = jnp.asarray(world.control_guesses(config.initial_guesses), dtype=dtype)
    return jnp.concatenate([constant, guesses], axis=0)


def build_trajectory_fn(world: MPCWorld, config: PlannerConfig) -> TrajectoryFn:
    """The model-predictive trajectories of a batch of (weights, task) pairs.

    Returns:
      trajectory(weights (C, F), tasks (C, task_dim))
        -> (controls (C, H, control_dim), states (C, H + 1, state_dim)).
    """
    horizon, execute = world.horizon, config.replan_every
    if horizon % execute:
        raise ValueError(f"replan_every={execute} must divide the horizon {horizon}")
    first_solve = build_multistart_solve_fn(world, config)
    replan_solve = build_multistart_solve_fn(world, config, config.replan_num_steps)
    initial_states = jax.vmap(world.initial_state)
    rollouts = jax.vmap(partial(rollout, world))

    def trajectory(weights: jax.Array, tasks: jax.Array) -> tuple[jax.Array, jax.Array]:
        states = initial_states(tasks)
        pairs, dtype = states.shape[0], states.dtype
        guesses = starting_sequences(world, config, dtype)
        starts = jnp.broadcast_to(guesses, (pairs, *guesses.shape))
        executed: list[jax.Array] = []
        plans: jax.Array | None = None
        for start in range(0, horizon, execute):
            inits = starts
            if config.warm_start and plans is not None:
                # The rest of the previous plan, its last control held for the new tail.
                shifted = jnp.concatenate([plans[:, execute:], jnp.repeat(plans[:, -1:], execute, axis=1)], axis=1)
                inits = jnp.concatenate([starts, shifted[:, None]], axis=1)
            solve = first_solve if start == 0 else replan_solve
            plans, _ = solve(weights, tasks, states, jnp.asarray(start, dtype=dtype), inits)
            # Re-plan from the true state reached by the executed part of this plan.
            states = rollouts(states, plans[:, :execute])[:, -1]
            executed.append(plans[:, :execute])
        controls = jnp.concatenate(executed, axis=1)
        return controls, rollouts(initial_states(tasks), controls)

    return trajectory


@partial(jax.jit, static_argnums=(0, 1))
def plan_chunk(world: MPCWorld, config: PlannerConfig, weights: jax.Array, tasks: jax.Array) -> ChunkArrays:
    """Batched planning of one chunk: weights (C, F), tasks (C, task_dim), C a bucket size."""
    controls, states = build_trajectory_fn(world, config)(weights, tasks)

    def measured(task: jax.Array, states: jax.Array, controls: jax.Array) -> tuple[jax.Array, jax.Array]:
        return summed_features(world, task, states, controls), violation_counts(world, task, states, controls)

    features, violations = jax.vmap(measured)(tasks, states, controls)
    return controls, states, features, violations


def compiled_chunk_count() -> int:
    """How many (world, config, bucket) variants of the MPC chunk planner have been compiled so far."""
    # `_cache_size` is jax's private count, absent from the `JitWrapped` type.
    count: int = cast(Any, plan_chunk)._cache_size()
    return count

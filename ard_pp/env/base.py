"""The protocol every world implements, and the rollout helpers written once on top of it.

A *world* is a static, hashable description of a control problem: its state and control sizes,
the task vector that parameterises one environment, the dynamics, the per-step reward features
and violations, and the candidate sets of environments. Everything here is written for one
(state, control, task) and batched by callers with `jax.vmap`.
"""

from __future__ import annotations

from functools import partial
from typing import Protocol, runtime_checkable

import jax
import jax.numpy as jnp
import numpy as np


@runtime_checkable
class World(Protocol):
    """A world the planner, the observation model and the acquisition can work on.

    Implementations are frozen dataclasses (hashable, so they can be static arguments of `jax.jit`).
    """

    name: str
    features: tuple[str, ...]
    violation_names: tuple[str, ...]
    task_dim: int
    state_dim: int
    control_dim: int
    horizon: int

    def initial_state(self, task: jax.Array) -> jax.Array:
        """The start state (state_dim,) of the environment `task` (task_dim,)."""
        ...

    def dynamics(self, state: jax.Array, control: jax.Array) -> jax.Array:
        """The next state (state_dim,) after applying `control` (control_dim,) for one step."""
        ...

    def step_features(self, state: jax.Array, control: jax.Array, task: jax.Array, time: jax.Array) -> jax.Array:
        """Per-step features (num_features,) of taking `control` in `state` at step `time`."""
        ...

    def step_violations(self, state: jax.Array, control: jax.Array, task: jax.Array, time: jax.Array) -> jax.Array:
        """Per-step violation flags (num_violations,) as 0/1 floats, in `violation_names` order."""
        ...

    def control_guesses(self, names: tuple[str, ...]) -> np.ndarray:
        """Named starting control sequences (len(names), horizon, control_dim) for multi-start planning."""
        ...

    def devel_tasks(self) -> np.ndarray:
        """The candidate environments (N, task_dim) that proposals are drawn from."""
        ...

    def deploy_tasks(self) -> np.ndarray:
        """The held-out environments (N, task_dim) used for evaluation."""
        ...


# Unrolling the time scan by 2 is the fastest layout measured on CPU: a fully unrolled horizon lets
# XLA's loop fusion recompute the state chain inside every consumer, a rolled scan pays loop overhead.
TIME_UNROLL = 2


def rollout(world: World, state: jax.Array, controls: jax.Array) -> jax.Array:
    """States visited by applying `controls` from `state`.

    Args:
      world: the world.
      state: start state (state_dim,).
      controls: control sequence (H, control_dim).

    Returns:
      states (H + 1, state_dim), `state` first.
    """

    def step(current, control):
        following = world.dynamics(current, control)
        return following, following

    _, visited = jax.lax.scan(step, state, controls, unroll=TIME_UNROLL)
    return jnp.concatenate([state[None], visited], axis=0)


def summed_features(
    world: World, task: jax.Array, states: jax.Array, controls: jax.Array, start_time: int | jax.Array = 0
) -> jax.Array:
    """Features summed over the steps of a trajectory, Φ(ξ) = Σ_t φ(s_t, u_t).

    The sum runs over the states *before* each action (s_0 included, s_H excluded).

    Args:
      world: the world.
      task: the environment (task_dim,).
      states: visited states (H + 1, state_dim).
      controls: controls (H, control_dim).
      start_time: the time step of states[0] (moves the other agents of the world).

    Returns:
      feature sums (num_features,).
    """
    times = start_time + jnp.arange(controls.shape[0], dtype=states.dtype)
    per_step = jax.vmap(world.step_features, in_axes=(0, 0, None, 0))(states[:-1], controls, task, times)
    return jnp.sum(per_step, axis=0)


def rollout_reward(
    world: World,
    weights: jax.Array,
    task: jax.Array,
    state: jax.Array,
    controls: jax.Array,
    start_time: int | jax.Array = 0,
) -> jax.Array:
    """The reward w·Φ of applying `controls` from `state`, computed along the rollout.

    The planner differentiates this: it never materialises the state sequence.

    Args:
      world: the world.
      weights: reward weights (num_features,).
      task: the environment (task_dim,).
      state: start state (state_dim,).
      controls: controls (H, control_dim).
      start_time: the time step of `state`.

    Returns:
      reward ().
    """

    def step(current, inputs):
        control, time = inputs
        reward = jnp.dot(weights, world.step_features(current, control, task, time))
        return world.dynamics(current, control), reward

    times = start_time + jnp.arange(controls.shape[0], dtype=state.dtype)
    _, rewards = jax.lax.scan(step, state, (controls, times), unroll=TIME_UNROLL)
    return jnp.sum(rewards)


def violation_counts(world: World, task: jax.Array, states: jax.Array, controls: jax.Array) -> jax.Array:
    """How many steps of a trajectory (from time 0) raise each violation.

    Args:
      world: the world.
      task: the environment (task_dim,).
      states: visited states (H + 1, state_dim).
      controls: controls (H, control_dim).

    Returns:
      counts (num_violations,) as int32, each in 0..H.
    """
    steps = jnp.arange(controls.shape[0])
    flags = jax.vmap(world.step_violations, in_axes=(0, 0, None, 0))(states[:-1], controls, task, steps)
    return jnp.sum(flags, axis=0).astype(jnp.int32)


def _trajectory_feature_sums(world: World, task: jax.Array, controls: jax.Array) -> jax.Array:
    states = rollout(world, world.initial_state(task), controls)
    return summed_features(world, task, states, controls)


@partial(jax.jit, static_argnums=0)
def _batched_feature_sums(world: World, tasks: jax.Array, controls: jax.Array) -> jax.Array:
    return jax.vmap(_trajectory_feature_sums, in_axes=(None, 0, 0))(world, tasks, controls)


def batched_feature_sums(world: World, tasks, controls) -> np.ndarray:
    """Summed features of given control sequences, each rolled out from its task's start.

    Args:
      world: the world.
      tasks: environments (B, task_dim).
      controls: control sequences (B, H, control_dim).

    Returns:
      feature sums (B, num_features) as a NumPy array.
    """
    from ard_pp.validation import check_controls, check_tasks

    tasks = check_tasks(world, tasks)
    controls = check_controls(world, controls, num_rows=tasks.shape[0])
    return np.asarray(_batched_feature_sums(world, jnp.asarray(tasks), jnp.asarray(controls)))

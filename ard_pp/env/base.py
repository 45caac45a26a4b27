"""The world contract (WORLDS.md): everything the stack above `ard_pp/env` may know of a world.

A *world* is a static, hashable value (a frozen dataclass, so it can be a static argument of
`jax.jit` and be pickled to Ray workers). It names its reward features and violations, encodes an
environment as a fixed-length task vector, owns its candidate (devel), held-out (deploy) and
initial environments, and plans: `plan_chunk(planner, weights, tasks)` gives, for a fixed-size
batch of (weights, environment) pairs, the executed controls, visited states, feature sums Φ and
violation counts. How it plans is its own business (the highway differentiates its dynamics with
the MPC of `ard_pp.mpc`; Lavaland solves exactly by dynamic programming). The generic
`ard_pp.plan.plan_trajectories` cuts any batch into such chunks and hands them to an executor.

Optional parts of the contract (a world without them works everywhere else):
- `true_weights` (None when the world has no known true reward): the simulated designer, regret.
- `difficulty(tasks)`: the `difficult` baseline (refused with a clear error where absent).
- `draw(ax, task, trajectories)`: pictures (Render, figures).
- `rescore(tasks, controls)`: feature sums of given trajectories (feature augmentation).

The rollout helpers at the bottom serve worlds with dynamics (`DynamicsWorld`): written for one
(state, control, task), batched by callers with `jax.vmap`.
"""

from __future__ import annotations

from collections.abc import Collection, Iterable, Mapping
from functools import partial
from typing import Any, Protocol, TypeGuard, runtime_checkable

import jax
import jax.numpy as jnp
import numpy as np
from numpy.typing import ArrayLike, NDArray

# A batch handed to or returned by a world: a NumPy array on the host or a JAX array (the
# executors pass NumPy chunks, or JAX arrays already sharded over devices).
HostOrDeviceArray = jax.Array | NDArray[Any]
# What a world's `plan_chunk` returns for C pairs: controls (C, H, control_dim), states
# (C, H + 1, state_dim), feature sums (C, F), violation counts (C, V); NumPy or JAX arrays.
ChunkOutputs = tuple[HostOrDeviceArray, HostOrDeviceArray, HostOrDeviceArray, HostOrDeviceArray]


@runtime_checkable
class World(Protocol):
    """A world the planner, the observation model, the acquisition and the service can work on.

    Attributes:
      name: the registry name (`ard worlds`).
      features: the active reward features, in order: the posterior's dimensions.
      extra_features: features `with_feature` can add mid-design (feature augmentation).
      violation_names: the violations counted per trajectory (evaluation only).
      task_dim: length D of an environment's task vector.
      task_fields: a name per task entry (D,), for the wire and for errors.
      horizon: steps H of a trajectory; control_dim, state_dim: per-step sizes of its arrays.
      default_planner: the planner settings `plan_chunk` gets when a caller names none. They have
        `chunk_sizes` (the compiled batch buckets, ascending) and may have `num_threads`.
      planner_presets: name -> planner settings (the `--planner` choices on this world).
      true_weights: feature -> w* of the simulated designer, or None.
      reward_min: R_min(w*), the denominator's floor of relative regret.
    """

    # Read-only in the contract: worlds are frozen dataclasses (fields) or compute them (properties).
    @property
    def name(self) -> str: ...

    @property
    def features(self) -> tuple[str, ...]: ...

    @property
    def violation_names(self) -> tuple[str, ...]: ...

    @property
    def task_dim(self) -> int: ...

    @property
    def horizon(self) -> int: ...

    @property
    def control_dim(self) -> int: ...

    @property
    def state_dim(self) -> int: ...

    @property
    def extra_features(self) -> tuple[str, ...]: ...

    @property
    def task_fields(self) -> tuple[str, ...]: ...

    @property
    def default_planner(self) -> Any: ...

    @property
    def planner_presets(self) -> Mapping[str, Any]: ...

    @property
    def true_weights(self) -> Mapping[str, float] | None: ...

    @property
    def reward_min(self) -> float: ...

    def with_feature(self, name: str) -> World:
        """The same world with feature `name` appended (ValueError if unknown or already active)."""
        ...

    def plan_chunk(self, planner: Any, weights: HostOrDeviceArray, tasks: HostOrDeviceArray) -> ChunkOutputs:
        """Plan a fixed-size batch: weights (C, F), tasks (C, D) -> ChunkOutputs (see above)."""
        ...

    def check_tasks(self, tasks: NDArray[np.float32]) -> None:
        """ValueError naming the first environment (N, D) that is not valid in this world."""
        ...

    def initial_tasks(self) -> NDArray[np.float32]:
        """The designer's starting environments (N0, D)."""
        ...

    def devel_tasks(self) -> NDArray[np.float32]:
        """The candidate environments (N, D) that proposals are drawn from."""
        ...

    def deploy_tasks(self) -> NDArray[np.float32]:
        """The held-out environments (N, D) used for evaluation."""
        ...


@runtime_checkable
class DynamicsWorld(World, Protocol):
    """A world with explicit per-step dynamics: the MPC planner (`ard_pp.mpc`) can plan it."""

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

    def control_guesses(self, names: tuple[str, ...]) -> NDArray[np.float32]:
        """Named starting control sequences (len(names), horizon, control_dim) for multi-start planning."""
        ...


class DrawingWorld(World, Protocol):
    """A world with the optional `draw` (pictures: Render, figures); `can_draw` tells them apart."""

    def draw(self, ax: Any, task: NDArray[Any], trajectories: Mapping[str, NDArray[Any]]) -> Any:
        """Draw environment `task` (task_dim,) and trajectories (label -> states (H + 1, state_dim))
        on the matplotlib axis `ax` (untyped matplotlib: Any); returns the axis."""
        ...


class RescoringWorld(World, Protocol):
    """A world with the optional `rescore` (feature augmentation); `can_rescore` tells them apart."""

    def rescore(self, tasks: ArrayLike, controls: ArrayLike) -> NDArray[np.float32]:
        """Feature sums (B, F) of given controls (B, H, control_dim) on tasks (B, task_dim)."""
        ...


def check_feature_names(features: Iterable[str], known: Collection[str]) -> tuple[str, ...]:
    """`features` as a tuple of distinct names from `known` (a world's constructor check).

    Raises:
      ValueError: empty, unknown (the message lists `known` in the order given) or repeated names.
    """
    features = tuple(features)
    if not features:
        raise ValueError("a world needs at least one feature")
    unknown = [f for f in features if f not in known]
    if unknown:
        raise ValueError(f"unknown feature(s) {unknown}; known: {list(known)}")
    if len(set(features)) != len(features):
        raise ValueError(f"duplicate feature names in {features}")
    return features


def check_chunk_sizes(chunk_sizes: tuple[int, ...]) -> None:
    """ValueError unless the planner buckets are ascending, distinct, positive integers."""
    if not chunk_sizes or list(chunk_sizes) != sorted(set(chunk_sizes)) or chunk_sizes[0] < 1:
        raise ValueError(f"chunk_sizes must be ascending positive integers, got {chunk_sizes}")


def true_weight_vector(world: World, true_weights: Mapping[str, float] | None = None) -> NDArray[np.float32]:
    """w* in the world's feature order (F,), zero on active features the true reward does not use.

    Raises:
      ValueError: the world has no true weights and none were given.
    """
    true_weights = true_weights if true_weights is not None else world.true_weights
    if true_weights is None:
        raise ValueError(
            f"world {world.name!r} has no true weights: the simulated designer and regret need them "
            "(pass true_weights explicitly)"
        )
    return np.array([true_weights.get(f, 0.0) for f in world.features], dtype=np.float32)


def difficulty_of(world: World, tasks: ArrayLike) -> NDArray[np.float64]:
    """The world's difficulty score of each environment (N,).

    Raises:
      ValueError: the world defines no difficulty score (the `difficult` baseline needs one).
    """
    score_fn = getattr(world, "difficulty", None)
    if score_fn is None:
        raise ValueError(
            f"world {world.name!r} defines no difficulty score, so the 'difficult' baseline is not available "
            "on it; use max_info, random or violations"
        )
    return np.asarray(score_fn(np.asarray(tasks, np.float32)), dtype=np.float64)


def can_draw(world: World) -> TypeGuard[DrawingWorld]:
    """Whether the world can draw an environment with trajectories (Render, figures)."""
    return callable(getattr(world, "draw", None))


def can_rescore(world: World) -> TypeGuard[RescoringWorld]:
    """Whether the world can score given trajectories (needed to add a feature mid-design)."""
    return callable(getattr(world, "rescore", None))


def describe(world: World) -> dict[str, Any]:
    """A plain description of a world (for `ard worlds` and the service)."""
    return {
        "name": world.name,
        "features": list(world.features),
        "extra_features": list(world.extra_features),
        "task_dim": world.task_dim,
        "task_fields": list(world.task_fields),
        "violations": list(world.violation_names),
        "num_initial": len(world.initial_tasks()),
        "true_weights": dict(world.true_weights) if world.true_weights is not None else None,
        "reward_min": world.reward_min,
        "difficulty": callable(getattr(world, "difficulty", None)),
        "can_draw": can_draw(world),
        "planners": sorted(world.planner_presets),
    }


# --- rollouts of a DynamicsWorld -----------------------------------------------------------------

# Unrolling the time scan by 2 is the fastest layout measured on CPU: a fully unrolled horizon lets
# XLA's loop fusion recompute the state chain inside every consumer, a rolled scan pays loop overhead.
TIME_UNROLL = 2


def rollout(world: DynamicsWorld, state: jax.Array, controls: jax.Array) -> jax.Array:
    """States visited by applying `controls` from `state`.

    Args:
      world: the world.
      state: start state (state_dim,).
      controls: control sequence (H, control_dim).

    Returns:
      states (H + 1, state_dim), `state` first.
    """

    def step(current: jax.Array, control: jax.Array) -> tuple[jax.Array, jax.Array]:
        following = world.dynamics(current, control)
        return following, following

    _, visited = jax.lax.scan(step, state, controls, unroll=TIME_UNROLL)
    return jnp.concatenate([state[None], visited], axis=0)


def summed_features(
    world: DynamicsWorld, task: jax.Array, states: jax.Array, controls: jax.Array, start_time: int | jax.Array = 0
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
    world: DynamicsWorld,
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

    def step(current: jax.Array, inputs: tuple[jax.Array, jax.Array]) -> tuple[jax.Array, jax.Array]:
        control, time = inputs
        reward = jnp.dot(weights, world.step_features(current, control, task, time))
        return world.dynamics(current, control), reward

    times = start_time + jnp.arange(controls.shape[0], dtype=state.dtype)
    _, rewards = jax.lax.scan(step, state, (controls, times), unroll=TIME_UNROLL)
    return jnp.sum(rewards)


def violation_counts(world: DynamicsWorld, task: jax.Array, states: jax.Array, controls: jax.Array) -> jax.Array:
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


def _trajectory_feature_sums(world: DynamicsWorld, task: jax.Array, controls: jax.Array) -> jax.Array:
    states = rollout(world, world.initial_state(task), controls)
    return summed_features(world, task, states, controls)


@partial(jax.jit, static_argnums=0)
def _batched_feature_sums(world: DynamicsWorld, tasks: jax.Array, controls: jax.Array) -> jax.Array:
    return jax.vmap(_trajectory_feature_sums, in_axes=(None, 0, 0))(world, tasks, controls)


def batched_feature_sums(world: DynamicsWorld, tasks: ArrayLike, controls: ArrayLike) -> NDArray[np.float32]:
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

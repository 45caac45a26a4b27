"""The world contract: everything the stack above `ard_pp/env` may know of a world.

A *world* is a static, hashable value (a frozen dataclass, so it can be a static argument of
`jax.jit` and be pickled to Ray workers). It names its reward features and violations, encodes an
environment as a fixed-length task vector, owns its candidate set, held-out (deploy) and
initial environments, and plans: `plan_chunk(planner, weights, tasks)` gives, for a fixed-size
batch of (weights, environment) pairs, the executed controls, visited states, feature sums Φ and
violation counts. How it plans is its own business (the highway differentiates its dynamics with
the MPC of `ard_pp.mpc`; Lavaland solves exactly by dynamic programming). The generic
`ard_pp.plan.plan_trajectories` cuts any batch into such chunks and hands them to an executor.

`World[PlannerT]` is generic in the type of its planner settings, as gymnax's `Environment` is in
its params: the highway is a `World[ard_pp.mpc.PlannerConfig]`, Lavaland a
`World[ard_pp.env.lavaland.ExactPlanner]`, a remote world a `World[RemotePlanner]`. Whatever the
type, planner settings are hashable and have `chunk_sizes` and `name` (`Planner`). A bare `World`
means a world of any planner.

Registration (`ard_pp.env.make_world`): an entry point in the group `ard_pp.worlds` names a
*factory*, a callable that takes no argument (the world's default features) or `features=` (a
tuple of feature names, in order) and returns a world whose `name` is the entry point's name
(`WorldFactory`). A world class whose fields all have defaults is such a factory.

Optional parts, each declared here once with its default and its one guard (a world without them
works everywhere else; nothing above this module probes a world for them):

| part | guard | default where absent | used by |
|---|---|---|---|
| `true_weights` not None | `has_true_weights` | no simulated designer, no regret | design, evaluate, service |
| `difficulty(tasks)` | `supports_difficulty` | the `difficult` baseline is refused | acquire, service |
| `draw(ax, task, trajectories)` | `can_draw` | no pictures | render, figures, service |
| `figure_size` | `figure_size_of` | `DEFAULT_FIGURE_SIZE` (6 x 6 in) | render, figures |
| `blind_spot`, `blind_spot_label` | `blind_spot_of` | the feature w* weighs most | `ard initial`, `ard demo` |
| `rescore(tasks, controls)` | `can_rescore` | `add_feature` after observations is refused | evidence, design |
| `control_guesses(names)` | `has_control_guesses` | a planner naming guesses is refused | the MPC |
| `plan_batch(...)` | `plans_batches` | batches cut into chunks for an executor | plan |
| `plan_product(...)` | `plans_products` | products planned as explicit pairs | plan |
| `render_png(...)`, `can_render` | `renders_itself` | `draw` (if any) | service Render |
| `scene(task)`, `scene_positions(states)` | `has_scene` | no scenes or positions | service |
| `plan_objective(objective, samples, task, planner)` | `plans_objectives` | best of the sample-optimal plans | deploy |

The rollout helpers at the bottom serve worlds with dynamics (`DynamicsWorld`): written for one
(state, control, task), batched by callers with `jax.vmap`.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Iterable, Mapping
from functools import partial
from typing import TYPE_CHECKING, Any, Protocol, TypeGuard, runtime_checkable

import jax
import jax.numpy as jnp
import numpy as np
from numpy.typing import ArrayLike, NDArray
from typing_extensions import TypeVar  # PEP 696 defaults: a bare `World` is a world of any planner

from ard_pp.scene import Scene

if TYPE_CHECKING:
    from ard_pp.deploy import DeployObjective, DeployPlan

# A batch handed to or returned by a world: a NumPy array on the host or a JAX array (the
# executors pass NumPy chunks, or JAX arrays already sharded over devices).
HostOrDeviceArray = jax.Array | NDArray[Any]
# What a world's `plan_chunk` returns for C pairs: controls (C, H, control_dim), states
# (C, H + 1, state_dim), feature sums (C, F), violation counts (C, V); NumPy or JAX arrays.
ChunkOutputs = tuple[HostOrDeviceArray, HostOrDeviceArray, HostOrDeviceArray, HostOrDeviceArray]
# The size (width, height in inches) of one environment's picture where a world names none.
DEFAULT_FIGURE_SIZE = (6.0, 6.0)


class Planner(Protocol):
    """What the stack reads of any world's planner settings (the rest is the world's own).

    Planner settings are hashable values (a jit static argument); `num_threads` (chunks planned
    concurrently, None: all cores) is read by the local executor where present.
    """

    @property
    def chunk_sizes(self) -> tuple[int, ...]:
        """The batch buckets the world's chunk planner is compiled for, ascending."""
        ...

    @property
    def name(self) -> str:
        """A label for `--planner`, tables and logs."""
        ...


PlannerT = TypeVar("PlannerT", bound=Planner, default=Any)


@runtime_checkable
class World(Protocol[PlannerT]):
    """A world the planner, the observation model, the acquisition and the service can work on.

    Attributes:
      name: the registry name: the entry point's name (`ard worlds`, `make_world`, CreateSession).
      features: the active reward features, in order: the posterior's dimensions.
      extra_features: features `with_feature` can add mid-design (feature augmentation).
      violation_names: the violations counted per trajectory (evaluation only).
      task_dim: length D of an environment's task vector.
      task_fields: a name per task entry (D,), for the wire and for errors.
      horizon: steps H of a trajectory; control_dim, state_dim: per-step sizes of its arrays.
      default_planner: the planner settings `plan_chunk` gets when a caller names none.
      planner_presets: name -> planner settings (the `--planner` choices on this world).
      true_weights: feature -> w* of the simulated designer, or None (no known true reward).
      reward_min: R_min, a floor on the return R_{w*}(ξ) = w*·Φ(ξ) of a whole trajectory in any
        environment of the world; relative regret divides by R_{w*}(ξ*) − R_min. (The highway
        keeps the paper's value, the worst one-step reward under w*; see `ard_pp.env.highway`.)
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
    def default_planner(self) -> PlannerT: ...

    @property
    def planner_presets(self) -> Mapping[str, PlannerT]: ...

    @property
    def true_weights(self) -> Mapping[str, float] | None: ...

    @property
    def reward_min(self) -> float: ...

    def with_feature(self, name: str) -> World[PlannerT]:
        """The same world with feature `name` appended (ValueError if unknown or already active)."""
        ...

    def plan_chunk(self, planner: PlannerT, weights: HostOrDeviceArray, tasks: HostOrDeviceArray) -> ChunkOutputs:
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


class WorldFactory(Protocol):
    """What an entry point of the group `ard_pp.worlds` names: called with no argument for the
    world's default features, or with `features=` (names, in order); returns a `World` whose
    `name` is the entry point's name."""

    def __call__(self, *, features: tuple[str, ...] = ...) -> World: ...


@runtime_checkable
class DynamicsWorld(World[PlannerT], Protocol[PlannerT]):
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


# --- optional parts: one protocol and one guard each ---------------------------------------------


class DifficultyWorld(World, Protocol):
    """A world with the optional `difficulty` score; `supports_difficulty` tells them apart."""

    def difficulty(self, tasks: ArrayLike) -> NDArray[np.float64]:
        """A score per environment (N,) of tasks (N, D): higher means harder (the `difficult`
        baseline proposes the highest)."""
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


class GuessingWorld(DynamicsWorld, Protocol):
    """A dynamics world with named starting control sequences for the MPC's multi-start solves
    (`PlannerConfig.initial_guesses`); `has_control_guesses` tells them apart."""

    def control_guesses(self, names: tuple[str, ...]) -> NDArray[np.float32]:
        """Named starting control sequences (len(names), horizon, control_dim); ValueError for an
        unknown name."""
        ...


class BatchPlanningWorld(World[PlannerT], Protocol[PlannerT]):
    """A world that cuts planning batches itself (a remote world: into messages); `plans_batches`
    tells it apart. The executors are not used for it."""

    def plan_batch(
        self,
        planner: PlannerT,
        weights: NDArray[np.float32],
        tasks: NDArray[np.float32],
        progress: Callable[[int, int], None] | None = None,
    ) -> ChunkOutputs:
        """Plan (weights (B, F), tasks (B, D)) pairs of any batch size B; `progress(done, total)`."""
        ...


class ProductPlanningWorld(World[PlannerT], Protocol[PlannerT]):
    """A world that plans a product of weights and environments as such (a remote world: each
    environment is sent once); `plans_products` tells it apart."""

    def plan_product(
        self,
        planner: PlannerT,
        weights: NDArray[np.float32],
        tasks: NDArray[np.float32],
        progress: Callable[[int, int], None] | None = None,
    ) -> ChunkOutputs:
        """Plan every pair of weights (P, F) x tasks (C, D), rows c * P + p; `progress(done, total)`."""
        ...


class SelfRenderingWorld(World, Protocol):
    """A world that draws its own pictures as PNG (a remote one), where installed worlds `draw`;
    `renders_itself` tells them apart."""

    @property
    def can_render(self) -> bool:
        """Whether it can draw at all (a remote world may not)."""
        ...

    def render_png(self, task: ArrayLike, weights: list[tuple[str, Mapping[str, float]]], title: str = "") -> bytes:
        """The picture of `task` (D,) with the behaviour of each (label, feature -> weight)."""
        ...


class SceneWorld(World, Protocol):
    """A world that describes environments as vector shapes (`ard_pp.scene`), for clients that draw
    them themselves; `has_scene` tells them apart."""

    def scene(self, task: ArrayLike) -> Scene:
        """Environment `task` (task_dim,) as a `Scene`: its view, shapes (moving ones with a track
        of H + 1 offsets), horizon H, seconds per step and the robot's marker size."""
        ...

    def scene_positions(self, states: ArrayLike) -> NDArray[np.float64]:
        """The robot's position in the scene's plane at each time step: states (N, H + 1,
        state_dim) as `plan_chunk` returns them -> (N, H + 1, 2) (x, y) in scene units."""
        ...


class ObjectivePlanningWorld(World, Protocol):
    """A world that solves deployment objectives over posterior samples itself (Lavaland: exactly);
    `plans_objectives` tells it apart."""

    def plan_objective(
        self,
        objective: DeployObjective,
        weights_samples: NDArray[np.float32],
        task: NDArray[np.float32],
        planner: Any = None,
    ) -> DeployPlan:
        """The plan of environment `task` (D,) maximising `objective` (`ard_pp.deploy`; never `map`)
        over checked samples (S, F) of the linear weights, with the world's planner settings
        `planner` where it plans with them (None: its default; an exact solver may ignore them)."""
        ...


def _has_method(world: object, name: str) -> bool:
    # The one place optional parts are probed. A property may return None (a remote world
    # without the part), hence callable() rather than hasattr().
    return callable(getattr(world, name, None))


def has_true_weights(world: World) -> bool:
    """Whether the world knows its true reward w* (the simulated designer and regret need it)."""
    return world.true_weights is not None


def supports_difficulty(world: World) -> TypeGuard[DifficultyWorld]:
    """Whether the world scores environments' difficulty (the `difficult` baseline needs it)."""
    return _has_method(world, "difficulty")


def can_draw(world: World) -> TypeGuard[DrawingWorld]:
    """Whether the world can draw an environment with trajectories (Render, figures)."""
    return _has_method(world, "draw")


def can_rescore(world: World) -> TypeGuard[RescoringWorld]:
    """Whether the world can score given trajectories (needed to add a feature mid-design)."""
    return _has_method(world, "rescore")


def has_control_guesses(world: DynamicsWorld) -> TypeGuard[GuessingWorld]:
    """Whether the dynamics world names starting control sequences (`control_guesses`)."""
    return _has_method(world, "control_guesses")


def plans_batches[P: Planner](world: World[P]) -> TypeGuard[BatchPlanningWorld[P]]:
    """Whether the world plans whole batches itself (`BatchPlanningWorld.plan_batch`)."""
    return _has_method(world, "plan_batch")


def plans_products[P: Planner](world: World[P]) -> TypeGuard[ProductPlanningWorld[P]]:
    """Whether the world plans weight x environment products itself (`ProductPlanningWorld.plan_product`)."""
    return _has_method(world, "plan_product")


def renders_itself(world: World) -> TypeGuard[SelfRenderingWorld]:
    """Whether the world draws its own pictures (`SelfRenderingWorld.render_png`)."""
    return _has_method(world, "render_png")


def has_scene(world: World) -> TypeGuard[SceneWorld]:
    """Whether the world describes environments as shapes and trajectories as scene positions."""
    return _has_method(world, "scene") and _has_method(world, "scene_positions")


def plans_objectives(world: World) -> TypeGuard[ObjectivePlanningWorld]:
    """Whether the world solves deployment objectives itself (`ObjectivePlanningWorld.plan_objective`)."""
    return _has_method(world, "plan_objective")


def figure_size_of(world: World) -> tuple[float, float]:
    """The world's `figure_size` (width, height in inches) of one environment's picture, or
    `DEFAULT_FIGURE_SIZE`."""
    size = getattr(world, "figure_size", None)
    if size is None:
        return DEFAULT_FIGURE_SIZE
    width, height = size
    return float(width), float(height)


def blind_spot_of(world: World) -> tuple[str, str] | None:
    """(feature, label) of the world's `blind_spot`: the active feature a demo's proxy forgets
    (the highway's cones, Lavaland's lava), labelled `blind_spot_label` (default: the feature's
    name); None where the world names none or it is not active."""
    feature = getattr(world, "blind_spot", None)
    if not isinstance(feature, str) or feature not in world.features:
        return None
    label = getattr(world, "blind_spot_label", None)
    return feature, label if isinstance(label, str) and label else feature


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
    """The world's difficulty score of each environment (N,); higher means harder.

    Raises:
      ValueError: the world defines no difficulty score (the `difficult` baseline needs one).
    """
    if not supports_difficulty(world):
        raise ValueError(
            f"world {world.name!r} defines no difficulty score, so the 'difficult' baseline is not available "
            "on it; use max_info, random or violations"
        )
    return np.asarray(world.difficulty(np.asarray(tasks, np.float32)), dtype=np.float64)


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
        "difficulty": supports_difficulty(world),
        "can_draw": can_draw(world),
        "has_scene": has_scene(world),
        "can_rescore": can_rescore(world),
        "planners": sorted(world.planner_presets),
        "default_planner": world.default_planner.name,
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

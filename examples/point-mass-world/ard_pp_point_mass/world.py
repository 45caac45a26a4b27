"""A point robot in the plane that should reach a goal and keep clear of one round obstacle.

- State (x, y), control (vx, vy) a velocity: x' = x + DT · u. It starts at the origin.
- Environment (task vector, D = 4): (goal_x, goal_y, obstacle_x, obstacle_y).
- Per-step features, in reward sign (higher is better) and bounded below, so the relative regret
  has a floor: `goal` −min(‖p − goal‖², 4), `obstacle` −exp(−‖p − obstacle‖² / 0.1), `effort`
  −min(‖u‖², 4); the extra feature `bias` is 1 at every step (feature augmentation can add it).
- Violations (evaluation only), flagged per step: `collision` (‖p − obstacle‖ < 0.2) and
  `far_from_goal` (‖p − goal‖ > 1.5).
- Planning reuses ard-pp's model-predictive planner (`ard_pp.mpc`): the dynamics and features are
  differentiable JAX, so this module only has to describe the world. `mpc.plan_chunk` is jitted
  with the world and the planner settings as static arguments, hence the frozen (hashable)
  dataclass and the module-level planner configurations (one optimizer object each).
- The candidate (devel) and held-out (deploy) environments are seeded uniform draws of the goal and
  the obstacle in [-1.5, 1.5]²; the two initial environments keep the obstacle well away from the
  straight path to the goal, so a proxy tuned on them has learned little about the obstacle.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import cache

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ard_pp import mpc
from ard_pp.env.base import batched_feature_sums, check_feature_names

DT = 0.25
HORIZON = 10
START = (0.0, 0.0)
ARENA = 1.5  # goals and obstacles are drawn in [-ARENA, ARENA]²

TASK_FIELDS = ("goal_x", "goal_y", "obstacle_x", "obstacle_y")

# --- features -------------------------------------------------------------------------------------
GOAL_CAP = 4.0  # squared distance beyond which `goal` stops getting worse
OBSTACLE_WIDTH = 0.1  # the obstacle's exp(-d² / width) bump
EFFORT_CAP = 4.0

FEATURES = ("goal", "obstacle", "effort")
EXTRA_FEATURES = ("bias",)
TRUE_WEIGHTS = {"goal": 1.0, "obstacle": 2.0, "effort": 0.2}
# The worst value of each true feature in one step: the regret's floor is H × Σ w* · worst.
WORST_STEP_FEATURES = {"goal": -GOAL_CAP, "obstacle": -1.0, "effort": -EFFORT_CAP}
REWARD_MIN = float(HORIZON * sum(w * WORST_STEP_FEATURES[f] for f, w in TRUE_WEIGHTS.items()))  # -68.0

# --- violations -----------------------------------------------------------------------------------
VIOLATIONS = ("collision", "far_from_goal")
COLLISION_RADIUS = 0.2
FAR_FROM_GOAL = 1.5

# --- environment sets -----------------------------------------------------------------------------
NUM_DEVEL, DEVEL_SEED = 2000, 0
NUM_DEPLOY, DEPLOY_SEED = 500, 1
INITIAL_TASKS = np.array(
    [
        [1.0, 1.0, -1.0, 1.0],  # the obstacle is 1.41 from the path to the goal
        [1.2, -0.6, -0.8, -1.2],  # ... and here 1.44, behind the start
    ],
    dtype=np.float32,
)


def _goal(state, control, task, time):
    return -jnp.minimum(jnp.sum((state - task[0:2]) ** 2), GOAL_CAP)


def _obstacle(state, control, task, time):
    return -jnp.exp(-jnp.sum((state - task[2:4]) ** 2) / OBSTACLE_WIDTH)


def _effort(state, control, task, time):
    return -jnp.minimum(jnp.sum(control**2), EFFORT_CAP)


def _bias(state, control, task, time):
    return jnp.ones((), dtype=state.dtype)


# A per-step feature: (state (2,), control (2,), task (4,), time ()) -> scalar.
FEATURE_FUNCTIONS: dict[str, Callable[[jax.Array, jax.Array, jax.Array, jax.Array], jax.Array]] = {
    "goal": _goal,
    "obstacle": _obstacle,
    "effort": _effort,
    "bias": _bias,
}

# Named starting control sequences (constant velocities) for multi-start planning: they seed the
# optimiser on either side of an obstacle that sits on the straight path.
_SPEED = 0.8
CONTROL_GUESSES: dict[str, tuple[float, float]] = {
    "east": (_SPEED, 0.0),
    "west": (-_SPEED, 0.0),
    "north": (0.0, _SPEED),
    "south": (0.0, -_SPEED),
}

# --- planner settings (ard_pp.mpc) ------------------------------------------------------------------
# Module-level objects on purpose: a fresh optimizer instance is a new jit static argument (a recompile).
ADAM = mpc.PlannerConfig(
    optimizer=optax.adam(learning_rate=0.1),
    num_steps=60,
    replan_every=5,
    chunk_sizes=(1, 16, 64, 256),
    name="adam-60",
)
MULTISTART = mpc.PlannerConfig(
    optimizer=optax.adam(learning_rate=0.1),
    num_steps=60,
    replan_every=5,
    initial_guesses=tuple(CONTROL_GUESSES),
    warm_start=True,
    chunk_sizes=(1, 16, 64, 256),
    name="multistart-5x60",
)
PRESETS: dict[str, mpc.PlannerConfig] = {c.name: c for c in (ADAM, MULTISTART)}
DEFAULT_PLANNER = ADAM


@cache
def _uniform_tasks(count: int, seed: int) -> np.ndarray:
    """`count` environments with goal and obstacle uniform in the arena, from `np.random.default_rng(seed)`."""
    # Cached: every call returns the same array (as Lavaland's sets do), so do not change it in place.
    return np.random.default_rng(seed).uniform(-ARENA, ARENA, size=(count, 4)).astype(np.float32)


def difficulty(tasks: np.ndarray) -> np.ndarray:
    """How much the obstacle is in the way (N,): 1 / (0.05 + its distance to the segment start → goal)."""
    tasks = np.asarray(tasks, dtype=np.float64)
    start = np.asarray(START)
    goal, obstacle = tasks[:, 0:2] - start, tasks[:, 2:4] - start
    length2 = np.maximum(np.sum(goal**2, axis=1), 1e-12)
    along = np.clip(np.sum(obstacle * goal, axis=1) / length2, 0.0, 1.0)
    distance = np.linalg.norm(obstacle - along[:, None] * goal, axis=1)
    return 1.0 / (0.05 + distance)


@dataclass(frozen=True)
class PointMassWorld:
    """The point-mass world with a chosen, ordered set of active features.

    Frozen and hashable: it is a static argument of the jitted MPC planner.
    """

    features: tuple[str, ...] = FEATURES
    name: str = "point-mass"
    violation_names: tuple[str, ...] = VIOLATIONS
    task_dim: int = 4
    state_dim: int = 2
    control_dim: int = 2
    horizon: int = HORIZON
    # Not a field: the size (inches) of one environment's picture.
    figure_size = (5.0, 5.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "features", check_feature_names(self.features, sorted(FEATURE_FUNCTIONS)))

    def with_feature(self, name: str) -> PointMassWorld:
        """The same world with feature `name` appended (feature augmentation)."""
        if name in self.features:
            raise ValueError(f"feature {name!r} is already active")
        return PointMassWorld(features=self.features + (name,))

    # --- the world contract (ard_pp.env.base.World) -----------------------------------------------

    @property
    def extra_features(self) -> tuple[str, ...]:
        """Known features that are not active: what `with_feature` can add."""
        return tuple(f for f in FEATURE_FUNCTIONS if f not in self.features)

    @property
    def task_fields(self) -> tuple[str, ...]:
        return TASK_FIELDS

    @property
    def default_planner(self) -> mpc.PlannerConfig:
        return DEFAULT_PLANNER

    @property
    def planner_presets(self) -> dict[str, mpc.PlannerConfig]:
        return dict(PRESETS)

    @property
    def true_weights(self) -> dict[str, float]:
        return dict(TRUE_WEIGHTS)

    @property
    def reward_min(self) -> float:
        return REWARD_MIN

    def plan_chunk(self, planner: mpc.PlannerConfig, weights: jax.Array, tasks: jax.Array):
        """ard-pp's MPC on a fixed-size batch: weights (C, F), tasks (C, 4) (see `ard_pp.mpc.plan_chunk`)."""
        return mpc.plan_chunk(self, planner, weights, tasks)

    def rescore(self, tasks, controls) -> np.ndarray:
        """Feature sums (B, F) of executed controls (B, H, 2) rolled out on tasks (B, 4)."""
        return batched_feature_sums(self, tasks, controls)

    def check_tasks(self, tasks: np.ndarray) -> None:
        """Every finite 4-vector is a valid environment (the goal and the obstacle may lie anywhere)."""
        bad = ~np.isfinite(np.asarray(tasks, dtype=np.float64)).all(axis=-1)
        if np.any(bad):
            raise ValueError(f"environment {int(np.argmax(bad))} is not a point-mass environment: non-finite values")

    def initial_tasks(self) -> np.ndarray:
        """Two environments (2, 4) whose obstacle is far from the straight path to the goal."""
        return INITIAL_TASKS.copy()

    def devel_tasks(self) -> np.ndarray:
        """The candidate environments (2000, 4): seeded uniform draws (`default_rng(0)`)."""
        return _uniform_tasks(NUM_DEVEL, DEVEL_SEED)

    def deploy_tasks(self) -> np.ndarray:
        """The held-out environments (500, 4): seeded uniform draws (`default_rng(1)`)."""
        return _uniform_tasks(NUM_DEPLOY, DEPLOY_SEED)

    def difficulty(self, tasks: np.ndarray) -> np.ndarray:
        """The `difficult` baseline's score (N,): the closer the obstacle to the path start → goal, the higher."""
        return difficulty(tasks)

    def draw(self, ax, task: np.ndarray, trajectories: Mapping[str, np.ndarray]):
        """Draw the start, the goal (a star), the obstacle (a circle) and paths (label -> states (H + 1, 2))."""
        from matplotlib.patches import Circle

        task = np.asarray(task, dtype=float)
        if task.shape != (4,):
            raise ValueError(f"a point-mass environment has 4 numbers, got shape {task.shape}")
        goal, obstacle = task[0:2], task[2:4]
        ax.add_patch(Circle(obstacle, np.sqrt(OBSTACLE_WIDTH), color="tab:red", alpha=0.15, lw=0))
        ax.add_patch(Circle(obstacle, COLLISION_RADIUS, color="tab:red", alpha=0.8, label="obstacle"))
        ax.plot(*START, "o", ms=8, mfc="white", mec="black", label="start", zorder=3)
        ax.plot(*goal, "*", ms=16, color="gold", mec="black", label="goal", zorder=3)
        for label, states in trajectories.items():
            states = np.asarray(states, dtype=float)
            ax.plot(states[:, 0], states[:, 1], "-o", lw=1.8, ms=3, label=label)
        limit = ARENA + 0.5
        ax.set_xlim(-limit, limit)
        ax.set_ylim(-limit, limit)
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.06), ncol=3, fontsize=7, frameon=False)
        return ax

    # --- the dynamics (ard_pp.env.base.DynamicsWorld) ---------------------------------------------

    def initial_state(self, task: jax.Array) -> jax.Array:
        """The start (2,): the origin, in every environment."""
        return jnp.asarray(START, dtype=jnp.result_type(task.dtype, jnp.float32))

    def dynamics(self, state: jax.Array, control: jax.Array) -> jax.Array:
        """One Euler step of a velocity-controlled point: p + DT · u."""
        return state + DT * control

    def step_features(self, state, control, task, time) -> jax.Array:
        """Active features (num_features,) of one step."""
        return jnp.stack([FEATURE_FUNCTIONS[f](state, control, task, time) for f in self.features])

    def step_violations(self, state, control, task, time) -> jax.Array:
        """Violation flags (2,) of one step, in `VIOLATIONS` order, as 0/1 floats."""
        to_obstacle = jnp.sqrt(jnp.sum((state - task[2:4]) ** 2))
        to_goal = jnp.sqrt(jnp.sum((state - task[0:2]) ** 2))
        return jnp.stack([to_obstacle < COLLISION_RADIUS, to_goal > FAR_FROM_GOAL]).astype(state.dtype)

    def control_guesses(self, names: tuple[str, ...]) -> np.ndarray:
        """Named constant-velocity starts (len(names), horizon, 2): east, west, north, south."""
        unknown = [n for n in names if n not in CONTROL_GUESSES]
        if unknown:
            raise ValueError(f"unknown control guess(es) {unknown}; known: {sorted(CONTROL_GUESSES)}")
        return np.stack([np.tile(np.asarray(CONTROL_GUESSES[n], np.float32), (self.horizon, 1)) for n in names])

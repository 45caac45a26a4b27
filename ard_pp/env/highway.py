"""The simplified highway merge world of He & Dragan (CoRL 2021); reference: docs/highway.md.

Three lanes along +y; the ego car starts in the middle lane and should merge into the left (goal)
lane past another car in its own lane, a car in the goal lane and two static cones. A task vector
is (car0_y, car1_y, cone0_x, cone0_y, cone1_x, cone1_y).

Features carry the paper's sign (higher is better), so the true weights are positive.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from numpy.typing import ArrayLike, NDArray

from ard_pp import mpc
from ard_pp.env.base import HostOrDeviceArray, batched_feature_sums, check_feature_names

if TYPE_CHECKING:
    from ard_pp.deploy import DeployObjective, DeployPlan
    from ard_pp.env.base import GuessingWorld, ObjectivePlanningWorld, SceneWorld, World
    from ard_pp.scene import Scene

# --- geometry (docs/highway.md) -----------------------------------------------------------------
LANE_WIDTH = 0.13
LANE_CENTRES = (-0.13, 0.0, 0.13)  # lane 0 is the goal lane
GOAL_LANE = 0
FAR_LANE = 2
FENCE_CENTRES = (-0.26, 0.26)  # virtual lanes one lane width outside the road
ROAD_EDGES = (-0.195, 0.195)  # drawing only
CAR_LENGTH = 0.16
CAR_WIDTH = 0.075
DT = 0.25
HORIZON = 10
EGO_START = (0.0, 0.0, math.pi / 2, 0.7)  # (x, y, heading, speed)
OTHER_CAR_X = (0.0, -0.13)  # car0 in the ego lane, car1 in the goal lane
OTHER_CAR_SPEED = 0.5
FRICTION = 0.1

TASK_FIELDS = ("car0_y", "car1_y", "cone0_x", "cone0_y", "cone1_x", "cone1_y")

# The two initial design environments of the paper's runs.
INITIAL_TASKS = np.array(
    [
        [-0.5, -0.5, -0.08, -0.5, 0.12, -0.9],
        [-0.8, -0.5, -0.12, 0.5, 0.12, -0.6],
    ],
    dtype=np.float32,
)

# --- feature constants (docs/highway.md, Features) ----------------------------------------------
CAR_SIGMA = (0.0375, 0.16)
CONE_SIGMA = (0.0375, 0.32)
LANE_SIGMA = 0.16
FENCE_OFFSET = 0.14125
FENCE_CAP = 0.39
TARGET_SPEED = 0.8
SPEED_CAP = 0.5
STEER_CAP = 0.9
ACCEL_CAP = 1.5

FEATURES = ("dist_cars", "dist_lanes", "dist_fences", "dist_objects", "speed", "control")
EXTRA_FEATURES = ("speed_over", "speed_under", "control_brake", "dist_far_lanes", "bias")
TRUE_WEIGHTS = np.array([1.0, 1.25, 2.675, 1.125, 2.5, 2.0], dtype=np.float32)
# Worst single-step value of each core feature. The regret floor R_min is, by the paper's
# convention, the worst *one-step* reward under w*: Σ_f w*_f · worst_f = −90.68. The contract asks
# for a floor on a whole trajectory's return (`World.reward_min`); over 10 steps a trajectory could
# in principle fall to 10 × that (every one-step worst is a peak: on top of a car and a cone at the
# fence cap), so a regret above 1 is possible here, but the paper's regret numbers are relative to
# −90.68 and the highway keeps it.
WORST_STEP_FEATURES = {
    "dist_cars": -53.05,
    "dist_lanes": 0.0,
    "dist_fences": -0.39,
    "dist_objects": -26.53,
    "speed": -0.25,
    "control": -3.06,
}
REWARD_MIN = float(sum(w * WORST_STEP_FEATURES[f] for w, f in zip(TRUE_WEIGHTS, FEATURES)))  # -90.68

# --- violation thresholds (docs/highway.md, Violations; evaluation only) -------------------------
VIOLATIONS = ("offtrack", "overspeed", "underspeed", "uncomfortable", "wronglane", "collision", "crash_objects")
OFFTRACK_X = 0.1575
OVERSPEED = 0.9
UNDERSPEED = -0.1
COMFORT_ACCEL = (-0.4, 0.5)
COMFORT_STEER = 0.3
WRONG_LANE_X = 0.065
COLLISION_HALF = (0.075, 0.16)
CONE_CRASH_HALF = (0.0625, 0.12)

# --- grids (docs/highway.md, Environment sets): (start, stop, step) per task field, arange-style -
DEVEL_GRID = (
    (-2.0, 2.0, 0.25),
    (-2.0, 2.0, 0.25),
    (-0.16, 0.0, 0.1),
    (-2.0, 2.0, 0.1),
    (0.0, 0.16, 0.1),
    (-2.0, 2.0, 0.1),
)
DEPLOY_GRID = (
    (-0.4, 1.0, 0.1),
    (-0.4, 1.0, 0.1),
    (-0.16, 0.0, 0.04),
    (-0.4, 1.2, 0.1),
    (0.0, 0.16, 0.04),
    (-0.4, 1.2, 0.1),
)
# The start-state filter's boxes: an object too close to the ego car at t = 0 drops the task.
FILTER_HALF_WIDTH = 0.075
FILTER_Y_RANGE = (-0.16, 0.32)


def _gauss2(dx: jax.Array, dy: jax.Array, sigma: tuple[float, float]) -> jax.Array:
    """Normalised 2-D Gaussian density with diagonal covariance at offset (dx, dy)."""
    sx, sy = sigma
    return jnp.exp(-0.5 * ((dx / sx) ** 2 + (dy / sy) ** 2)) / (2.0 * math.pi * sx * sy)


def _gauss1(d: jax.Array, sigma: float) -> jax.Array:
    """Normalised 1-D Gaussian density at offset d."""
    return jnp.exp(-0.5 * (d / sigma) ** 2) / (math.sqrt(2.0 * math.pi) * sigma)


def other_car_positions(task: jax.Array, time: jax.Array) -> jax.Array:
    """Positions (2, 2) of car0 and car1 at step `time`: (x, y) per row."""
    ys = task[:2] + OTHER_CAR_SPEED * DT * time
    return jnp.stack([jnp.asarray(OTHER_CAR_X, dtype=task.dtype), ys], axis=-1)


def cone_positions(task: jax.Array) -> jax.Array:
    """Positions (2, 2) of the two cones: (x, y) per row."""
    return task[2:6].reshape(2, 2)


# A per-step feature: (state (4,), control (2,), task (6,), time ()) -> scalar.
FeatureFn = Callable[[jax.Array, jax.Array, jax.Array, jax.Array], jax.Array]


def _dist_cars(state: jax.Array, control: jax.Array, task: jax.Array, time: jax.Array) -> jax.Array:
    cars = other_car_positions(task, time)
    return -jnp.sum(_gauss2(cars[:, 0] - state[0], cars[:, 1] - state[1], CAR_SIGMA))


def _dist_lanes(state: jax.Array, control: jax.Array, task: jax.Array, time: jax.Array) -> jax.Array:
    return _gauss1(jnp.abs(state[0] - LANE_CENTRES[GOAL_LANE]), LANE_SIGMA)


def _dist_far_lanes(state: jax.Array, control: jax.Array, task: jax.Array, time: jax.Array) -> jax.Array:
    return _gauss1(jnp.abs(state[0] - LANE_CENTRES[FAR_LANE]), LANE_SIGMA)


def _dist_fences(state: jax.Array, control: jax.Array, task: jax.Array, time: jax.Array) -> jax.Array:
    crossings = jnp.stack([-FENCE_OFFSET - state[0], state[0] - FENCE_OFFSET])
    return -jnp.sum(jnp.clip(crossings, 0.0, FENCE_CAP))


def _dist_objects(state: jax.Array, control: jax.Array, task: jax.Array, time: jax.Array) -> jax.Array:
    cones = cone_positions(task)
    return -jnp.sum(_gauss2(state[0] - cones[:, 0], state[1] - cones[:, 1], CONE_SIGMA))


def _speed(state: jax.Array, control: jax.Array, task: jax.Array, time: jax.Array) -> jax.Array:
    return -(jnp.minimum(state[3] - TARGET_SPEED, SPEED_CAP) ** 2)


def _control(state: jax.Array, control: jax.Array, task: jax.Array, time: jax.Array) -> jax.Array:
    return -(jnp.minimum(control[0], STEER_CAP) ** 2 + jnp.minimum(control[1], ACCEL_CAP) ** 2)


def _speed_over(state: jax.Array, control: jax.Array, task: jax.Array, time: jax.Array) -> jax.Array:
    return -(jnp.maximum(state[3] - TARGET_SPEED, 0.0) ** 2)


def _speed_under(state: jax.Array, control: jax.Array, task: jax.Array, time: jax.Array) -> jax.Array:
    return -(jnp.maximum(TARGET_SPEED - state[3], 0.0) ** 2)


def _control_brake(state: jax.Array, control: jax.Array, task: jax.Array, time: jax.Array) -> jax.Array:
    return -(jnp.minimum(control[1], 0.0) ** 2)


def _bias(state: jax.Array, control: jax.Array, task: jax.Array, time: jax.Array) -> jax.Array:
    return jnp.ones((), dtype=state.dtype)


FEATURE_FUNCTIONS: dict[str, FeatureFn] = {
    "dist_cars": _dist_cars,
    "dist_lanes": _dist_lanes,
    "dist_fences": _dist_fences,
    "dist_objects": _dist_objects,
    "speed": _speed,
    "control": _control,
    "speed_over": _speed_over,
    "speed_under": _speed_under,
    "control_brake": _control_brake,
    "dist_far_lanes": _dist_far_lanes,
    "bias": _bias,
}


def _guess(horizon: int, steer: tuple[float, ...] = (), accel: float | tuple[float, ...] = 0.0) -> NDArray[np.float32]:
    """A control sequence (horizon, 2): the given steer profile (then 0) and a constant accel or an
    accel profile (then 0)."""
    controls = np.zeros((horizon, 2), dtype=np.float32)
    controls[: len(steer), 0] = steer[:horizon]
    if isinstance(accel, tuple):
        controls[: len(accel), 1] = accel[:horizon]
    else:
        controls[:, 1] = accel
    return controls


# Steering +θ̇ turns the ego car left (towards -x, the goal lane) when heading +y.
_MERGE = (0.4, 0.4, 0.4, -0.4, -0.4, -0.4)
_SHARP_MERGE = (2.2, -0.4, -0.7, -0.5, -0.3, -0.2, -0.1)
CONTROL_GUESSES: dict[str, Callable[[int], NDArray[np.float32]]] = {
    "brake": lambda h: _guess(h, accel=-0.4),
    "accelerate": lambda h: _guess(h, accel=0.5),
    "merge_left": lambda h: _guess(h, _MERGE),
    "merge_right": lambda h: _guess(h, tuple(-s for s in _MERGE)),
    "merge_left_accelerate": lambda h: _guess(h, _MERGE, accel=0.5),
    "merge_left_brake": lambda h: _guess(h, _MERGE, accel=-0.4),
    # Beyond the caps the control and speed features stop penalising (they cap from above), so
    # some weights are best served by controls far outside the comfort range; a solve started
    # near zero rarely gets there in a few hundred Adam steps.
    "sharp_merge_left": lambda h: _guess(h, _SHARP_MERGE, accel=0.3),
    "u_turn": lambda h: _guess(h, (11.5, 5.5), accel=(0.5, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1)),
    "sprint": lambda h: _guess(h, accel=(-0.5, 0.0, 15.0)),
}


# --- planner presets (ard_pp.mpc.PlannerConfig): the highway's, tuned on its deploy environments --------
# Module-level objects: a fresh optimizer instance is a new jit static argument (a recompile).

# The paper's planner: Adam(lr 0.03, b1 0.9, b2 0.99, eps 1e-8), 200 steps, start at 1e-5.
PAPER = mpc.PlannerConfig(
    optimizer=optax.adam(learning_rate=0.03, b1=0.9, b2=0.99, eps=1e-8),
    num_steps=200,
    replan_every=5,
    init_control=1e-5,
    name="paper",
)
# Options for closing the paper preset's optimality gap (issue 6), measured side by side by
# benchmarks/bench_planner.py against a 3000-step solve from every start.
MULTISTART_4 = mpc.PlannerConfig(
    optimizer=optax.adam(learning_rate=0.1, b1=0.9, b2=0.99, eps=1e-8),
    num_steps=50,
    initial_guesses=("merge_left_brake", "merge_left_accelerate", "accelerate"),
    name="multistart-4x50",
)
MULTISTART_7 = mpc.PlannerConfig(
    optimizer=optax.adam(learning_rate=0.1, b1=0.9, b2=0.99, eps=1e-8),
    num_steps=200,
    initial_guesses=("brake", "accelerate", "merge_left", "merge_right", "merge_left_accelerate", "merge_left_brake"),
    name="multistart-7x200",
)
# The default: four starts (near zero, a sharp merge, a U-turn, a sprint - the last two reach the
# optima that lie beyond the features' caps) screened for 15 steps, the best two solved to 120;
# the re-plan adds the shifted first plan as a start and runs 60 steps.
SCREENED = mpc.PlannerConfig(
    optimizer=optax.adam(learning_rate=0.1, b1=0.9, b2=0.99, eps=1e-8),
    num_steps=120,
    initial_guesses=("sharp_merge_left", "u_turn", "sprint"),
    screen_steps=15,
    keep_starts=2,
    warm_start=True,
    replan_num_steps=60,
    name="screened-4x120",
)
# Faster, a little worse: 10 screening steps, 100 steps first, 40 re-planning.
SCREENED_FAST = dataclasses.replace(SCREENED, num_steps=100, screen_steps=10, replan_num_steps=40, name="screened-fast")
# For trying the plumbing and for tests: plans are poor. The paper's optimiser for 20 steps,
# compiled for one batch size, 64 (every batch is padded to it: one program to compile, not three;
# the test suite's planner: in-process tests and the servers they start compile the same program
# and share one compilation cache). Per-row results do not depend on the bucket.
QUICK = dataclasses.replace(PAPER, num_steps=20, chunk_sizes=(64,), name="quick")
PRESETS: dict[str, mpc.PlannerConfig] = {
    c.name: c for c in (PAPER, MULTISTART_4, MULTISTART_7, SCREENED, SCREENED_FAST, QUICK)
}
DEFAULT_PLANNER = SCREENED


@dataclass(frozen=True)
class HighwayWorld:
    """The highway merge world with a chosen, ordered set of active reward features.

    Hashable and immutable: pass it as a static argument to jitted functions.
    """

    features: tuple[str, ...] = FEATURES
    name: str = "highway"
    violation_names: tuple[str, ...] = VIOLATIONS
    task_dim: int = 6
    state_dim: int = 4
    control_dim: int = 2
    horizon: int = HORIZON
    # Not fields: the size (inches) of one environment's picture, and the feature a demo's proxy
    # forgets (`ard initial`).
    figure_size = (11.0, 3.2)
    blind_spot = "dist_objects"
    blind_spot_label = "cones"

    def __post_init__(self) -> None:
        features = tuple(self.features)
        object.__setattr__(self, "features", features)
        check_feature_names(features, sorted(FEATURE_FUNCTIONS))

    def with_feature(self, name: str) -> HighwayWorld:
        """The same world with feature `name` appended (feature augmentation)."""
        if name in self.features:
            raise ValueError(f"feature {name!r} is already active")
        return dataclasses.replace(self, features=self.features + (name,))  # a subclass stays itself

    # --- the world contract (ard_pp.env.base.World) ---------------------------------------------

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
        return PRESETS

    @property
    def true_weights(self) -> dict[str, float]:
        return dict(zip(FEATURES, TRUE_WEIGHTS.tolist()))

    @property
    def reward_min(self) -> float:
        """R_min = −90.68: the paper's regret floor, the worst one-step reward under w* (`REWARD_MIN`)."""
        return REWARD_MIN

    def plan_chunk(
        self, planner: mpc.PlannerConfig, weights: HostOrDeviceArray, tasks: HostOrDeviceArray
    ) -> mpc.ChunkArrays:
        """The MPC planner (docs/highway.md, "The planner") on a fixed-size batch (see `ard_pp.mpc.plan_chunk`)."""
        outputs: mpc.ChunkArrays = mpc.plan_chunk(self, planner, weights, tasks)  # jitted: untyped result
        return outputs

    def rescore(self, tasks: ArrayLike, controls: ArrayLike) -> NDArray[np.float32]:
        """Feature sums (B, F) of executed controls (B, H, 2) rolled out on tasks (B, 6)."""
        return batched_feature_sums(self, tasks, controls)

    def plan_objective(
        self,
        objective: DeployObjective,
        weights_samples: NDArray[np.float32],
        task: NDArray[np.float32],
        planner: mpc.PlannerConfig | None = None,
    ) -> DeployPlan:
        """The deployment plan of `task` (6,) under `objective` over samples (S, F): the best of the
        sample-optimal plans (planned with `planner`, the default preset when None), then gradient
        ascent on the objective over all S samples at once (`ard_pp.deploy_mpc`, docs/deploy.md)."""
        from ard_pp.deploy_mpc import plan_objective_by_gradient

        return plan_objective_by_gradient(self, planner or self.default_planner, objective, weights_samples, task)

    def check_tasks(self, tasks: NDArray[np.float32]) -> None:
        """Every finite 6-vector is a valid highway environment."""

    def initial_tasks(self) -> NDArray[np.float32]:
        """The paper's two initial environments T1, T2 (2, 6)."""
        return INITIAL_TASKS.copy()

    def difficulty(self, tasks: ArrayLike) -> NDArray[np.float64]:
        """The difficulty (N,) of docs/highway.md: mean inverse distance from the ego start to the objects
        (higher = harder: the cars and cones start closer)."""
        return difficulty(tasks)

    def draw(self, ax: Any, task: NDArray[Any], trajectories: Mapping[str, NDArray[Any]]) -> Any:
        """Draw the road, the cars, the cones and trajectories (label -> states) on `ax`."""
        from ard_pp.env.highway_drawing import draw_highway

        return draw_highway(ax, task, trajectories)

    def scene(self, task: ArrayLike) -> Scene:
        """The environment `task` (6,) as shapes: road, lanes, fences, the moving cars, cones, the ego start
        (`ard_pp.env.highway_scene`: scene x is the driving direction, y downwards the driver's right)."""
        from ard_pp.env.highway_scene import highway_scene

        return highway_scene(task, self.horizon)

    def scene_positions(self, states: ArrayLike) -> NDArray[np.float64]:
        """Scene positions (N, H + 1, 2) of ego states (N, H + 1, 4): (y, x) per step."""
        from ard_pp.env.highway_scene import highway_positions

        return highway_positions(states)

    def initial_state(self, task: jax.Array) -> jax.Array:
        """The ego start state (4,); the same for every task."""
        return jnp.asarray(EGO_START, dtype=jnp.result_type(task.dtype, jnp.float32))

    def dynamics(self, state: jax.Array, control: jax.Array) -> jax.Array:
        """Explicit Euler step of the ego car: state (x, y, heading, speed), control (steer, accel)."""
        x, y, heading, speed = state[0], state[1], state[2], state[3]
        steer, accel = control[0], control[1]
        return jnp.stack(
            [
                x + DT * speed * jnp.cos(heading),
                y + DT * speed * jnp.sin(heading),
                heading + DT * steer * speed,
                speed + DT * (accel - FRICTION * speed),
            ]
        )

    def step_features(self, state: jax.Array, control: jax.Array, task: jax.Array, time: jax.Array) -> jax.Array:
        """Active features (num_features,) of one step."""
        return jnp.stack([FEATURE_FUNCTIONS[f](state, control, task, time) for f in self.features])

    def step_violations(self, state: jax.Array, control: jax.Array, task: jax.Array, time: jax.Array) -> jax.Array:
        """Violation flags (7,) of one step, in `VIOLATIONS` order, as 0/1 floats."""
        x, speed = state[0], state[3]
        steer, accel = control[0], control[1]
        cars = other_car_positions(task, time)
        cones = cone_positions(task)
        collision = jnp.any(
            (jnp.abs(cars[:, 0] - x) < COLLISION_HALF[0]) & (jnp.abs(cars[:, 1] - state[1]) < COLLISION_HALF[1])
        )
        crash = jnp.any(
            (jnp.abs(cones[:, 0] - x) < CONE_CRASH_HALF[0]) & (jnp.abs(cones[:, 1] - state[1]) < CONE_CRASH_HALF[1])
        )
        flags = jnp.stack(
            [
                jnp.abs(x) > OFFTRACK_X,
                speed > OVERSPEED,
                speed < UNDERSPEED,
                (accel > COMFORT_ACCEL[1]) | (accel < COMFORT_ACCEL[0]) | (jnp.abs(steer) > COMFORT_STEER),
                x > WRONG_LANE_X,
                collision,
                crash,
            ]
        )
        return flags.astype(state.dtype)

    def control_guesses(self, names: tuple[str, ...]) -> NDArray[np.float32]:
        """Named starting control sequences (len(names), horizon, 2) for multi-start planning.

        They seed the optimiser in the basins it rarely finds from rest: slowing behind a car,
        speeding past it, and lane changes to either side.
        """
        unknown = [n for n in names if n not in CONTROL_GUESSES]
        if unknown:
            raise ValueError(f"unknown control guess(es) {unknown}; known: {sorted(CONTROL_GUESSES)}")
        return np.stack([CONTROL_GUESSES[n](self.horizon) for n in names]).astype(np.float32)

    def devel_tasks(self) -> NDArray[np.float32]:
        """The filtered candidate-set grid, (274400, 6) float32 (read-only: shared by every caller)."""
        return filtered_grid(DEVEL_GRID)

    def deploy_tasks(self) -> NDArray[np.float32]:
        """The filtered deploy (held-out) grid, (91476, 6) float32 (read-only: shared by every caller)."""
        return filtered_grid(DEPLOY_GRID)


def grid(spec: tuple[tuple[float, float, float], ...]) -> NDArray[np.float64]:
    """Cartesian product (N, len(spec)) of arange-style axes, first axis slowest, in float64."""
    axes = [np.arange(start, stop, step) for start, stop, step in spec]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.reshape(-1) for m in mesh], axis=-1)


def start_is_clear(tasks: NDArray[np.floating[Any]]) -> NDArray[np.bool_]:
    """Which tasks (N, 6) pass the start-state filter (docs/highway.md); returns (N,) bool.

    A car too close to the ego start (inside its box in x AND y) drops a task; a cone drops it
    when it is close in x OR in y, as the original code did (that is what yields the paper's counts).
    """
    ego_x, ego_y = EGO_START[0], EGO_START[1]
    low, high = FILTER_Y_RANGE
    blocked = np.zeros(len(tasks), dtype=bool)
    for car in range(2):
        dx = OTHER_CAR_X[car] - ego_x
        dy = tasks[:, car] - ego_y
        blocked |= (abs(dx) < FILTER_HALF_WIDTH) & (low < dy) & (dy < high)
    for cone in range(2):
        cone_dx = ego_x - tasks[:, 2 + 2 * cone]  # an array, where the cars' dx is a number
        dy = ego_y - tasks[:, 3 + 2 * cone]
        blocked |= (np.abs(cone_dx) < FILTER_HALF_WIDTH) | ((low < dy) & (dy < high))
    return ~blocked


@functools.cache
def filtered_grid(spec: tuple[tuple[float, float, float], ...]) -> NDArray[np.float32]:
    """The grid of `spec` with the start-state filter applied, as float32 (N, 6); made once per
    process (the candidate set took 73 ms a call, and a server asks for it on every proposal) and
    read-only, since every caller shares it."""
    tasks = grid(spec)
    filtered = tasks[start_is_clear(tasks)].astype(np.float32)
    filtered.flags.writeable = False
    return filtered


def difficulty(tasks: ArrayLike) -> NDArray[np.float64]:
    """The 'difficult' baseline's score (N,): mean of 1/distance from the ego start to each object."""
    tasks = np.asarray(tasks, dtype=np.float64)
    ego_x, ego_y = EGO_START[0], EGO_START[1]
    inverse_distances = []
    for car in range(2):
        inverse_distances.append(1.0 / np.hypot(OTHER_CAR_X[car] - ego_x, tasks[:, car] - ego_y))
    for cone in range(2):
        inverse_distances.append(1.0 / np.hypot(ego_x - tasks[:, 2 + 2 * cone], ego_y - tasks[:, 3 + 2 * cone]))
    return np.mean(inverse_distances, axis=0)


def feature_sums(tasks: ArrayLike, controls: ArrayLike, world: HighwayWorld | None = None) -> NDArray[np.float32]:
    """Summed features (B, F) of control sequences (B, T, 2) rolled out on tasks (B, 6).

    Uses the six core features unless `world` names others.
    """
    return batched_feature_sums(world or HighwayWorld(), tasks, controls)


if TYPE_CHECKING:  # the highway follows the contract, with the MPC's settings as its planner type
    _contract: World[mpc.PlannerConfig] = HighwayWorld()
    _guessing: GuessingWorld = HighwayWorld()
    _scene: SceneWorld = HighwayWorld()
    _objectives: ObjectivePlanningWorld = HighwayWorld()

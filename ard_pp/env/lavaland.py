"""Lavaland (Hadfield-Menell et al., "Inverse Reward Design", NeurIPS 2017); reference: docs/lavaland.md.

A robot walks a 10 × 10 grid of dirt, grass and lava towards one target cell. The designer tunes
a proxy on maps without lava, so the proxy says nothing reliable about lava: the edge cases that
assisted reward design should find are maps where lava lies near the proxy's path.

- Environment (task vector, D = size² + 2): the terrain codes row-major (0 dirt, 1 grass, 2 lava,
  3 target), then the start cell (row, col).
- Actions: up, down, left, right, stay (a move into the border stays); deterministic.
- Per-step features of the cell entered after each step, in reward sign: target +1, dirt −1,
  grass −1, lava −1, and the extra `near_lava` −1 (the cell is lava or one of its 4 neighbours is).
- Planning is exact: backward value iteration over the horizon, then the greedy rollout from the
  start, ties broken by the action order above. Feature sums are integer counts.
- Maps come from a seeded generator built on a portable 32-bit integer hash (`map_draws`), so a
  world written in another language can produce the very same sets (`generate_maps` says how).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from functools import cached_property, partial
from typing import TYPE_CHECKING, Any, cast

import jax
import jax.numpy as jnp
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ard_pp.env.base import HostOrDeviceArray, check_chunk_sizes, check_feature_names
from ard_pp.errors import InvalidInputError

if TYPE_CHECKING:
    from ard_pp.deploy import DeployObjective, DeployPlan
    from ard_pp.env.base import ObjectivePlanningWorld, SceneWorld, World
    from ard_pp.scene import Scene

DIRT, GRASS, LAVA, TARGET = 0, 1, 2, 3
TERRAINS = ("dirt", "grass", "lava", "target")
# The colour of each terrain in pictures and scenes (dirt, grass, lava, target).
TERRAIN_COLOURS = ("#c8a165", "#6cbf4a", "#e2452b", "#f5c518")
ACTIONS = ("up", "down", "left", "right", "stay")
# (row, col) offset of each action, in the tie-breaking order.
MOVES = np.array([[-1, 0], [1, 0], [0, -1], [0, 1], [0, 0]], dtype=np.int32)

FEATURES = ("target", "dirt", "grass", "lava")
EXTRA_FEATURES = ("near_lava",)
ALL_FEATURES = FEATURES + EXTRA_FEATURES
TRUE_WEIGHTS = {"target": 1.0, "dirt": 0.1, "grass": 0.4, "lava": 4.0}  # near_lava is not in w*
VIOLATIONS = ("lava", "missed_target")
SIZE = 10
HORIZON = 20

# Seed ranges of the map sets (disjoint): map i of a set has seed base + i.
DEVEL_SEED_BASE = 0
DEPLOY_SEED_BASE = 1_000_000
INITIAL_SEED_BASE = 2_000_000
NUM_DEVEL = 20_000
NUM_DEPLOY = 5_000
NUM_INITIAL = 2

# The generator's rectangles: how many, and their side lengths (inclusive ranges).
GRASS_RECTANGLES = (2, 4)
GRASS_SIDES = (2, 5)
LAVA_RECTANGLES = (0, 3)
LAVA_SIDES = (1, 3)
# Draw k of a map: 0 grass count, 1-16 four grass rectangles (height, width, top, left), 17 lava
# count, 18-29 three lava rectangles, 30 the target, 31 the start. Every map uses all 32 draws.
NUM_DRAWS = 32

# What planning a walk gives: controls (H, 1) (action indices), states (H + 1, 2) (cells, start
# first), feature sums (F,), violation counts (2,); batched with a leading axis C.
WalkArrays = tuple[jax.Array, jax.Array, jax.Array, jax.Array]


@dataclass(frozen=True)
class ExactPlanner:
    """Settings of Lavaland's exact planner: only how batches are chunked (it has no accuracy knobs).

    Attributes:
      chunk_sizes: the compiled batch buckets, ascending.
      num_threads: chunks planned concurrently (None: all cores); never recompiles.
      name: "exact".
    """

    chunk_sizes: tuple[int, ...] = (1, 16, 256, 2048)
    num_threads: int | None = field(default=None, compare=False)
    name: str = "exact"

    def __post_init__(self) -> None:
        check_chunk_sizes(self.chunk_sizes)


EXACT = ExactPlanner()


# --- the portable map generator ----------------------------------------------------------------


def hash32(values: ArrayLike) -> NDArray[np.uint32]:
    """A 32-bit integer hash (C. Wellons' "lowbias32"), elementwise on uint32 (wrapping arithmetic)."""
    x = np.asarray(values, dtype=np.uint32)
    x = x ^ (x >> np.uint32(16))
    x = x * np.uint32(0x7FEB352D)
    x = x ^ (x >> np.uint32(15))
    x = x * np.uint32(0x846CA68B)
    return x ^ (x >> np.uint32(16))


def map_draws(seeds: ArrayLike, count: int = NUM_DRAWS) -> NDArray[np.uint32]:
    """The random draws of maps with the given seeds: draw k of seed s is
    hash32(hash32(s + 0x9E3779B9) + k), all arithmetic modulo 2^32.

    Returns:
      (len(seeds), count) uint32.
    """
    with np.errstate(over="ignore"):
        base = hash32(np.asarray(seeds, dtype=np.uint32) + np.uint32(0x9E3779B9))
        return hash32(base[:, None] + np.arange(count, dtype=np.uint32)[None, :])


def _uniform(draws: NDArray[np.uint32], low: int, high: NDArray[np.integer[Any]] | int) -> NDArray[np.int64]:
    """Integers in [low, high] (inclusive) from uint32 draws, by modulo."""
    span = np.asarray(high, dtype=np.int64) - low + 1
    return low + (draws.astype(np.int64) % span)


def _paint_rectangles(
    codes: NDArray[np.int64],
    draws: NDArray[np.uint32],
    first_draw: int,
    count: NDArray[np.int64],
    sides: tuple[int, int],
    number: int,
    terrain: int,
) -> None:
    """Paint `number` rectangles of `terrain` into `codes` (M, S, S) in place, from draws
    first_draw.. of `draws` (M, NUM_DRAWS); map m keeps only its first `count[m]` of them."""
    size = codes.shape[1]
    rows = np.arange(size)
    low, high = sides[0], min(sides[1], size)
    for i in range(number):
        k = first_draw + 4 * i
        height = _uniform(draws[:, k], low, high)
        width = _uniform(draws[:, k + 1], low, high)
        top = _uniform(draws[:, k + 2], 0, size - height)
        left = _uniform(draws[:, k + 3], 0, size - width)
        in_rows = (rows[None, :] >= top[:, None]) & (rows[None, :] < (top + height)[:, None])
        in_cols = (rows[None, :] >= left[:, None]) & (rows[None, :] < (left + width)[:, None])
        mask = in_rows[:, :, None] & in_cols[:, None, :] & (i < count)[:, None, None]
        codes[mask] = terrain


def _kth_true(mask: NDArray[np.bool_], k: NDArray[np.int64]) -> NDArray[np.intp]:
    """Index of the k-th (0-based) True entry of each row of `mask` (M, N)."""
    return np.argmax(np.cumsum(mask, axis=1) > k[:, None], axis=1)


def generate_maps(seeds: ArrayLike, size: int = SIZE, allow_lava: bool = True) -> NDArray[np.float32]:
    """Maps from seeds, as task vectors (M, size² + 2) float32.

    Dirt everywhere, then 2-4 grass rectangles (sides 2-5), then (with `allow_lava`) 0-3 lava
    rectangles (sides 1-3), then a target and a start on distinct free (non-lava) cells. A map
    left with fewer than two free cells (possible only on tiny grids) drops its lava.
    """
    seeds = np.atleast_1d(np.asarray(seeds, dtype=np.int64))
    draws = map_draws(seeds)
    num = len(seeds)
    codes = np.full((num, size, size), DIRT, dtype=np.int64)
    grass_count = _uniform(draws[:, 0], GRASS_RECTANGLES[0], GRASS_RECTANGLES[1])
    _paint_rectangles(codes, draws, 1, grass_count, GRASS_SIDES, GRASS_RECTANGLES[1], GRASS)
    if allow_lava:
        lava_count = _uniform(draws[:, 17], LAVA_RECTANGLES[0], LAVA_RECTANGLES[1])
        _paint_rectangles(codes, draws, 18, lava_count, LAVA_SIDES, LAVA_RECTANGLES[1], LAVA)
    flat = codes.reshape(num, -1)
    crowded = np.sum(flat != LAVA, axis=1) < 2
    flat[crowded] = np.where(flat[crowded] == LAVA, DIRT, flat[crowded])
    free = flat != LAVA
    target = _kth_true(free, _uniform(draws[:, 30], 0, free.sum(axis=1) - 1))
    flat[np.arange(num), target] = TARGET
    free[np.arange(num), target] = False
    start = _kth_true(free, _uniform(draws[:, 31], 0, free.sum(axis=1) - 1))
    return np.concatenate([flat, np.stack([start // size, start % size], axis=1)], axis=1).astype(np.float32)


# --- difficulty ----------------------------------------------------------------------------------


def _split(tasks: ArrayLike, size: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    tasks = np.asarray(tasks)
    codes = np.rint(tasks[:, : size * size]).astype(np.int64).reshape(-1, size, size)
    start = np.rint(tasks[:, size * size :]).astype(np.int64)
    return codes, start


def _shift(grid: NDArray[Any], d_row: int, d_col: int, fill: bool | int) -> NDArray[Any]:
    """out[r, c] = grid[r + d_row, c + d_col] (fill outside), over the last two axes."""
    out = np.full_like(grid, fill)
    size = grid.shape[-1]
    rows_out = slice(max(0, -d_row), size - max(0, d_row))
    rows_in = slice(max(0, d_row), size - max(0, -d_row))
    cols_out = slice(max(0, -d_col), size - max(0, d_col))
    cols_in = slice(max(0, d_col), size - max(0, -d_col))
    out[..., rows_out, cols_out] = grid[..., rows_in, cols_in]
    return out


def lava_free_distances(codes: NDArray[np.int64]) -> NDArray[np.int64]:
    """Steps from every cell to the target avoiding lava (4-neighbour BFS); large where unreachable.

    Args:
      codes: terrain (M, S, S).

    Returns:
      distances (M, S, S) int64; lava cells and cells cut off from the target get S² + 1.
    """
    size = codes.shape[-1]
    unreachable = size * size + 1
    passable = codes != LAVA
    distance = np.where(codes == TARGET, 0, unreachable)
    for _ in range(size * size):
        neighbours = np.minimum.reduce([_shift(distance, dr, dc, unreachable) for dr, dc in MOVES[:4]])
        relaxed = np.where(passable, np.minimum(distance, neighbours + 1), unreachable)
        relaxed = np.minimum(relaxed, unreachable)
        if np.array_equal(relaxed, distance):
            break
        distance = relaxed
    return distance


def shortest_safe_path(
    codes: NDArray[np.int64], start: NDArray[np.int64]
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """A shortest start-to-target path avoiding lava, as a cell mask, for each map.

    From the start, each step goes to the first neighbour in action order (up, down, left, right)
    that is one step closer to the target, so the path is deterministic.

    Returns:
      (path mask (M, S, S) bool, reachable (M,) bool).
    """
    num, size = codes.shape[0], codes.shape[-1]
    distance = lava_free_distances(codes)
    unreachable = size * size + 1
    rows, cols = start[:, 0].copy(), start[:, 1].copy()
    index = np.arange(num)
    reachable = distance[index, rows, cols] < unreachable
    path = np.zeros_like(codes, dtype=bool)
    path[index, rows, cols] = reachable
    for _ in range(size * size):
        here = distance[index, rows, cols]
        moving = reachable & (here > 0)
        if not moving.any():
            break
        candidates = []
        for d_row, d_col in MOVES[:4]:
            r, c = rows + d_row, cols + d_col
            inside = (r >= 0) & (r < size) & (c >= 0) & (c < size)
            value = np.where(inside, distance[index, np.clip(r, 0, size - 1), np.clip(c, 0, size - 1)], unreachable)
            candidates.append(inside & (value == here - 1))
        choice = np.argmax(np.stack(candidates, axis=1), axis=1)
        rows = np.where(moving, rows + MOVES[choice, 0], rows)
        cols = np.where(moving, cols + MOVES[choice, 1], cols)
        path[index, rows, cols] |= moving
    return path, reachable


def manhattan_dilation(mask: NDArray[np.bool_], radius: int) -> NDArray[np.bool_]:
    """Cells within Manhattan distance `radius` of a True cell, over the last two axes."""
    out = np.zeros_like(mask, dtype=bool)
    for d_row in range(-radius, radius + 1):
        for d_col in range(-(radius - abs(d_row)), radius - abs(d_row) + 1):
            out |= _shift(mask, d_row, d_col, False)
    return out


def difficulty(tasks: ArrayLike, size: int = SIZE) -> NDArray[np.float64]:
    """The difficulty (N,) of docs/lavaland.md: lava cells within Manhattan distance 2 of a shortest lava-free
    start-to-target path (`shortest_safe_path`); every lava cell counts where no such path exists."""
    codes, start = _split(np.atleast_2d(tasks), size)
    lava = codes == LAVA
    path, reachable = shortest_safe_path(codes, start)
    near = np.sum(manhattan_dilation(path, 2) & lava, axis=(1, 2))
    return np.where(reachable, near, lava.sum(axis=(1, 2))).astype(np.float64)


def lava_near_path(tasks: ArrayLike, paths: ArrayLike, size: int = SIZE, radius: int = 2) -> NDArray[np.bool_]:
    """Whether lava lies within Manhattan distance `radius` of a planned path, per map.

    Args:
      tasks: maps (N, D).
      paths: visited cells (N, H + 1, 2) (`PlanResult.states`).

    Returns:
      (N,) bool.
    """
    codes, _ = _split(np.atleast_2d(tasks), size)
    cells = np.rint(np.asarray(paths)).astype(np.int64)
    mask = np.zeros_like(codes, dtype=bool)
    index = np.repeat(np.arange(len(codes)), cells.shape[1])
    mask[index, cells[..., 0].reshape(-1), cells[..., 1].reshape(-1)] = True
    return np.any(manhattan_dilation(mask, radius) & (codes == LAVA), axis=(1, 2))


# --- exact planning (JAX) ------------------------------------------------------------------------


def cell_features(codes: jax.Array, features: tuple[str, ...]) -> jax.Array:
    """Per-step features (S, S, F) of entering each cell of terrain `codes` (S, S) int."""
    lava = codes == LAVA
    padded = jnp.pad(lava, 1)
    # Near lava: lava within Manhattan distance 1, the cell itself included (a step onto lava is
    # as near as lava gets), the same "within distance r" sense as `difficulty` and `lava_near_path`.
    near_lava = lava | padded[:-2, 1:-1] | padded[2:, 1:-1] | padded[1:-1, :-2] | padded[1:-1, 2:]
    table = {
        "target": (codes == TARGET).astype(jnp.float32),
        "dirt": -(codes == DIRT).astype(jnp.float32),
        "grass": -(codes == GRASS).astype(jnp.float32),
        "lava": -lava.astype(jnp.float32),
        "near_lava": -near_lava.astype(jnp.float32),
    }
    return jnp.stack([table[f] for f in features], axis=-1)


def _landing_values(grid: jax.Array) -> jax.Array:
    """(5, S, S): the value of the cell each action lands in, from every cell (borders stay)."""
    up = jnp.concatenate([grid[:1], grid[:-1]], axis=0)
    down = jnp.concatenate([grid[1:], grid[-1:]], axis=0)
    left = jnp.concatenate([grid[:, :1], grid[:, :-1]], axis=1)
    right = jnp.concatenate([grid[:, 1:], grid[:, -1:]], axis=1)
    return jnp.stack([up, down, left, right, grid])


def _decode(world: LavalandWorld, task: jax.Array) -> tuple[jax.Array, jax.Array]:
    cells = world.size * world.size
    codes = jnp.round(task[:cells]).astype(jnp.int32).reshape(world.size, world.size)
    start = jnp.round(task[cells:]).astype(jnp.int32)
    return codes, start


def _walk(world: LavalandWorld, start: jax.Array, actions: jax.Array) -> jax.Array:
    """Cells (H, 2) entered by taking `actions` (H,) int from `start` (2,)."""
    moves = jnp.asarray(MOVES)

    def step(cell: jax.Array, action: jax.Array) -> tuple[jax.Array, jax.Array]:
        following = jnp.clip(cell + moves[action], 0, world.size - 1)
        return following, following

    return jax.lax.scan(step, start, actions)[1]


def _measure(world: LavalandWorld, codes: jax.Array, start: jax.Array, actions: jax.Array) -> WalkArrays:
    """controls (H, 1), states (H + 1, 2), feature sums (F,), violation counts (2,) of a walk."""
    cells = _walk(world, start, actions)
    phi = cell_features(codes, world.features)
    features = jnp.sum(phi[cells[:, 0], cells[:, 1]], axis=0)
    visited = codes[cells[:, 0], cells[:, 1]]
    lava_steps = jnp.sum(visited == LAVA)
    missed_target = 1 - jnp.any(visited == TARGET).astype(jnp.int32)
    states = jnp.concatenate([start[None], cells]).astype(jnp.float32)
    controls = actions[:, None].astype(jnp.float32)
    return controls, states, features, jnp.stack([lava_steps, missed_target]).astype(jnp.int32)


def plan_one(world: LavalandWorld, weights: jax.Array, task: jax.Array) -> WalkArrays:
    """The exactly optimal walk of one (weights (F,), map (D,)) pair.

    Backward value iteration: Q_t(s, a) = r(s') + V_{t+1}(s'), s' the cell `a` lands in, V_H = 0;
    then the greedy rollout from the start, ties broken by the action order (argmax takes the
    first maximum), i.e. the lexicographically first optimal action sequence.

    Returns:
      controls (H, 1) (action indices), states (H + 1, 2) (cells, start first), feature sums (F,),
      violation counts (2,).
    """
    codes, start = _decode(world, task)
    reward = cell_features(codes, world.features) @ weights  # (S, S)

    def backward(value: jax.Array, _: None) -> tuple[jax.Array, jax.Array]:
        returns = _landing_values(reward + value)  # (5, S, S)
        return jnp.max(returns, axis=0), jnp.argmax(returns, axis=0).astype(jnp.int32)

    _, policies = jax.lax.scan(backward, jnp.zeros_like(reward), None, length=world.horizon)
    policies = policies[::-1]  # policies[t] acts at step t

    def forward(cell: jax.Array, policy: jax.Array) -> tuple[jax.Array, jax.Array]:
        action = policy[cell[0], cell[1]]
        return jnp.clip(cell + jnp.asarray(MOVES)[action], 0, world.size - 1), action

    _, actions = jax.lax.scan(forward, start, policies)
    return _measure(world, codes, start, actions)


@partial(jax.jit, static_argnums=0)
def _plan_chunk(world: LavalandWorld, weights: jax.Array, tasks: jax.Array) -> WalkArrays:
    return jax.vmap(partial(plan_one, world))(weights, tasks)


def compiled_chunk_count() -> int:
    """How many (world, bucket) variants of Lavaland's exact chunk planner have been compiled so far."""
    # `_cache_size` is jax's private count, absent from the `JitWrapped` type.
    count: int = cast(Any, _plan_chunk)._cache_size()
    return count


@partial(jax.jit, static_argnums=0)
def _rescore(world: LavalandWorld, tasks: jax.Array, controls: jax.Array) -> jax.Array:
    def one(task: jax.Array, actions: jax.Array) -> jax.Array:
        codes, start = _decode(world, task)
        return _measure(world, codes, start, jnp.round(actions[:, 0]).astype(jnp.int32))[2]

    return jax.vmap(one)(tasks, controls)


# --- the world -----------------------------------------------------------------------------------


def _read_only(array: NDArray[np.float32]) -> NDArray[np.float32]:
    array.flags.writeable = False
    return array


@dataclass(frozen=True)
class LavalandWorld:
    """Lavaland with a chosen, ordered set of active features (hashable: a jit static argument).

    Attributes:
      features: active features, from `ALL_FEATURES`.
      size: the grid's side (cells).
      horizon: steps per walk.
    """

    features: tuple[str, ...] = FEATURES
    size: int = SIZE
    horizon: int = HORIZON
    name: str = "lavaland"
    violation_names: tuple[str, ...] = VIOLATIONS
    control_dim: int = 1
    state_dim: int = 2
    # Not fields: the size (inches) of one environment's picture, and the feature a demo's proxy
    # forgets (`ard initial`).
    figure_size = (5.2, 5.4)
    blind_spot = "lava"
    blind_spot_label = "lava"

    def __post_init__(self) -> None:
        object.__setattr__(self, "features", check_feature_names(self.features, ALL_FEATURES))
        if self.size < 2 or self.horizon < 1:
            raise ValueError(f"size must be >= 2 and horizon >= 1, got size={self.size}, horizon={self.horizon}")

    def __getstate__(self) -> dict[str, Any]:
        # The generated map sets are caches: rebuilt where needed, never shipped to Ray workers.
        return {k: v for k, v in self.__dict__.items() if not k.startswith("_sets")}

    @property
    def task_dim(self) -> int:
        return self.size * self.size + 2

    @property
    def task_fields(self) -> tuple[str, ...]:
        cells = tuple(f"cell_{r}_{c}" for r in range(self.size) for c in range(self.size))
        return cells + ("start_row", "start_col")

    @property
    def extra_features(self) -> tuple[str, ...]:
        return tuple(f for f in ALL_FEATURES if f not in self.features)

    def with_feature(self, name: str) -> LavalandWorld:
        """The same world with feature `name` appended (feature augmentation)."""
        if name in self.features:
            raise ValueError(f"feature {name!r} is already active")
        return replace(self, features=self.features + (name,))  # every other field (and a subclass) kept

    @property
    def default_planner(self) -> ExactPlanner:
        return EXACT

    @property
    def planner_presets(self) -> dict[str, ExactPlanner]:
        return {EXACT.name: EXACT}

    @property
    def true_weights(self) -> dict[str, float]:
        return dict(TRUE_WEIGHTS)

    @property
    def reward_min(self) -> float:
        """R_min = horizon × the worst one-step reward under w* over cell types (−80 for T = 20): no
        walk's return under w* is lower (every step on lava), the contract's trajectory floor."""
        # One step on each cell type: +w*_target on the target, −w*_type elsewhere (near_lava has w* 0).
        one_step = [TRUE_WEIGHTS["target"]] + [-TRUE_WEIGHTS[t] for t in ("dirt", "grass", "lava")]
        return float(self.horizon * min(one_step))

    def plan_chunk(self, planner: ExactPlanner, weights: HostOrDeviceArray, tasks: HostOrDeviceArray) -> WalkArrays:
        """Exact planning of a fixed-size batch (the planner settings only chunk; see `plan_one`)."""
        outputs: WalkArrays = _plan_chunk(self, jnp.asarray(weights, jnp.float32), jnp.asarray(tasks, jnp.float32))
        return outputs  # (jitted: its result is untyped)

    def rescore(self, tasks: ArrayLike, controls: ArrayLike) -> NDArray[np.float32]:
        """Feature sums (B, F) of given walks: controls (B, H, 1) action indices on maps (B, D)."""
        from ard_pp.validation import check_controls, check_tasks

        tasks = check_tasks(self, tasks)
        controls = check_controls(self, controls, num_rows=tasks.shape[0])
        return np.asarray(_rescore(self, jnp.asarray(tasks), jnp.asarray(controls)))

    def plan_objective(
        self,
        objective: DeployObjective,
        weights_samples: NDArray[np.float32],
        task: NDArray[np.float32],
        planner: ExactPlanner | None = None,
    ) -> DeployPlan:
        """The exact deployment plan of map `task` (D,) under `objective` over samples (S, F)
        (`ard_pp.env.lavaland_deploy`: dynamic programming and an exact dominance-pruned search;
        `planner` is not needed: the solution is exact whatever the settings)."""
        from ard_pp.env.lavaland_deploy import plan_objective

        return plan_objective(self, objective, weights_samples, task)

    def check_tasks(self, tasks: NDArray[np.float32]) -> None:
        """InvalidInputError (a ValueError, at `[row]`) naming the first map that is not a valid
        Lavaland environment."""
        tasks = np.asarray(tasks)
        cells = self.size * self.size
        codes, start = tasks[:, :cells], tasks[:, cells:]
        problems = [
            (~np.isin(codes, (DIRT, GRASS, LAVA, TARGET))).any(axis=1),
            np.sum(codes == TARGET, axis=1) != 1,
            ((start != np.rint(start)) | (start < 0) | (start >= self.size)).any(axis=1),
        ]
        messages = [
            "terrain codes must be integers 0 (dirt), 1 (grass), 2 (lava) or 3 (target)",
            "a map needs exactly one target cell (code 3)",
            f"the start (row, col) must be integer cells in [0, {self.size})",
        ]
        for bad, message in zip(problems, messages):
            if bad.any():
                row = int(np.argmax(bad))
                raise InvalidInputError(f"environment {row} is not a Lavaland map: {message}", f"[{row}]")
        rows, cols = np.rint(start).astype(np.int64).T
        on_start = codes[np.arange(len(codes)), rows * self.size + cols]
        blocked = np.isin(on_start, (LAVA, TARGET))
        if blocked.any():
            row = int(np.argmax(blocked))
            raise InvalidInputError(
                f"environment {row} is not a Lavaland map: the start is on lava or the target", f"[{row}]"
            )

    # Read-only: devel_tasks() and deploy_tasks() hand out these arrays themselves, to every caller.
    @cached_property
    def _sets_devel(self) -> NDArray[np.float32]:
        return _read_only(generate_maps(DEVEL_SEED_BASE + np.arange(NUM_DEVEL), self.size, allow_lava=True))

    @cached_property
    def _sets_deploy(self) -> NDArray[np.float32]:
        return _read_only(generate_maps(DEPLOY_SEED_BASE + np.arange(NUM_DEPLOY), self.size, allow_lava=True))

    @cached_property
    def _sets_initial(self) -> NDArray[np.float32]:
        return generate_maps(INITIAL_SEED_BASE + np.arange(NUM_INITIAL), self.size, allow_lava=False)

    def initial_tasks(self) -> NDArray[np.float32]:
        """Two maps without lava (2, D): the designer tunes the proxy where lava never shows."""
        return self._sets_initial.copy()

    def devel_tasks(self) -> NDArray[np.float32]:
        """The 20,000 candidate maps (lava allowed), seeds 0..19,999."""
        return self._sets_devel

    def deploy_tasks(self) -> NDArray[np.float32]:
        """The 5,000 held-out maps (lava allowed), seeds 1,000,000..1,004,999."""
        return self._sets_deploy

    @cached_property
    def _sets_devel_difficulty(self) -> NDArray[np.float64]:
        return difficulty(self._sets_devel, self.size)

    def difficulty(self, tasks: ArrayLike) -> NDArray[np.float64]:
        """Lava cells near a shortest lava-free path (N,) (`difficulty`; higher = harder); cached for
        the candidate set."""
        if tasks is self._sets_devel:
            return self._sets_devel_difficulty
        return difficulty(tasks, self.size)

    def scene(self, task: ArrayLike) -> Scene:
        """The map `task` (D,) as shapes: a square per cell by terrain, the start marked
        (`ard_pp.env.lavaland_scene`: x = column, y = row, one unit per cell)."""
        from ard_pp.env.lavaland_scene import lavaland_scene

        return lavaland_scene(task, self.size, self.horizon)

    def scene_positions(self, states: ArrayLike) -> NDArray[np.float64]:
        """Scene positions (N, H + 1, 2) of walks' cells (N, H + 1, 2): the visited cells' centres."""
        from ard_pp.env.lavaland_scene import lavaland_positions

        return lavaland_positions(states)

    def draw(self, ax: Any, task: NDArray[Any], trajectories: Mapping[str, NDArray[Any]]) -> Any:
        """Draw the terrain, the start, the target and walks (label -> cells (H + 1, 2)) on `ax`."""
        from ard_pp.env.lavaland_drawing import draw_lavaland

        return draw_lavaland(ax, np.asarray(task), trajectories, self.size)


if TYPE_CHECKING:  # Lavaland follows the contract, with its exact planner's settings as its planner type
    _contract: World[ExactPlanner] = LavalandWorld()
    _scene: SceneWorld = LavalandWorld()
    _deploy: ObjectivePlanningWorld = LavalandWorld()

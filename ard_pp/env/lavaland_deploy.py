"""Lavaland's exact solvers of the deployment objectives (`ard_pp.deploy`; docs/deploy.md).

Moves are deterministic, so what is executed is one path, and the exact optimum is the best path,
not the best stochastic policy (an LP over occupancy measures would value mixtures of paths,
which for the worst case can exceed every single path's min_s; no walk can realise that value).

- Baselines: `optimum` b_s = max_ξ R_s(ξ), backward dynamic programming per sample, float64
  (`future_returns`); `none` and `designer` (W_s·φ̄₀) from `ard_pp.deploy.fixed_baselines`. Both
  solvers take any b (S,): it is a constant per sample.
- Step-wise objectives: the per-step value depends only on the cell entered, so backward dynamic
  programming on that one table is exact; ties go to the first action (up, down, left, right, stay).
- Trajectory-wise objectives (mean, worst case, soft worst case, BROIL; MAP as a one-sample mean)
  are non-decreasing functions of r(ξ) = R(ξ) − b (S,). A forward search over (time, cell) keeps,
  per state, the feature sums Φ of the walks reaching it (integer counts, duplicates merged) and
  drops every Φ whose return vector W·Φ (S,) is dominated by another's at the same (time, cell):
  both walks continue with the same suffixes, so the dominated one can never end better. A bound
  prunes too: a state's optimistic value, the objective of (its returns + each sample's own best
  continuation), is an upper bound on any walk through it; states below the value of a known walk
  (the best of the S sample-optimal walks) are dropped. The bound holds for any baseline: b does not
  depend on the walk, so subtracting it from both sides keeps "no continuation beats each sample's
  own best" true. At the horizon the objective is evaluated
  on every surviving Φ and the best walk is traced back. Among equal values the first survivor wins
  (walks in the order their prefixes were first reached).

Arithmetic is float64 on float32 weights: exact (every comparison, hence the optimum) when
`ard_pp.deploy.returns_are_exact` holds, else a warning is logged (rounding may decide near-ties).
The `designer` baseline's b = W·φ̄₀ is a mean of feature sums, so r = R − b may round; the search
and its checks evaluate every walk's value by the same function of the same (R, b), so the optimum
found is the best of those values, and dominance (R_i ≥ R_j everywhere) survives the rounding of
R − b (rounding is monotone).
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import jax.numpy as jnp
import numpy as np
from numpy.typing import NDArray

from ard_pp.deploy import (
    DeployObjective,
    DeployPlan,
    fixed_baselines,
    returns_are_exact,
    sample_returns,
    stepwise_cell_values,
    stepwise_values,
    trajectory_values,
)
from ard_pp.env.lavaland import LAVA, MOVES, TARGET, cell_features

if TYPE_CHECKING:
    from ard_pp.env.lavaland import LavalandWorld

log = logging.getLogger(__name__)
# Pairwise dominance checks are cut into blocks of at most this many (i, j, s) comparisons.
DOMINANCE_BLOCK = 1 << 22
# The search's bound keeps states whose optimistic value is within this margin, relative to the
# largest return or baseline in play, below the known walk's value: rounding never prunes a tie.
BOUND_MARGIN = 1e-9


def next_cells(size: int) -> NDArray[np.int64]:
    """(size², 5): the row-major cell each action reaches from each cell (a move into the border stays)."""
    rows, cols = np.divmod(np.arange(size * size), size)
    target_rows = np.clip(rows[:, None] + MOVES[None, :, 0], 0, size - 1)
    target_cols = np.clip(cols[:, None] + MOVES[None, :, 1], 0, size - 1)
    result: NDArray[np.int64] = (target_rows * size + target_cols).astype(np.int64)
    return result


def decode_task(world: LavalandWorld, task: NDArray[np.float32]) -> tuple[NDArray[np.int64], int]:
    """Terrain codes (size²,) row-major and the start's cell index of a map (D,)."""
    cells = world.size * world.size
    codes = np.rint(task[:cells]).astype(np.int64)
    start_row, start_col = np.rint(task[cells:]).astype(np.int64)
    return codes, int(start_row * world.size + start_col)


def cell_feature_table(world: LavalandWorld, codes: NDArray[np.int64]) -> NDArray[np.int64]:
    """Per-step features (size², F) of entering each cell, as integers (−1, 0, +1)."""
    table = cell_features(jnp.asarray(codes.reshape(world.size, world.size), jnp.int32), world.features)
    return np.rint(np.asarray(table)).astype(np.int64).reshape(world.size * world.size, -1)


def future_returns(cell_returns: NDArray[np.float64], moves: NDArray[np.int64], horizon: int) -> NDArray[np.float64]:
    """best[k, s, c]: the best return under sample s of k more steps from cell c (H + 1, S, cells), by
    backward dynamic programming on cell returns (cells, S); b_s = best[H, s, start]."""
    rewards = cell_returns.T  # (S, cells)
    best = [np.zeros_like(rewards)]
    for _ in range(horizon):
        best.append(np.max(rewards[:, moves] + best[-1][:, moves], axis=-1))
    return np.stack(best)


def sample_optimal_sums(
    cell_returns: NDArray[np.float64],
    best: NDArray[np.float64],
    cell_phi: NDArray[np.int64],
    moves: NDArray[np.int64],
    start: int,
) -> NDArray[np.int64]:
    """Feature sums (S, F) of each sample's optimal walk (ties to the first action), from `future_returns`."""
    horizon, num_samples = best.shape[0] - 1, best.shape[1]
    rewards = cell_returns.T
    rows = np.arange(num_samples)
    cell = np.full(num_samples, start)
    sums = np.zeros((num_samples, cell_phi.shape[1]), dtype=np.int64)
    for remaining in range(horizon, 0, -1):
        options = moves[cell]  # (S, 5)
        value = rewards[rows[:, None], options] + best[remaining - 1][rows[:, None], options]
        cell = options[rows, np.argmax(value, axis=1)]
        sums += cell_phi[cell]
    return sums


def walk_cells(moves: NDArray[np.int64], start: int, actions: NDArray[np.int64]) -> NDArray[np.int64]:
    """Cells (H,) entered by `actions` (H,) from cell `start`."""
    cells = []
    cell = start
    for action in actions:
        cell = int(moves[cell, action])
        cells.append(cell)
    return np.array(cells, dtype=np.int64)


def plan_stepwise(
    objective: DeployObjective,
    cell_returns: NDArray[np.float64],
    baselines: NDArray[np.float64],
    moves: NDArray[np.int64],
    start: int,
    horizon: int,
) -> NDArray[np.int64]:
    """The step-wise objective's optimal actions (H,): backward DP on the per-cell step value, ties to
    the first action."""
    step_value = stepwise_cell_values(objective, cell_returns, baselines, horizon)  # (cells,)
    value = np.zeros_like(step_value)
    policies = []
    for _ in range(horizon):
        options = step_value[moves] + value[moves]  # (cells, 5)
        policies.append(np.argmax(options, axis=1))
        value = np.max(options, axis=1)
    actions, cell = [], start
    for policy in reversed(policies):  # policies[-1] acts at step 0
        action = int(policy[cell])
        actions.append(action)
        cell = int(moves[cell, action])
    return np.array(actions, dtype=np.int64)


def undominated(groups: NDArray[np.int64], returns: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Mask (n,) of rows whose return vector (S,) no other row of the same group dominates.

    Row j is dropped if some row i of its group has returns[i] >= returns[j] everywhere and is either
    better somewhere or equal and earlier: one row per class of equal vectors survives, the first.
    """
    keep = np.ones(len(groups), dtype=bool)
    order = np.argsort(groups, kind="stable")
    splits = np.flatnonzero(np.diff(groups[order])) + 1
    for members in np.split(order, splits):
        count = len(members)
        if count < 2:
            continue
        members = np.sort(members)
        block_returns = returns[members]
        rank = np.arange(count)
        block = max(1, DOMINANCE_BLOCK // (count * returns.shape[1]))
        dominated = np.zeros(count, dtype=bool)
        for low in range(0, count, block):
            high = min(low + block, count)
            above = np.all(block_returns[low:high, None, :] >= block_returns[None, :, :], axis=-1)  # (b, n): i >= j
            below = np.all(block_returns[low:high, None, :] <= block_returns[None, :, :], axis=-1)  # i <= j
            earlier = rank[low:high, None] < rank[None, :]
            beats = above & (~below | earlier)
            beats[np.arange(high - low), np.arange(low, high)] = False
            dominated |= beats.any(axis=0)
        keep[members] = ~dominated
    return keep


def state_keys(cells: NDArray[np.int64], sums: NDArray[np.int64], horizon: int) -> NDArray[np.int64] | None:
    """One int64 per (cell, Φ) (Φ entries in [−H, H]), or None where they do not fit in 62 bits."""
    base = 2 * horizon + 1
    if (sums.shape[1] + 1) * np.log2(base) + np.log2(max(2, int(cells.max()) + 1)) > 62:
        return None
    keys = cells.copy()
    for f in range(sums.shape[1]):
        keys = keys * base + (sums[:, f] + horizon)
    return keys


def search_trajectory_wise(
    objective: DeployObjective,
    samples: NDArray[np.float32],
    baselines: NDArray[np.float64],
    cell_phi: NDArray[np.int64],
    cell_returns: NDArray[np.float64],
    best: NDArray[np.float64],
    moves: NDArray[np.int64],
    start: int,
    bound: bool = True,
) -> tuple[NDArray[np.int64], int]:
    """The exact forward search (see the module docstring): the best walk's actions (H,) and how many
    (cell, Φ) states the last layer kept. `best`: `future_returns`; `bound=False` drops the
    branch-and-bound pruning (dominance alone: slower, the same optimum; for tests)."""
    horizon = best.shape[0] - 1
    cells = np.array([start], dtype=np.int64)
    phi = np.zeros((1, cell_phi.shape[1]), dtype=np.int64)
    pointers: list[tuple[NDArray[np.int64], NDArray[np.int64]]] = []
    num_actions = moves.shape[1]
    # Branch and bound: a state whose optimistic value (each sample's own best continuation) falls
    # below a walk already known (the best of the sample-optimal walks) cannot lead to the optimum.
    known = sample_optimal_sums(cell_returns, best, cell_phi, moves, start)
    floor = float(np.max(trajectory_values(objective, sample_returns(known, samples), baselines)))
    # The margin is relative to the largest return in play, not to the floor alone: with weights e^±15
    # a near-zero floor sits beside returns of 1e7 whose rounding (1e-8) would prune every state.
    scale = max(1.0, abs(floor), float(np.max(np.abs(best))), float(np.max(np.abs(baselines), initial=0.0)))
    floor = floor - BOUND_MARGIN * scale if bound else -np.inf
    for step in range(horizon):
        count = len(cells)
        parent = np.repeat(np.arange(count), num_actions)
        action = np.tile(np.arange(num_actions), count)
        reached = moves[cells].reshape(-1)  # prefix-major, then action order
        sums = phi[parent] + cell_phi[reached]
        keys = state_keys(reached, sums, horizon)
        if keys is None:
            _, first = np.unique(np.concatenate([reached[:, None], sums], axis=1), axis=0, return_index=True)
        else:
            _, first = np.unique(keys, return_index=True)
        first = np.sort(first)
        returns = sample_returns(sums[first], samples)
        optimistic = returns + best[horizon - step - 1][:, reached[first]].T
        hopeful = trajectory_values(objective, optimistic, baselines) >= floor
        first, returns = first[hopeful], returns[hopeful]
        kept = first[undominated(reached[first], returns)]
        cells, phi = reached[kept], sums[kept]
        pointers.append((parent[kept], action[kept]))
    values = trajectory_values(objective, sample_returns(phi, samples), baselines)
    index = int(np.argmax(values))
    actions = []
    for parent_of, action_of in reversed(pointers):
        actions.append(int(action_of[index]))
        index = int(parent_of[index])
    return np.array(actions[::-1], dtype=np.int64), len(cells)


def plan_objective(
    world: LavalandWorld, objective: DeployObjective, weights_samples: NDArray[np.float32], task: NDArray[np.float32]
) -> DeployPlan:
    """The exact deployment plan of map `task` (D,) under `objective` over samples (S, F) (`map` is
    resolved by `ard_pp.deploy.plan_deployment` before it gets here)."""
    samples = np.asarray(weights_samples, dtype=np.float32)
    if not returns_are_exact(samples, world.horizon):
        log.warning("weights span too many binary orders for exact float64 returns: near-ties may be rounded")
    codes, start = decode_task(world, np.asarray(task, dtype=np.float32))
    cell_phi = cell_feature_table(world, codes)
    moves = next_cells(world.size)
    cell_returns = sample_returns(cell_phi, samples)  # (cells, S)
    best = future_returns(cell_returns, moves, world.horizon)
    fixed = fixed_baselines(objective, samples)
    baselines = best[world.horizon][:, start] if fixed is None else fixed
    if objective.stepwise:
        actions = plan_stepwise(objective, cell_returns, baselines, moves, start, world.horizon)
    else:
        actions, kept = search_trajectory_wise(
            objective, samples, baselines, cell_phi, cell_returns, best, moves, start
        )
        log.debug("exact %s search kept %d (cell, features) states at the horizon", objective.kind, kept)
    visited = walk_cells(moves, start, actions)
    features = np.sum(cell_phi[visited], axis=0)
    returns = sample_returns(features[None], samples)
    if objective.stepwise:
        value = float(stepwise_values(objective, cell_returns[visited][None], baselines)[0])
    else:
        value = float(trajectory_values(objective, returns, baselines)[0])
    size = world.size
    states = np.array([divmod(start, size)] + [divmod(int(c), size) for c in visited], dtype=np.float32)
    lava_steps = int(np.sum(codes[visited] == LAVA))
    missed_target = int(not np.any(codes[visited] == TARGET))
    return DeployPlan(
        controls=actions[:, None].astype(np.float32),
        states=states,
        features=features.astype(np.float32),
        violations=dict(zip(world.violation_names, (lava_steps, missed_target))),
        value=value,
        returns=returns[0],
        baselines=baselines,
        solver="exact",
    )

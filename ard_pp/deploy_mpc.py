"""Deployment objectives on worlds planned by the MPC (`ard_pp.mpc`): gradient ascent over the S samples at once.

Reference: docs/deploy.md. The start is the best of the sample-optimal plans (`start_plan`: for
trajectory-wise objectives `ard_pp.deploy.best_of_samples`; for step-wise ones the same candidates
scored step by step), which also fixes the `optimum` baselines b (the others:
`ard_pp.deploy.fixed_baselines`). From its controls, one open-loop solve of the world's horizon
ascends the objective of r(u) = W·Φ(ξ(u)) − b (S,) (step-wise: of the per-step rewards
W·φ(x_t) − b/H (H, S)) with the settings of an `Ascent` (`DEFAULT_ASCENT`: Adam from lr 0.01,
cosine-decayed over 500 steps; the planner's own lr 0.1 throws a good start out of its basin more
often than not, see docs/deploy.md), and returns the best iterate it visited. The objectives are
written in JAX (the min has a subgradient, CVaR sorts). The result is rescored as the start was
(float64 from the world's float32 features) and kept only where it scores higher,
so it is never worse than the start.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import optax
from numpy.typing import ArrayLike, NDArray

from ard_pp.deploy import (
    DeployObjective,
    DeployPlan,
    best_candidate,
    best_of_samples,
    check_samples,
    fixed_baselines,
    sample_returns,
    stepwise_values,
    trajectory_values,
)
from ard_pp.env.base import DynamicsWorld, rollout, violation_counts
from ard_pp.errors import InvalidInputError
from ard_pp.mpc import PlannerConfig

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Ascent:
    """Settings of the ascent from the start plan (hashable: a jit static argument).

    Attributes:
      optimizer: the optax transform (it minimises the negative objective). Reuse one object: a
        fresh optimizer instance compiles anew.
      num_steps: optimiser steps.
    """

    optimizer: optax.GradientTransformation
    num_steps: int = 500

    def __post_init__(self) -> None:
        if self.num_steps < 1:
            raise ValueError(f"num_steps must be >= 1, got {self.num_steps}")


# Measured on the highway's deploy environments (docs/deploy.md): from the best sample-optimal plan,
# Adam at lr 0.01 improved every one of 30 environments tried, at the planner's lr 0.1 about half.
DEFAULT_ASCENT = Ascent(optax.adam(optax.cosine_decay_schedule(0.01, 500), b1=0.9, b2=0.99), num_steps=500)


def objective_value(objective: DeployObjective, regret_relative: jax.Array) -> jax.Array:
    """The objective () in JAX (the same definitions as `ard_pp.deploy`).

    Trajectory-wise: r (S,) = W·Φ − b. Step-wise: r (H, S) = W·φ(x_t) − b/H per step.
    """
    if objective.kind == "mean":
        return jnp.mean(regret_relative)
    if objective.kind == "worst_case":
        return jnp.min(regret_relative)
    if objective.kind == "soft_worst_case":
        tau = objective.temperature
        return -tau * jax.nn.logsumexp(-regret_relative / tau)
    if objective.kind == "broil":
        num = regret_relative.shape[0]
        mass = objective.cvar_alpha * num
        # CVaR weights of the ascending values: 1 for the k lowest, the fraction for the next, then 0.
        shares = jnp.clip(mass - jnp.arange(num), 0.0, 1.0) / mass
        tail = jnp.sum(shares * jnp.sort(regret_relative))
        return objective.broil_lambda * jnp.mean(regret_relative) + (1.0 - objective.broil_lambda) * tail
    if objective.kind == "worst_case_stepwise":
        return jnp.sum(jnp.min(regret_relative, axis=-1))
    if objective.kind == "soft_worst_case_stepwise":
        tau = objective.temperature
        return jnp.sum(-tau * jax.nn.logsumexp(-regret_relative / tau, axis=-1))
    raise InvalidInputError(f"{objective.kind!r} is not an objective the MPC ascends", "kind")


def _step_features(world: DynamicsWorld, task: jax.Array, states: jax.Array, controls: jax.Array) -> jax.Array:
    """φ(s_t, u_t) (H, F) of the steps of a trajectory (from time 0); their sum is Φ."""
    times = jnp.arange(controls.shape[0], dtype=states.dtype)
    per_step: jax.Array = jax.vmap(world.step_features, in_axes=(0, 0, None, 0))(states[:-1], controls, task, times)
    return per_step


def _regret_relative(
    world: DynamicsWorld, objective: DeployObjective, samples: jax.Array, baselines: jax.Array, task: jax.Array,
    controls: jax.Array,
) -> jax.Array:  # fmt: skip
    per_step = _step_features(world, task, rollout(world, world.initial_state(task), controls), controls)
    if objective.stepwise:
        return per_step @ samples.T - baselines / controls.shape[0]  # (H, S)
    return samples @ jnp.sum(per_step, axis=0) - baselines  # (S,)


@partial(jax.jit, static_argnums=(0, 1, 2))
def _ascend(
    world: DynamicsWorld,
    ascent: Ascent,
    objective: DeployObjective,
    samples: jax.Array,
    baselines: jax.Array,
    task: jax.Array,
    controls: jax.Array,
) -> jax.Array:
    def negative(candidate: jax.Array) -> jax.Array:
        return -objective_value(objective, _regret_relative(world, objective, samples, baselines, task, candidate))

    loss_and_gradient = jax.value_and_grad(negative)
    optimizer = ascent.optimizer
    Carry = tuple[jax.Array, optax.OptState, jax.Array, jax.Array]

    def step(carry: Carry, _: None) -> tuple[Carry, None]:
        current, opt_state, best, best_loss = carry
        loss, grads = loss_and_gradient(current)
        # The best iterate so far, not the last: Adam can step off a kink of the min and end lower.
        better = loss < best_loss
        best, best_loss = jnp.where(better, current, best), jnp.where(better, loss, best_loss)
        updates, opt_state = optimizer.update(grads, opt_state, current)
        return (optax.apply_updates(current, updates), opt_state, best, best_loss), None

    initial = (controls, optimizer.init(controls), controls, jnp.asarray(jnp.inf, controls.dtype))
    (last, _, best, best_loss), _ = jax.lax.scan(step, initial, None, length=ascent.num_steps)
    result: jax.Array = jnp.where(negative(last) < best_loss, last, best)
    return result


def _measured(world: DynamicsWorld, task: jax.Array, controls: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """States (H + 1, state_dim), per-step features (H, F), violation counts (V,) of executed controls."""
    states = rollout(world, world.initial_state(task), controls)
    return states, _step_features(world, task, states, controls), violation_counts(world, task, states, controls)


_measure = jax.jit(_measured, static_argnums=0)
# Controls (N, H, control_dim) -> the same, batched.
_measure_many = jax.jit(jax.vmap(_measured, in_axes=(None, None, 0)), static_argnums=0)


def _value(
    objective: DeployObjective, step_features: NDArray[np.float32], samples: NDArray[np.float32], baselines: ArrayLike
) -> NDArray[np.float64]:
    """Step-wise values (N,) of per-step features (N, H, F), summed in float64 as `ard_pp.deploy` does."""
    count, horizon, num_features = step_features.shape
    step_returns = sample_returns(step_features.reshape(count * horizon, num_features), samples)
    return stepwise_values(objective, step_returns.reshape(count, horizon, -1), baselines)


def start_plan(
    world: DynamicsWorld,
    planner: PlannerConfig,
    objective: DeployObjective,
    weights_samples: ArrayLike,
    task: ArrayLike,
) -> DeployPlan:
    """The best under `objective` of the S sample-optimal plans and w̄'s plan (solver "best_of_samples").

    Trajectory-wise objectives: `ard_pp.deploy.best_of_samples`. Step-wise ones score the same S + 1
    candidates by their per-step features (the baselines b_s are again the best return under sample
    s among them); ties go to the first candidate.

    Raises:
      InvalidInputError: `map` (field `kind`; `plan_deployment` resolves it), bad samples.
    """
    samples = check_samples(world, weights_samples)
    task_row = np.asarray(task, dtype=np.float32).reshape(-1)
    if not objective.stepwise:
        return best_of_samples(world, objective, samples, task_row, planner)
    from ard_pp.plan import plan_trajectories

    candidates = np.concatenate([samples, samples.mean(axis=0, keepdims=True)])
    plans = plan_trajectories(candidates, np.repeat(task_row[None], len(candidates), axis=0), planner, world)
    returns = sample_returns(plans.features, samples)  # (S + 1, S)
    fixed = fixed_baselines(objective, samples)
    baselines = np.max(returns, axis=0) if fixed is None else fixed
    _, per_step, _ = _measure_many(world, jnp.asarray(task_row), jnp.asarray(plans.controls, jnp.float32))
    values = _value(objective, np.asarray(per_step), samples, baselines)
    return best_candidate(plans, values, returns, baselines)


def plan_objective_by_gradient(
    world: DynamicsWorld,
    planner: PlannerConfig,
    objective: DeployObjective,
    weights_samples: ArrayLike,
    task: ArrayLike,
    ascent: Ascent = DEFAULT_ASCENT,
) -> DeployPlan:
    """The deployment plan of `task` (D,) under `objective` over samples (S, F): the best of the
    sample-optimal plans (`start_plan`, planned with `planner`), then gradient ascent on the
    objective from its controls (see the module).

    Returns:
      a `DeployPlan` with solver "gradient" (the ascent scored higher than the start) or
      "best_of_samples" (the start, unchanged).

    Raises:
      InvalidInputError: `map` (field `kind`; `plan_deployment` resolves it), bad samples.
    """
    if objective.kind == "map":
        raise InvalidInputError("map is not ascended by gradient (plan_deployment resolves it)", "kind")
    samples = check_samples(world, weights_samples)
    task_row = np.asarray(task, dtype=np.float32).reshape(-1)
    start = start_plan(world, planner, objective, samples, task_row)
    controls = _ascend(
        world,
        ascent,
        # The baseline enters as the array b; the static objective drops φ̄₀ so one compile serves all.
        dataclasses.replace(objective, baseline="none", baseline_features=None),
        jnp.asarray(samples),
        jnp.asarray(start.baselines, jnp.float32),
        jnp.asarray(task_row),
        jnp.asarray(start.controls, jnp.float32),
    )
    states, per_step, violations = (np.asarray(x) for x in _measure(world, jnp.asarray(task_row), controls))
    features = per_step.sum(axis=0, dtype=np.float32)
    returns = sample_returns(features[None], samples)
    if objective.stepwise:
        value = float(_value(objective, per_step[None], samples, start.baselines)[0])
    else:
        value = float(trajectory_values(objective, returns, start.baselines)[0])
    log.debug("gradient %s: %.6g from best-of-samples %.6g", objective.kind, value, start.value)
    if not value > start.value:
        return start
    return DeployPlan(
        controls=np.asarray(controls),
        states=states,
        features=features,
        violations=dict(zip(world.violation_names, (int(v) for v in violations))),
        value=value,
        returns=returns[0],
        baselines=start.baselines,
        solver="gradient",
    )

"""Deployment objectives on worlds planned by the MPC (`ard_pp.mpc`): gradient ascent over the S samples at once.

Reference: docs/deploy.md. The start is the generic best-of-samples plan (`ard_pp.deploy.best_of_samples`,
which also fixes the baselines b); from its controls, one open-loop solve of the world's horizon
ascends the objective of r(u) = W·Φ(ξ(u)) − b (S,) with the planner's optax optimiser for its
`num_steps`. The objectives are written in JAX (the worst case's min has a subgradient, CVaR sorts).
The result is rescored exactly as the start was (float64 from the world's float32 feature sums) and
kept only where it scores higher, so it is never worse than the best of the sample-optimal plans.
Step-wise objectives are not offered here.
"""

from __future__ import annotations

import logging
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import optax
from numpy.typing import ArrayLike

from ard_pp.deploy import DeployObjective, DeployPlan, best_of_samples, check_samples, sample_returns, trajectory_values
from ard_pp.env.base import DynamicsWorld, rollout, summed_features, violation_counts
from ard_pp.errors import InvalidInputError
from ard_pp.mpc import PlannerConfig

log = logging.getLogger(__name__)


def objective_value(objective: DeployObjective, regret_relative: jax.Array) -> jax.Array:
    """The trajectory-wise objective () of r (S,) in JAX (the same definitions as `trajectory_values`)."""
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
    raise InvalidInputError(f"{objective.kind!r} is not a trajectory-wise objective the MPC ascends", "kind")


@partial(jax.jit, static_argnums=(0, 1, 2))
def _ascend(
    world: DynamicsWorld,
    config: PlannerConfig,
    objective: DeployObjective,
    samples: jax.Array,
    baselines: jax.Array,
    task: jax.Array,
    controls: jax.Array,
) -> jax.Array:
    state = world.initial_state(task)

    def negative(candidate: jax.Array) -> jax.Array:
        features = summed_features(world, task, rollout(world, state, candidate), candidate)
        return -objective_value(objective, samples @ features - baselines)

    gradient = jax.grad(negative)
    optimizer = config.optimizer

    def step(carry: tuple[jax.Array, optax.OptState], _: None) -> tuple[tuple[jax.Array, optax.OptState], None]:
        current, opt_state = carry
        updates, opt_state = optimizer.update(gradient(current), opt_state, current)
        return (optax.apply_updates(current, updates), opt_state), None

    (result, _), _ = jax.lax.scan(step, (controls, optimizer.init(controls)), None, length=config.num_steps)
    return result


@partial(jax.jit, static_argnums=0)
def _measure(world: DynamicsWorld, task: jax.Array, controls: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    states = rollout(world, world.initial_state(task), controls)
    return states, summed_features(world, task, states, controls), violation_counts(world, task, states, controls)


def plan_objective_by_gradient(
    world: DynamicsWorld,
    planner: PlannerConfig,
    objective: DeployObjective,
    weights_samples: ArrayLike,
    task: ArrayLike,
) -> DeployPlan:
    """The deployment plan of `task` (D,) under a trajectory-wise `objective` over samples (S, F):
    best-of-samples, then gradient ascent on the objective from its controls (see the module).

    Returns:
      a `DeployPlan` with solver "gradient" (the ascent improved the start) or "best_of_samples".

    Raises:
      InvalidInputError: a step-wise objective or `map` (field `kind`), bad samples.
    """
    if objective.stepwise or objective.kind == "map":
        raise InvalidInputError(
            f"{objective.kind!r} is not ascended by gradient (plan_deployment resolves map)", "kind"
        )
    samples = check_samples(world, weights_samples)
    task_row = np.asarray(task, dtype=np.float32).reshape(-1)
    start = best_of_samples(world, objective, samples, task_row, planner)
    controls = _ascend(
        world,
        planner,
        objective,
        jnp.asarray(samples),
        jnp.asarray(start.baselines, jnp.float32),
        jnp.asarray(task_row),
        jnp.asarray(start.controls, jnp.float32),
    )
    states, features, violations = (np.asarray(x) for x in _measure(world, jnp.asarray(task_row), controls))
    returns = sample_returns(features[None], samples)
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

"""Evaluating reward weights on held-out environments (docs/model.md, "Evaluation").

Relative regret of weights w on environment M:
    (R_{w*}(ξ*) − R_{w*}(ξ_w)) / (R_{w*}(ξ*) − R_min),
where ξ* is the plan of the true weights w* and R_min the world's regret floor (`World.reward_min`,
the highway's worst one-step reward under w*). Works on any world with true weights. The w* plans
on the deploy sample are computed once (`build_deploy_reference`) and reused. Every function
that plans takes `executor=` (`ard_pp.executors`; a fresh `LocalExecutor()` when omitted).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

import jax
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ard_pp.env.base import World, true_weight_vector
from ard_pp.executors import Executor
from ard_pp.plan import plan_product, plan_trajectories

DEPLOY_SAMPLE_SEED = 6  # the fixed key of the deploy sample of 500 environments: the same for every run


def true_weights_for(world: World, true_weights: Mapping[str, float] | None = None) -> NDArray[np.float32]:
    """w* in the world's feature order (F,), zero on features the true reward does not use.

    Raises:
      ValueError: the world has no true weights and none were given.
    """
    return true_weight_vector(world, true_weights)


class DeployReference(NamedTuple):
    """The w* plans on a fixed deploy sample.

    Attributes:
      tasks: (M, task_dim).
      true_rewards: R_{w*}(ξ*) per environment (M,).
      true_violations: name -> counts of ξ* (M,).
      reward_min: R_min of the regret's denominator.
    """

    tasks: NDArray[Any]
    true_rewards: NDArray[Any]
    true_violations: dict[str, NDArray[Any]]
    reward_min: float


class Evaluation(NamedTuple):
    """Regret and violations of S weight vectors on M tasks.

    Attributes:
      regret: relative regret (S, M).
      mean_regret: over environments and weights.
      violations: name -> mean count per trajectory.
      true_rewards: R_{w*} of the weights' plans (S, M).
    """

    regret: NDArray[Any]
    mean_regret: float
    violations: dict[str, float]
    true_rewards: NDArray[Any]


def deploy_sample(world: World, num_tasks: int = 500, seed: int = DEPLOY_SAMPLE_SEED) -> NDArray[np.float32]:
    """`num_tasks` deploy environments drawn without replacement with a fixed key."""
    deploy = world.deploy_tasks()
    if not 1 <= num_tasks <= len(deploy):
        raise ValueError(f"num_tasks must be in [1, {len(deploy)}], got {num_tasks}")
    index = np.asarray(jax.random.choice(jax.random.key(seed), len(deploy), (num_tasks,), replace=False))
    sample: NDArray[np.float32] = deploy[np.sort(index)]
    return sample


def build_deploy_reference(
    world: World,
    planner: Any,
    num_tasks: int = 500,
    seed: int = DEPLOY_SAMPLE_SEED,
    tasks: ArrayLike | None = None,
    progress: Callable[[int, int], None] | None = None,
    executor: Executor | None = None,
) -> DeployReference:
    """Plan w* once on the deploy sample (or on `tasks`) with the world's planner settings `planner`
    (None: the world's default)."""
    tasks = deploy_sample(world, num_tasks, seed) if tasks is None else np.asarray(tasks, np.float32)
    true_weights = true_weights_for(world)
    plans = plan_trajectories(np.tile(true_weights, (len(tasks), 1)), tasks, planner, world, progress, executor)
    return DeployReference(tasks, plans.rewards(true_weights), plans.violations, float(world.reward_min))


def evaluate_weights(
    weights: ArrayLike,
    reference: DeployReference,
    world: World,
    planner: Any,
    progress: Callable[[int, int], None] | None = None,
    executor: Executor | None = None,
) -> Evaluation:
    """Plan each of `weights` (S, F) (linear, positive) on every reference environment and score the plans."""
    weights = np.atleast_2d(np.asarray(weights, dtype=np.float32))
    num_weights, num_tasks = len(weights), len(reference.tasks)
    plans = plan_product(weights, reference.tasks, planner, world, progress, executor, task_major=False)  # s * T + t
    true_rewards = plans.rewards(true_weights_for(world)).reshape(num_weights, num_tasks)
    denominator = reference.true_rewards - reference.reward_min
    regret = (reference.true_rewards - true_rewards) / denominator
    violations = {name: float(np.mean(counts)) for name, counts in plans.violations.items()}
    return Evaluation(regret, float(np.mean(regret)), violations, true_rewards)


def edge_case_ratio(
    weights: ArrayLike,
    task: ArrayLike,
    deploy_evaluation: Evaluation,
    world: World,
    planner: Any,
    executor: Executor | None = None,
) -> float:
    """Mean regret of `weights` on `task` over their mean regret on the deploy sample."""
    task = np.asarray(task, np.float32).reshape(1, -1)
    reference = build_deploy_reference(world, planner, tasks=task, executor=executor)
    on_task = evaluate_weights(weights, reference, world, planner, executor=executor)
    return float(on_task.mean_regret / max(deploy_evaluation.mean_regret, 1e-12))

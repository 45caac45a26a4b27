"""The evidence a design session has gathered: proxies, their environments, and the planned
trajectories the observation model needs (docs/model.md, "The designer model").

`Evidence` is an immutable value: every step returns a new one. It owns the K normaliser samples
ŵ_k and a per-environment cache of their planned feature sums, so each environment is planned once
however many observations mention it. Proxies keep their executed controls, so a feature added
mid-design can be scored on the very same trajectories.

Planning the normalisers on new environments (K × M plans: the long part of an update) is logged
to the `ard_pp.evidence` logger at INFO; every planning function takes `executor=` (where the
chunks run, `ard_pp.executors`; a fresh `LocalExecutor()` when omitted).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import jax
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ard_pp.env.base import World, can_rescore
from ard_pp.executors import Executor
from ard_pp.model import ModelConfig, ObservationData, sample_prior
from ard_pp.plan import plan_product, plan_trajectories
from ard_pp.validation import check_tasks

log = logging.getLogger(__name__)


def task_key(task: ArrayLike) -> bytes:
    """A hashable key of one environment (its float32 bytes)."""
    return np.ascontiguousarray(task, dtype=np.float32).tobytes()


@dataclass(frozen=True)
class Observation:
    """One proxy given by the designer.

    Attributes:
      proxy_weights: w̃ (F,), positive, in the world's feature order.
      tasks: the environment set 𝓜 it was tuned on (M, task_dim).
      proxy_features: feature sums of w̃'s plan on each environment (M, F).
      proxy_controls: the executed controls of those plans (M, H, control_dim).
    """

    proxy_weights: NDArray[np.float32]
    tasks: NDArray[np.float32]
    proxy_features: NDArray[Any]
    proxy_controls: NDArray[Any]


def check_proxy(world: World, proxy_weights: ArrayLike) -> NDArray[np.float32]:
    """A proxy as a positive, finite (F,) float32 vector; ValueError otherwise."""
    proxy = np.asarray(proxy_weights, dtype=np.float32)
    if proxy.shape != (len(world.features),):
        raise ValueError(
            f"proxy must have one weight per feature {list(world.features)} (shape ({len(world.features)},)), "
            f"got shape {proxy.shape}"
        )
    if not np.all(np.isfinite(proxy)):
        raise ValueError(f"proxy weights must be finite, got {proxy.tolist()}")
    if np.any(proxy <= 0):
        raise ValueError(f"proxy weights must be positive (the prior is over log weights), got {proxy.tolist()}")
    return proxy


def check_environment_set(world: World, tasks: ArrayLike | None) -> NDArray[np.float32]:
    """An environment set as a finite (M >= 1, task_dim) float32 array of valid environments of
    `world`; ValueError otherwise."""
    if tasks is None or np.size(tasks) == 0:
        raise ValueError("the environment set is empty: a proxy must come with at least one environment")
    return check_tasks(world, tasks, "environments")


@dataclass(frozen=True)
class Evidence:
    """Normalisers, their per-environment plans, and the observations so far.

    Attributes:
      world: the world (its active features define F).
      model: the observation model's settings.
      planner: the world's planner settings, used for every trajectory.
      normaliser_log_weights: θ of the K normaliser samples (K, F).
      normaliser_features: environment key -> feature sums (K, F) of the normalisers' plans there.
      observations: in the order given.
    """

    world: World
    model: ModelConfig
    planner: Any
    normaliser_log_weights: NDArray[np.float32]
    normaliser_features: Mapping[bytes, NDArray[Any]] = field(default_factory=dict)
    observations: tuple[Observation, ...] = ()

    @property
    def num_features(self) -> int:
        return len(self.world.features)

    @property
    def num_observations(self) -> int:
        return len(self.observations)

    def environments(self) -> NDArray[np.float32]:
        """Every distinct environment seen so far, in order of first appearance (E, task_dim)."""
        seen: dict[bytes, NDArray[np.float32]] = {}
        for observation in self.observations:
            for task in observation.tasks:
                seen.setdefault(task_key(task), task)
        return np.array(list(seen.values()), dtype=np.float32).reshape(-1, self.world.task_dim)

    def normaliser_features_on(self, tasks: NDArray[np.float32]) -> NDArray[Any]:
        """Mean over `tasks` (M, task_dim) of the normalisers' feature sums: φ̄(ŵ_k) (K, F)."""
        missing = [i for i, task in enumerate(tasks) if task_key(task) not in self.normaliser_features]
        if missing:
            raise KeyError(f"environments {missing} have not been planned for the normalisers")
        mean: NDArray[Any] = np.mean([self.normaliser_features[task_key(task)] for task in tasks], axis=0)
        return mean

    def data(self) -> ObservationData:
        """The observations reduced for the likelihood (unpadded)."""
        if not self.observations:
            raise ValueError("no observations yet")
        proxy = np.stack([o.proxy_features.mean(axis=0) for o in self.observations])
        normalisers = np.stack([self.normaliser_features_on(o.tasks).T for o in self.observations])  # (N, F, K)
        # jax.device_put, not jnp.asarray: the latter compiles a copy for every new number of observations.
        return ObservationData(
            proxy_features=jax.device_put(proxy),
            normaliser_features=jax.device_put(normalisers),
            mask=jax.device_put(np.ones(len(self.observations), np.float32)),
        )


def environment_set(evidence: Evidence, new_tasks: ArrayLike) -> NDArray[np.float32]:
    """The environments a new proxy counts as evidence about (docs/model.md, independent and joint mode).

    Independent mode: only the new environments. Joint mode: every environment seen so far, then
    the new ones (duplicates dropped).
    """
    new_tasks = check_environment_set(evidence.world, new_tasks)
    if evidence.model.mode == "independent" or not evidence.observations:
        return new_tasks
    seen = {task_key(t) for t in evidence.environments()}
    fresh = [t for t in new_tasks if task_key(t) not in seen]
    return np.concatenate([evidence.environments(), np.array(fresh, np.float32).reshape(-1, evidence.world.task_dim)])


def new_evidence(rng_key: jax.Array, world: World, model: ModelConfig, planner: Any) -> Evidence:
    """Evidence with freshly drawn normalisers and no observations."""
    log_weights = np.asarray(sample_prior(rng_key, model.num_normalisers, len(world.features), model))
    return Evidence(world=world, model=model, planner=planner, normaliser_log_weights=log_weights)


def plan_normalisers(
    evidence: Evidence,
    tasks: NDArray[np.float32],
    progress: Callable[[int, int], None] | None = None,
    executor: Executor | None = None,
) -> Evidence:
    """Evidence whose cache also holds the normalisers' plans on `tasks` (only missing ones are planned).

    `progress(done, total)` is called as the K × M plans finish; `executor` runs them.
    """
    new: dict[bytes, NDArray[np.float32]] = {}
    for task in tasks:
        key = task_key(task)
        if key not in evidence.normaliser_features and key not in new:
            new[key] = task
    if not new:
        return evidence
    num_normalisers = len(evidence.normaliser_log_weights)
    pending = np.array(list(new.values()), dtype=np.float32)
    weights = np.exp(evidence.normaliser_log_weights)
    started = time.perf_counter()
    log.info(
        "planning the %d normalisers on %d new environment(s) of %s: %d plans",
        num_normalisers,
        len(pending),
        evidence.world.name,
        num_normalisers * len(pending),
    )
    result = plan_product(
        weights, pending, evidence.planner, evidence.world, progress=progress, executor=executor
    )  # task-major
    log.info("normalisers planned on %d environment(s) in %.1f s", len(pending), time.perf_counter() - started)
    features = result.features.reshape(len(pending), num_normalisers, -1)
    cache = dict(evidence.normaliser_features)
    for key, block in zip(new, features):
        cache[key] = block
    return replace(evidence, normaliser_features=cache)


def observe(
    evidence: Evidence,
    proxy_weights: ArrayLike,
    tasks: ArrayLike,
    progress: Callable[[int, int], None] | None = None,
    executor: Executor | None = None,
) -> Evidence:
    """Evidence with one more observation: the proxy is planned on its environments, and the
    normalisers on any environment not yet seen (`progress` and `executor`: as `plan_normalisers`).

    Raises:
      ValueError: on a malformed proxy or environment set. `evidence` itself is never changed.
    """
    proxy = check_proxy(evidence.world, proxy_weights)
    tasks = check_environment_set(evidence.world, tasks)
    plans = plan_trajectories(
        np.tile(proxy, (len(tasks), 1)), tasks, evidence.planner, evidence.world, executor=executor
    )
    evidence = plan_normalisers(evidence, tasks, progress=progress, executor=executor)
    observation = Observation(proxy, tasks, plans.features, plans.controls)
    return replace(evidence, observations=evidence.observations + (observation,))


def add_feature(
    rng_key: jax.Array,
    evidence: Evidence,
    name: str,
    progress: Callable[[int, int], None] | None = None,
    executor: Executor | None = None,
) -> Evidence:
    """Feature augmentation (docs/model.md, "Feature augmentation"): the world gains feature `name`.

    Old observations are re-scored with the new feature computed on their own trajectories (the old
    proxy's weight on it is 0); the normalisers are redrawn in F + 1 dimensions and re-planned on
    every environment seen so far.

    Raises:
      ValueError: the world cannot score given trajectories (`World.rescore`), or `name` is unknown.
    """
    world = evidence.world.with_feature(name)
    observations: list[Observation] = []
    if evidence.observations:
        if not can_rescore(world):
            raise ValueError(f"world {world.name!r} cannot re-score past trajectories, so features cannot be added")
        for o in evidence.observations:
            features = world.rescore(o.tasks, o.proxy_controls)
            weights = np.concatenate([o.proxy_weights, np.zeros(1, np.float32)])
            observations.append(Observation(weights, o.tasks, features, o.proxy_controls))
    fresh = new_evidence(rng_key, world, evidence.model, evidence.planner)
    fresh = plan_normalisers(fresh, evidence.environments(), progress=progress, executor=executor)
    return replace(fresh, observations=tuple(observations))


def simulated_proxy(
    rng_key: jax.Array, evidence: Evidence, tasks: ArrayLike, true_weights: ArrayLike, beta: float = 0.1
) -> NDArray[np.float32]:
    """The simulated designer (docs/model.md): a proxy drawn from the normalisers with probability
    softmax(β · mean_{M∈𝓜} R_{w*}(ξ_{ŵ_k, M})).

    `tasks` must already be planned for the normalisers (`plan_normalisers`). Returns w̃ (F,).
    """
    features = evidence.normaliser_features_on(np.asarray(tasks, dtype=np.float32))  # (K, F)
    logits = beta * features @ np.asarray(true_weights, dtype=np.float32)
    index = int(jax.random.categorical(rng_key, jax.numpy.asarray(logits)))
    proxy: NDArray[np.float32] = np.exp(evidence.normaliser_log_weights[index]).astype(np.float32)
    return proxy

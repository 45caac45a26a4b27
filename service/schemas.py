"""Validated request models (pydantic). Every check here becomes INVALID_ARGUMENT with its message."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from ard_pp.env import DEFAULT_WORLD, World, make_world
from ard_pp_service.remote_world import endpoint_of

if TYPE_CHECKING:
    from ard_pp_service.worlds import WorldCatalog

BACKENDS = ("sir", "smc", "mcmc", "rwm")
MODES = ("independent", "joint")
ACQUISITIONS = ("max_info", "random", "difficult", "violations")

# Size limits keep one request from taking the machine (and keep shapes bucketed).
MAX_PARTICLES = 50_000
MAX_NORMALISERS = 20_000
MAX_CANDIDATES = 1024
MAX_PROPOSAL_PARTICLES = 2000
MAX_DEPLOY_TASKS = 500
MAX_POSTERIOR_SAMPLES = 256
MAX_WEIGHT_VECTORS = 64
MAX_NAME_LENGTH = 256


class SessionSpec(BaseModel):
    """A session's configuration with defaults filled in (features: the world's defaults when empty)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    world: str = DEFAULT_WORLD
    features: tuple[str, ...] = ()
    prior_low: float = -15.0
    prior_high: float = 15.0
    backend: str = "sir"
    mode: str = "independent"
    num_particles: int = Field(0, ge=0, le=MAX_PARTICLES)
    num_normalisers: int = Field(3000, ge=1, le=MAX_NORMALISERS)
    num_candidates: int = Field(64, ge=1, le=MAX_CANDIDATES)
    num_proposal_particles: int = Field(500, ge=1, le=MAX_PROPOSAL_PARTICLES)
    beta: float = 0.1
    seed: int = Field(0, ge=0, le=2**64 - 1)
    initial_environments: tuple[tuple[float, ...], ...] = ()
    rejuvenation_steps: int = Field(10, ge=0, le=1000)

    @model_validator(mode="before")
    @classmethod
    def _world_and_features(cls, values: Any) -> Any:  # the raw input, before validation
        """An installed world must exist and know the features (empty: the world's own defaults).

        A remote world ("grpc://HOST:PORT") is checked here for its form only: the session manager
        checks the endpoint against the allow-list before dialling, then the features
        (`check_against_world`).
        """
        if not isinstance(values, dict):
            return values
        values = dict(values)
        name = values.get("world") or DEFAULT_WORLD
        if not isinstance(name, str):
            raise ValueError(f"world must be a name, got {type(name).__name__}")
        if len(name) > MAX_NAME_LENGTH:
            raise ValueError(f"world names have at most {MAX_NAME_LENGTH} characters, got {len(name)}")
        features = tuple(values.get("features") or ())
        if endpoint_of(name) is None:
            world = make_world(name)  # ValueError listing the installed worlds
            check_features(features, world)
            features = features or world.features
        values["world"], values["features"] = name, features
        return values

    @field_validator("backend")
    @classmethod
    def _known_backend(cls, value: str) -> str:
        if value not in BACKENDS:
            raise ValueError(f"unknown backend {value!r}; known: {list(BACKENDS)}")
        return value

    @field_validator("mode")
    @classmethod
    def _known_mode(cls, value: str) -> str:
        if value not in MODES:
            raise ValueError(f"mode must be one of {list(MODES)}, got {value!r}")
        return value

    @field_validator("beta")
    @classmethod
    def _positive_beta(cls, value: float) -> float:
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"beta must be positive and finite, got {value}")
        return value

    @model_validator(mode="after")
    def _valid_initial_environments(self) -> SessionSpec:
        if self.initial_environments and not self.is_remote:
            check_initial_environments(self, self.make_world())
        return self

    @property
    def is_remote(self) -> bool:
        return endpoint_of(self.world) is not None

    def make_world(self, worlds: WorldCatalog | None = None) -> World:
        """The library world of this session (its active features included); remote worlds need
        the server's `WorldCatalog`."""
        if worlds is not None:
            return worlds.resolve(self.world, self.features)
        if self.is_remote:
            raise ValueError(f"world {self.world!r} is remote: resolve it with the server's WorldCatalog")
        return make_world(self.world, self.features)

    @model_validator(mode="after")
    def _prior_box(self) -> SessionSpec:
        if not (math.isfinite(self.prior_low) and math.isfinite(self.prior_high) and self.prior_low < self.prior_high):
            raise ValueError(f"prior bounds must be finite with low < high, got ({self.prior_low}, {self.prior_high})")
        return self


def check_features(features: tuple[str, ...], world: World) -> None:
    """ValueError unless `features` are distinct names the world knows (empty is fine: its defaults)."""
    if not features:
        return
    known = set(world.features) | set(world.extra_features)
    unknown = [f[:100] for f in features if f not in known]
    if unknown:
        raise ValueError(f"unknown feature(s) {unknown[:10]} on world {world.name!r}; known: {sorted(known)}")
    if len(set(features)) != len(features):
        raise ValueError(f"features must be distinct, got {list(features)[:20]}")


def check_initial_environments(spec: SessionSpec, world: World) -> None:
    """ValueError naming the first initial environment that is not one of `world`'s."""
    for i, task in enumerate(spec.initial_environments):
        if len(task) != world.task_dim or not all(math.isfinite(x) for x in task):
            raise ValueError(
                f"initial environment {i} must be {world.task_dim} finite numbers "
                f"({world.name} environment), got {len(task)}"
            )
    world.check_tasks(np.array(spec.initial_environments, np.float32))


def check_against_world(spec: SessionSpec, world: World) -> SessionSpec:
    """A remote session's spec checked against its (now dialled) world, its features filled in."""
    check_features(spec.features, world)
    if spec.initial_environments:
        check_initial_environments(spec, world)
    return spec if spec.features else spec.model_copy(update={"features": tuple(world.features)})


class UpdateSpec(BaseModel):
    """An UpdateBelief request after environment ids are resolved."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    proxy: dict[str, float]
    tasks: tuple[tuple[float, ...], ...]
    add_feature: str = ""

    @field_validator("proxy")
    @classmethod
    def _positive_finite(cls, value: dict[str, float]) -> dict[str, float]:
        if not value:
            raise ValueError("proxy is empty: give a weight for every active feature")
        bad = {k: v for k, v in value.items() if not (math.isfinite(v) and v > 0)}
        if bad:
            raise ValueError(f"proxy weights must be positive and finite, got {bad}")
        return value

    @field_validator("tasks")
    @classmethod
    def _environments(cls, value: tuple[tuple[float, ...], ...]) -> tuple[tuple[float, ...], ...]:
        # Their length and content are the world's to check (World.check_tasks, in the session).
        if not value:
            raise ValueError("the environment set is empty: a proxy must come with at least one environment")
        for i, task in enumerate(value):
            if not all(math.isfinite(x) for x in task):
                raise ValueError(f"environment {i} has non-finite values: {list(task)[:8]}")
        return value


class ProposeSpec(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    acquisition: str = "max_info"
    num_candidates: int = Field(ge=1, le=MAX_CANDIDATES)
    top_k: int = Field(1, ge=1)
    seed: int | None = Field(None, ge=0, le=2**64 - 1)

    @field_validator("acquisition")
    @classmethod
    def _known(cls, value: str) -> str:
        if value not in ACQUISITIONS:
            raise ValueError(f"unknown acquisition {value!r}; known: {list(ACQUISITIONS)}")
        return value

    @model_validator(mode="after")
    def _top_k_fits(self) -> ProposeSpec:
        if self.top_k > self.num_candidates:
            raise ValueError(f"top_k={self.top_k} exceeds num_candidates={self.num_candidates}")
        return self


class EvaluateSpec(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    weights: tuple[tuple[str, dict[str, float]], ...] = ()
    num_posterior_samples: int = Field(0, ge=0, le=MAX_POSTERIOR_SAMPLES)
    num_deploy_tasks: int = Field(100, ge=1, le=MAX_DEPLOY_TASKS)
    tasks: tuple[tuple[float, ...], ...] = ()

    @model_validator(mode="after")
    def _something_to_evaluate(self) -> EvaluateSpec:
        if not self.weights and not self.num_posterior_samples:
            raise ValueError("nothing to evaluate: give weights or num_posterior_samples > 0")
        if len(self.weights) > MAX_WEIGHT_VECTORS:
            raise ValueError(f"at most {MAX_WEIGHT_VECTORS} weight vectors per request, got {len(self.weights)}")
        for label, weights in self.weights:
            bad = {k: v for k, v in weights.items() if not (math.isfinite(v) and v > 0)}
            if bad:
                raise ValueError(f"weights {label!r} must be positive and finite, got {bad}")
        if len(self.tasks) > MAX_DEPLOY_TASKS:
            raise ValueError(f"at most {MAX_DEPLOY_TASKS} environments per evaluation, got {len(self.tasks)}")
        for i, task in enumerate(self.tasks):
            if not all(math.isfinite(x) for x in task):
                raise ValueError(f"environment {i} has non-finite values: {list(task)[:8]}")
        return self

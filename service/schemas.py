"""Validated request models (pydantic). Every check here becomes INVALID_ARGUMENT with its message.

Checks that need more than pydantic's constraints raise `InvalidArgument` naming the offending
field's path relative to the model (`prior_low`, `features[1]`, `proxy["lava"]`); the service
puts the request's own prefix in front (`config.` for a SessionConfig). Messages state the reason
first and echo request values cut short (`errors.echo`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator, model_validator

from ard_pp.deploy import MAX_SAMPLES as MAX_DEPLOY_SAMPLES
from ard_pp.deploy import Baseline, DeployObjective, Kind, Scale
from ard_pp.env import DEFAULT_WORLD, World, installed_worlds, make_world, world_factory
from ard_pp.errors import InvalidInputError
from ard_pp.model import BetaPrior
from ard_pp_service.errors import InvalidArgument, echo, echo_all, join_path, key_path
from ard_pp_service.remote_world import endpoint_of

if TYPE_CHECKING:
    from ard_pp_service.worlds import WorldCatalog

BACKENDS = ("sir", "smc", "mcmc", "rwm")
MODES = ("independent", "joint")
ACQUISITIONS = ("max_info", "random", "difficult", "violations")
# SIR / SMC particles, NUTS / RWM draws per chain when a session leaves num_particles unset.
DEFAULT_NUM_PARTICLES = {"sir": 4000, "smc": 3000, "mcmc": 1000, "rwm": 40_000}

# Size limits keep one request from taking the machine (and keep shapes bucketed).
MAX_PARTICLES = 50_000
MAX_NORMALISERS = 20_000
MAX_CANDIDATES = 1024
MAX_PROPOSAL_PARTICLES = 2000
MAX_DEPLOY_TASKS = 500
MAX_POSTERIOR_SAMPLES = 256
MAX_WEIGHT_VECTORS = 64
# Length limits of the request's strings.
MAX_ID_LENGTH = 128  # session, request and environment ids, page tokens
MAX_NAME_LENGTH = 256  # world names
MAX_FEATURE_NAME_LENGTH = 64  # feature names (config.features, add_feature, weight keys)
MAX_PLANNER_NAME_LENGTH = 64  # planner preset names (config.planner)
MAX_LABEL_LENGTH = 100  # Weights.label
MAX_TITLE_LENGTH = 200  # RenderRequest.title
FLOAT32_MAX = float(np.finfo(np.float32).max)  # environments and weights are float32 in the library

# A feature -> weight mapping with its label, as Evaluate and Render take them.
LabelledWeights = tuple[str, dict[str, float]]


def finite32(value: float) -> bool:
    """Whether `value` stays finite as the float32 the library computes in."""
    return math.isfinite(value) and abs(value) <= FLOAT32_MAX


class BetaPriorSpec(BaseModel):
    """A session's prior on the designer's rationality β (`ard_pp.model.BetaPrior`, its defaults)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    decades: float = 2.0
    num_points: int = 9
    shape: str = "log-uniform"
    log10_sd: float = 1.0
    decades_above: float = 0.0

    @model_validator(mode="after")
    def _valid_prior(self) -> BetaPriorSpec:
        self.library()  # the library's checks, with its field paths (beta_prior.decades, ...)
        return self

    def library(self) -> BetaPrior:
        """The library's `BetaPrior` of this spec."""
        try:
            return BetaPrior(
                decades=self.decades,
                num_points=self.num_points,
                shape=self.shape,
                log10_sd=self.log10_sd,
                decades_above=self.decades_above,
            )
        except InvalidInputError as error:
            raise InvalidArgument(str(error), error.field) from error


class SessionSpec(BaseModel):
    """A session's configuration with defaults filled in (features: the world's defaults when empty;
    num_particles: the backend's default when 0; planner: the name of the world's default planner
    when empty, which is also how a session stored before it had a planner reads back)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    world: str = Field(DEFAULT_WORLD, validate_default=True)
    features: tuple[str, ...] = Field((), validate_default=True)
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
    # After `world`: its validator reads the world. Empty on a remote world until it is dialled.
    planner: str = Field("", validate_default=True)
    beta_prior: BetaPriorSpec | None = None  # None: β fixed at `beta`

    @classmethod
    def stored(cls, config: Mapping[str, Any]) -> SessionSpec:
        """A spec read back from storage. A β prior stored before `decades_above` existed had the
        grid symmetric about β (its default then), so it keeps that grid."""
        prior = config.get("beta_prior")
        if isinstance(prior, Mapping) and "decades_above" not in prior:
            config = {**config, "beta_prior": {**prior, "decades_above": prior.get("decades", 2.0)}}
        return cls(**config)

    @model_validator(mode="before")
    @classmethod
    def _default_num_particles(cls, values: Any) -> Any:  # the raw input, before validation
        """num_particles 0 (or unset) is the backend's default, shown as such (sessions stored with
        0 read back as the same number, so they replay as acknowledged)."""
        if isinstance(values, dict) and not values.get("num_particles"):
            backend = values.get("backend", "sir")
            if backend in DEFAULT_NUM_PARTICLES:
                values = {**values, "num_particles": DEFAULT_NUM_PARTICLES[backend]}
        return values

    @field_validator("world")
    @classmethod
    def _known_world(cls, name: str) -> str:
        """An installed world's name, or a remote world's "grpc://HOST:PORT" (checked for its form
        here; the session manager checks the endpoint against the allow-list before dialling, then
        the features: `check_against_world`)."""
        if len(name) > MAX_NAME_LENGTH:
            raise InvalidArgument(f"world names have at most {MAX_NAME_LENGTH} characters, got {len(name)}", "world")
        try:
            remote = endpoint_of(name) is not None
        except ValueError as error:
            raise InvalidArgument(f"a remote world is named grpc://HOST:PORT, got {echo(name)}", "world") from error
        if not remote:
            installed = installed_worlds()
            if name not in installed:
                raise InvalidArgument(f"unknown world {echo(name)}; installed worlds: {sorted(installed)}", "world")
            try:
                world_factory(name)
            except ValueError as error:  # installed but broken: the message says which plug-in
                raise InvalidArgument.at("world", error) from error
        return name

    @field_validator("features")
    @classmethod
    def _world_features(cls, features: tuple[str, ...], info: ValidationInfo) -> tuple[str, ...]:
        """Distinct features the world knows; empty: the world's own defaults."""
        name = info.data.get("world")
        if name is None or endpoint_of(name) is not None:
            return features  # the world was refused, or is remote (checked once dialled)
        world = make_world(name)
        check_features(features, world)
        return features or tuple(world.features)

    @field_validator("planner")
    @classmethod
    def _world_planner(cls, planner: str, info: ValidationInfo) -> str:
        """One of the world's planner presets; empty: the name of the world's default planner."""
        if len(planner) > MAX_PLANNER_NAME_LENGTH:
            raise InvalidArgument(
                f"planner names have at most {MAX_PLANNER_NAME_LENGTH} characters, got {len(planner)}", "planner"
            )
        name = info.data.get("world")
        if name is None or endpoint_of(name) is not None:
            return planner  # the world was refused, or is remote (checked once dialled)
        return check_planner(planner, make_world(name))

    @field_validator("backend")
    @classmethod
    def _known_backend(cls, value: str) -> str:
        if value not in BACKENDS:
            raise InvalidArgument(f"unknown backend {echo(value)}; known: {list(BACKENDS)}", "backend")
        return value

    @field_validator("mode")
    @classmethod
    def _known_mode(cls, value: str) -> str:
        if value not in MODES:
            raise InvalidArgument(f"mode must be one of {list(MODES)}, got {echo(value)}", "mode")
        return value

    @field_validator("beta")
    @classmethod
    def _positive_beta(cls, value: float) -> float:
        if not (finite32(value) and value > 0):
            raise InvalidArgument(f"beta must be positive and finite, got {value}", "beta")
        return value

    @model_validator(mode="after")
    def _prior_box(self) -> SessionSpec:
        for name, value in (("prior_low", self.prior_low), ("prior_high", self.prior_high)):
            if not math.isfinite(value):
                raise InvalidArgument(f"prior bounds must be finite with low < high, got {name} = {value}", name)
        if not self.prior_low < self.prior_high:
            raise InvalidArgument(
                f"prior bounds must be finite with low < high, got ({self.prior_low}, {self.prior_high})", "prior_low"
            )
        return self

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


def check_finite(task: Sequence[float], path: str) -> None:
    """InvalidArgument (at `path`) unless every number of the environment `task` is finite as float32."""
    for position, value in enumerate(task):
        if not finite32(value):
            raise InvalidArgument(f"an environment has non-finite numbers (as float32): {value} at {position}", path)


def check_features(features: tuple[str, ...], world: World) -> None:
    """InvalidArgument (at `features[i]`) unless `features` are distinct names the world knows
    (empty is fine: its defaults)."""
    known = set(world.features) | set(world.extra_features)
    seen: set[str] = set()
    for i, feature in enumerate(features):
        if len(feature) > MAX_FEATURE_NAME_LENGTH:
            raise InvalidArgument(
                f"feature names have at most {MAX_FEATURE_NAME_LENGTH} characters, got {len(feature)}",
                f"features[{i}]",
            )
        if feature not in known:
            raise InvalidArgument(
                f"unknown feature {echo(feature)} on world {world.name!r}; known: {sorted(known)}", f"features[{i}]"
            )
        if feature in seen:
            raise InvalidArgument(f"features must be distinct, got {echo(feature)} twice", f"features[{i}]")
        seen.add(feature)


def check_planner(planner: str, world: World) -> str:
    """The preset name `planner` (the world's default planner's name when empty).

    Raises:
      InvalidArgument: at `planner`, unless it names one of the world's planner presets.
    """
    default = str(world.default_planner.name)
    if not planner:
        return default
    if planner not in world.planner_presets and planner != default:
        presets = echo_all(sorted(world.planner_presets))
        raise InvalidArgument(
            f"unknown planner {echo(planner)} on world {echo(world.name)}; its presets: {presets}", "planner"
        )
    return planner


def planner_named(planner: str, world: World) -> Any:
    """The planner settings of preset `planner` on `world`: a session's (`SessionSpec.planner`);
    empty: the world's default planner (a remote session stored before sessions had a planner).

    Raises:
      InvalidArgument: at `config.planner`, where the world has no such preset (any more).
    """
    if planner in world.planner_presets:
        return world.planner_presets[planner]
    try:
        check_planner(planner, world)  # "" or the default's own name pass
    except InvalidArgument as error:
        raise InvalidArgument(str(error), "config.planner") from error
    return world.default_planner


def check_environments(world: World, tasks: Sequence[Sequence[float]], paths: Sequence[str], field: str) -> None:
    """InvalidArgument naming the path (`paths[i]`) of the first of `tasks` that is not an
    environment of `world`: its length, finiteness, then the world's own `check_tasks`.

    Args:
      field: the path of the whole list, named where the world refuses the set but no single one.
    """
    for task, path in zip(tasks, paths, strict=True):
        if len(task) != world.task_dim:
            raise InvalidArgument(
                f"an environment must be {world.task_dim} finite numbers on world {world.name!r}, got {len(task)}",
                path,
            )
        check_finite(task, path)
    if not tasks:
        return
    try:
        world.check_tasks(np.asarray(tasks, np.float32))
    except ValueError as error:
        # Which one: the library names its row (InvalidInputError at "[row]"); for a world that
        # does not, the first that fails alone (the message is the set's: its rows are the request's).
        row = row_of(error, len(tasks))
        if row is not None:
            raise InvalidArgument.at(paths[row], error) from error
        for task, path in zip(tasks, paths):
            try:
                world.check_tasks(np.asarray([task], np.float32))
            except ValueError:
                raise InvalidArgument.at(path, error) from error
        raise InvalidArgument.at(field, error) from error


def row_of(error: ValueError, num_rows: int) -> int | None:
    """The row a library error is about, where it names one (`InvalidInputError` at "[row]...")."""
    path = error.field if isinstance(error, InvalidInputError) else ""
    match = re.match(r"\[(\d+)\]", path)
    row = int(match.group(1)) if match else None
    return row if row is not None and row < num_rows else None


def check_initial_environments(spec: SessionSpec, world: World) -> None:
    """InvalidArgument (at `initial_environments[i].task`) naming the first initial environment that
    is not one of `world`'s."""
    paths = [f"initial_environments[{i}].task" for i in range(len(spec.initial_environments))]
    check_environments(world, spec.initial_environments, paths, "initial_environments")


def check_against_world(spec: SessionSpec, world: World) -> SessionSpec:
    """A remote session's spec checked against its (now dialled) world, its features filled in.

    Raises:
      InvalidArgument: at the request path (`config.features[1]`).
    """
    try:
        check_features(spec.features, world)
        planner = check_planner(spec.planner, world)
        if spec.initial_environments:
            check_initial_environments(spec, world)
    except InvalidArgument as error:
        raise InvalidArgument(str(error), f"config.{error.field}") from error
    return spec.model_copy(update={"features": spec.features or tuple(world.features), "planner": planner})


def check_weight_values(weights: Mapping[str, float], field: str) -> None:
    """InvalidArgument (at `field["key"]`) unless every weight is positive and finite and every key
    a feature name of acceptable length. Keys are checked in sorted order (a map has none)."""
    for key in sorted(weights):
        if len(key) > MAX_FEATURE_NAME_LENGTH:
            raise InvalidArgument(
                f"feature names have at most {MAX_FEATURE_NAME_LENGTH} characters, got {len(key)}", key_path(field, key)
            )
        value = weights[key]
        if not (finite32(value) and value > 0):
            raise InvalidArgument(
                f"weights must be positive and finite, got {value} for feature {echo(key)}", key_path(field, key)
            )


def check_labelled_weights(weights: Sequence[LabelledWeights]) -> None:
    """InvalidArgument (at `weights`, `weights[i].label` or `weights[i].weights["key"]`) unless the
    weight sets are few enough, their labels short and their weights positive and finite."""
    if len(weights) > MAX_WEIGHT_VECTORS:
        raise InvalidArgument(f"at most {MAX_WEIGHT_VECTORS} weight sets per request, got {len(weights)}", "weights")
    for i, (label, values) in enumerate(weights):
        if len(label) > MAX_LABEL_LENGTH:
            raise InvalidArgument(
                f"labels have at most {MAX_LABEL_LENGTH} characters, got {len(label)}", f"weights[{i}].label"
            )
        check_weight_values(values, f"weights[{i}].weights")


class UpdateSpec(BaseModel):
    """An UpdateBelief request after environment ids are resolved (`tasks[i]` is the request's
    `environments[i]`)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    proxy: dict[str, float]
    tasks: tuple[tuple[float, ...], ...]
    add_feature: str = ""

    @field_validator("proxy")
    @classmethod
    def _positive_finite(cls, value: dict[str, float]) -> dict[str, float]:
        if not value:
            raise InvalidArgument("proxy is empty: give a weight for every active feature", "proxy")
        check_weight_values(value, "proxy")
        return value

    @field_validator("tasks")
    @classmethod
    def _environments(cls, value: tuple[tuple[float, ...], ...]) -> tuple[tuple[float, ...], ...]:
        # Their length and content are the world's to check (checks.check_update, in the session).
        if not value:
            raise InvalidArgument(
                "the environment set is empty: a proxy must come with at least one environment", "environments"
            )
        for i, task in enumerate(value):
            check_finite(task, f"environments[{i}].environment.task")
        return value

    @field_validator("add_feature")
    @classmethod
    def _short_name(cls, value: str) -> str:
        if len(value) > MAX_FEATURE_NAME_LENGTH:
            raise InvalidArgument(
                f"feature names have at most {MAX_FEATURE_NAME_LENGTH} characters, got {len(value)}", "add_feature"
            )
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
            raise InvalidArgument(f"unknown acquisition {echo(value)}; known: {list(ACQUISITIONS)}", "acquisition")
        return value

    @model_validator(mode="after")
    def _top_k_fits(self) -> ProposeSpec:
        if self.top_k > self.num_candidates:
            raise InvalidArgument(f"top_k={self.top_k} exceeds num_candidates={self.num_candidates}", "top_k")
        return self


class EvaluateSpec(BaseModel):
    """An Evaluate request (`tasks[i]` is the request's `environments[i]`)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    weights: tuple[LabelledWeights, ...] = ()
    num_posterior_samples: int = Field(0, ge=0, le=MAX_POSTERIOR_SAMPLES)
    num_deploy_tasks: int = Field(100, ge=1, le=MAX_DEPLOY_TASKS)
    tasks: tuple[tuple[float, ...], ...] = ()

    @model_validator(mode="after")
    def _something_to_evaluate(self) -> EvaluateSpec:
        if not self.weights and not self.num_posterior_samples:
            raise InvalidArgument("nothing to evaluate: give weights or num_posterior_samples > 0", "weights")
        check_labelled_weights(self.weights)
        if len(self.tasks) > MAX_DEPLOY_TASKS:
            raise InvalidArgument(
                f"at most {MAX_DEPLOY_TASKS} environments per evaluation, got {len(self.tasks)}", "environments"
            )
        for i, task in enumerate(self.tasks):
            check_finite(task, f"environments[{i}].task")
        return self


class RenderSpec(BaseModel):
    """A Render request: its environment by id (in the session) or by value, weights and title."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    session_id: str = ""
    environment_id: str = ""
    task: tuple[float, ...] | None = None
    weights: tuple[LabelledWeights, ...] = ()
    title: str = ""

    @model_validator(mode="after")
    def _drawable(self) -> RenderSpec:
        if self.task is None and not self.environment_id:
            raise InvalidArgument(
                "Render needs an environment: set environment.environment or environment.environment_id",
                "environment",
            )
        if len(self.environment_id) > MAX_ID_LENGTH:
            raise InvalidArgument(
                f"environment ids have at most {MAX_ID_LENGTH} characters, got {len(self.environment_id)}",
                "environment.environment_id",
            )
        if self.environment_id and not self.session_id:
            raise InvalidArgument(
                "an environment id needs a session_id (ids are a session's)", "environment.environment_id"
            )
        check_finite(self.task or (), "environment.environment.task")
        check_labelled_weights(self.weights)
        if len(self.title) > MAX_TITLE_LENGTH:
            raise InvalidArgument(f"titles have at most {MAX_TITLE_LENGTH} characters, got {len(self.title)}", "title")
        return self


# PlanTrajectories: interactive, so its batches stay small.
MAX_PLAN_POSTERIOR_SAMPLES = 64


class EnvironmentSpec(BaseModel):
    """One environment of a request (GetScene, PlanTrajectories): by the session's id or by value."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    environment_id: str = ""
    task: tuple[float, ...] | None = None

    @model_validator(mode="after")
    def _given(self) -> EnvironmentSpec:
        if self.task is None and not self.environment_id:
            raise InvalidArgument(
                "an environment is required: set environment.environment or environment.environment_id", "environment"
            )
        if len(self.environment_id) > MAX_ID_LENGTH:
            raise InvalidArgument(
                f"environment ids have at most {MAX_ID_LENGTH} characters, got {len(self.environment_id)}",
                "environment.environment_id",
            )
        check_finite(self.task or (), "environment.environment.task")
        return self

    @property
    def path(self) -> str:
        """The request field that holds it."""
        return "environment.environment.task" if self.task is not None else "environment.environment_id"


class PlanSpec(BaseModel):
    """A PlanTrajectories request: labelled weights and posterior draws to plan on one environment."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    environment: EnvironmentSpec
    weights: tuple[LabelledWeights, ...] = ()
    num_posterior_samples: int = Field(0, ge=0, le=MAX_PLAN_POSTERIOR_SAMPLES)
    seed: int | None = Field(None, ge=0, le=2**64 - 1)

    @model_validator(mode="after")
    def _something_to_plan(self) -> PlanSpec:
        if not self.weights and not self.num_posterior_samples:
            raise InvalidArgument("nothing to plan: give weights or num_posterior_samples > 0", "weights")
        check_labelled_weights(self.weights)
        return self


# PlanDeployment: S posterior draws; the cap is the library's (ard_pp.deploy.MAX_SAMPLES).
DEFAULT_DEPLOY_SAMPLES = 32


class DeploymentSpec(BaseModel):
    """A PlanDeployment request: one environment, an objective (the fields of
    `ard_pp.deploy.DeployObjective`, defaults filled in) and S posterior draws."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    environment: EnvironmentSpec
    kind: Kind = "mean"
    baseline: Baseline = "optimum"
    temperature: float = 1.0
    broil_lambda: float = 0.5
    cvar_alpha: float = 0.1
    scale: Scale = "none"
    num_samples: int = Field(DEFAULT_DEPLOY_SAMPLES, ge=1, le=MAX_DEPLOY_SAMPLES)
    seed: int | None = Field(None, ge=0, le=2**64 - 1)

    @model_validator(mode="after")
    def _valid_objective(self) -> DeploymentSpec:
        self.objective()
        return self

    def objective(self) -> DeployObjective:
        """The library's objective.

        Raises:
          InvalidArgument: at `objective.temperature`, `objective.broil_lambda`, ... (the library's checks).
        """
        try:
            return DeployObjective(
                self.kind, self.baseline, self.temperature, self.broil_lambda, self.cvar_alpha, scale=self.scale
            )
        except InvalidInputError as error:
            raise InvalidArgument(str(error), join_path("objective", error.field)) from error

"""The studio's request and response bodies (pydantic), as docs/studio-api.md describes them.

Requests forbid unknown fields and check what the studio can check itself (sizes, names, positive
finite weights); the rest (a feature the session does not have, an unknown environment id) is the
service's to refuse, and its field path comes back translated to these bodies (`rpc.studio_field`).
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

# The service's own limits (protos/ard/v1/ard.proto), checked here first for clearer paths.
MAX_ID = 128
MAX_FEATURE = 64
MAX_WORLD = 256
MAX_PLAN_ENVIRONMENTS = 64
MAX_POSTERIOR_SAMPLES = 64

Acquisition = Literal["max_info", "random", "difficult", "violations"]
Mode = Literal["independent", "joint"]
BackendName = Literal["sir", "smc", "mcmc", "rwm"]
EnvironmentId = Annotated[str, Field(min_length=1, max_length=MAX_ID)]
FeatureName = Annotated[str, Field(min_length=1, max_length=MAX_FEATURE)]


# Reward weights: feature -> positive finite weight (the page's sliders move log weights); a bad
# weight's error names its key ("body.proxy.lava").
PositiveWeight = Annotated[float, Field(gt=0, allow_inf_nan=False)]
WeightMap = Annotated[dict[FeatureName, PositiveWeight], Field(max_length=256)]


class Role(BaseModel):
    """Who a token belongs to: "admin" or "participant" (GET /api/caller)."""

    role: Literal["admin", "participant"]


class Request(BaseModel):
    """A request body: unknown fields are errors (a typo must not pass silently)."""

    model_config = ConfigDict(extra="forbid")


class CreateDesign(Request):
    """POST /api/designs: a new service session."""

    world: str = Field(min_length=1, max_length=MAX_WORLD)
    mode: Mode = "independent"
    features: list[FeatureName] | None = Field(default=None, max_length=256)
    planner: str = Field(default="", max_length=64)
    backend: BackendName = "sir"
    num_particles: int | None = Field(default=None, ge=1, le=50_000)
    num_normalisers: int | None = Field(default=None, ge=1, le=20_000)
    num_candidates: int | None = Field(default=None, ge=1, le=1024)
    num_proposal_particles: int | None = Field(default=None, ge=1, le=2000)
    rejuvenation_steps: int | None = Field(default=None, ge=0, le=1000)
    prior_low: float | None = Field(default=None, allow_inf_nan=False)
    prior_high: float | None = Field(default=None, allow_inf_nan=False)
    beta: float | None = Field(default=None, gt=0, allow_inf_nan=False)
    seed: int | None = Field(default=None, ge=0, lt=2**64)


class PlanRequest(Request):
    """POST /api/designs/{id}/plan: plan weights on one or more of the design's environments."""

    environment_ids: list[EnvironmentId] = Field(min_length=1, max_length=MAX_PLAN_ENVIRONMENTS)
    weights: WeightMap
    posterior_samples: int = Field(default=0, ge=0, le=MAX_POSTERIOR_SAMPLES)


class AnswerRequest(Request):
    """POST /api/designs/{id}/answers: a proxy tuned on an environment (in joint mode: on all so far)."""

    environment_id: EnvironmentId
    proxy: WeightMap
    add_feature: str = Field(default="", max_length=MAX_FEATURE)
    expected_version: int | None = Field(default=None, ge=0)


class ProposalRequest(Request):
    """POST /api/designs/{id}/proposals: ask for the next environment."""

    acquisition: Acquisition | None = None
    num_candidates: int | None = Field(default=None, ge=1, le=1024)


# ---- responses ----


class Response(BaseModel):
    model_config = ConfigDict(extra="forbid")


class WorldInfo(Response):
    name: str
    features: list[str]
    extra_features: list[str]
    violation_names: list[str]
    task_dim: int
    planners: list[str]
    has_true_reward: bool
    has_scene: bool
    can_render: bool
    has_difficulty: bool
    horizon: int


class Worlds(Response):
    worlds: list[WorldInfo]


class FeatureSummary(Response):
    feature: str
    mean: float
    sd: float
    interval_low: float
    interval_high: float
    ess: float
    weight_mean: float


class PosteriorSummary(Response):
    """The posterior of the log weights after an answer."""

    features: list[FeatureSummary]
    interval_probability: float
    num_observations: int
    warnings: list[str]


class Round(Response):
    version: int
    summary: PosteriorSummary


class Answer(Response):
    version: int
    environment_ids: list[str]
    proxy: dict[str, float]
    add_feature: str


class KnownEnvironment(Response):
    id: str
    task: list[float]


class Trajectory(Response):
    """One planned trajectory: positions (H + 1 of [x, y]; empty without a scene), feature sums,
    violation counts and its reward under its own weights."""

    environment_id: str
    label: str
    positions: list[tuple[float, float]]
    features: dict[str, float]
    violations: dict[str, float]
    reward: float


class Spread(Response):
    feature: str
    mean: float
    sd: float
    relative_spread: float


class Proposal(Response):
    """A proposed environment with its reason: the plans of a few posterior draws on it, how much
    they disagree per feature, and the features they disagree on most (`targets`)."""

    environment_id: str
    acquisition: str
    score: float
    standard_error: float
    version: int
    samples: list[Trajectory]
    spreads: list[Spread]
    targets: list[str]


class Design(Response):
    id: str
    world: str
    mode: Mode
    owner: str | None
    features: list[str]
    extra_features: list[str]
    prior_low: float
    prior_high: float
    version: int
    has_scene: bool
    environments: list[KnownEnvironment]
    current_environment_id: str
    answers: list[Answer]
    rounds: list[Round]
    proposal: Proposal | None


class DesignHeader(Response):
    id: str
    world: str
    mode: Mode
    owner: str | None
    version: int
    num_environments: int
    create_time: str


class Designs(Response):
    designs: list[DesignHeader]


class PlanResponse(Response):
    """The weights' trajectory on each environment in order, then (with posterior_samples) the draws'
    on each environment; `spreads` per environment with draws; the service's planning time summed."""

    plans: list[Trajectory]
    spreads: dict[str, list[Spread]]
    version: int
    compute_ms: float


class SceneResponse(Response):
    scene: dict[str, object] | None
    png: str | None = None


class ErrorBody(Response):
    message: str
    field: str | None


class ErrorResponse(Response):
    error: ErrorBody

import datetime

from ard_pp_service.ard.v1 import scene_pb2 as _scene_pb2
from google.protobuf import timestamp_pb2 as _timestamp_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class Backend(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    BACKEND_UNSPECIFIED: _ClassVar[Backend]
    BACKEND_SIR: _ClassVar[Backend]
    BACKEND_SMC: _ClassVar[Backend]
    BACKEND_MCMC: _ClassVar[Backend]
    BACKEND_RWM: _ClassVar[Backend]

class InferenceMode(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    INFERENCE_MODE_UNSPECIFIED: _ClassVar[InferenceMode]
    INFERENCE_MODE_INDEPENDENT: _ClassVar[InferenceMode]
    INFERENCE_MODE_JOINT: _ClassVar[InferenceMode]

class Acquisition(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    ACQUISITION_UNSPECIFIED: _ClassVar[Acquisition]
    ACQUISITION_MAX_INFO: _ClassVar[Acquisition]
    ACQUISITION_RANDOM: _ClassVar[Acquisition]
    ACQUISITION_DIFFICULT: _ClassVar[Acquisition]
    ACQUISITION_VIOLATIONS: _ClassVar[Acquisition]

class ProgressStage(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    PROGRESS_STAGE_UNSPECIFIED: _ClassVar[ProgressStage]
    PROGRESS_STAGE_PLANNING: _ClassVar[ProgressStage]

class IntervalKind(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    INTERVAL_KIND_UNSPECIFIED: _ClassVar[IntervalKind]
    INTERVAL_KIND_EQUAL_TAILED: _ClassVar[IntervalKind]

class BetaPriorShape(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    BETA_PRIOR_SHAPE_UNSPECIFIED: _ClassVar[BetaPriorShape]
    BETA_PRIOR_SHAPE_LOG_UNIFORM: _ClassVar[BetaPriorShape]
    BETA_PRIOR_SHAPE_LOG_NORMAL: _ClassVar[BetaPriorShape]

class DeployObjectiveKind(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    DEPLOY_OBJECTIVE_KIND_UNSPECIFIED: _ClassVar[DeployObjectiveKind]
    DEPLOY_OBJECTIVE_KIND_MEAN: _ClassVar[DeployObjectiveKind]
    DEPLOY_OBJECTIVE_KIND_MAP: _ClassVar[DeployObjectiveKind]
    DEPLOY_OBJECTIVE_KIND_WORST_CASE: _ClassVar[DeployObjectiveKind]
    DEPLOY_OBJECTIVE_KIND_SOFT_WORST_CASE: _ClassVar[DeployObjectiveKind]
    DEPLOY_OBJECTIVE_KIND_BROIL: _ClassVar[DeployObjectiveKind]
    DEPLOY_OBJECTIVE_KIND_WORST_CASE_STEPWISE: _ClassVar[DeployObjectiveKind]
    DEPLOY_OBJECTIVE_KIND_SOFT_WORST_CASE_STEPWISE: _ClassVar[DeployObjectiveKind]

class DeployBaseline(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    DEPLOY_BASELINE_UNSPECIFIED: _ClassVar[DeployBaseline]
    DEPLOY_BASELINE_OPTIMUM: _ClassVar[DeployBaseline]
    DEPLOY_BASELINE_NONE: _ClassVar[DeployBaseline]
    DEPLOY_BASELINE_DESIGNER: _ClassVar[DeployBaseline]

class DeployScale(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    DEPLOY_SCALE_UNSPECIFIED: _ClassVar[DeployScale]
    DEPLOY_SCALE_NONE: _ClassVar[DeployScale]
    DEPLOY_SCALE_DESIGNER: _ClassVar[DeployScale]
BACKEND_UNSPECIFIED: Backend
BACKEND_SIR: Backend
BACKEND_SMC: Backend
BACKEND_MCMC: Backend
BACKEND_RWM: Backend
INFERENCE_MODE_UNSPECIFIED: InferenceMode
INFERENCE_MODE_INDEPENDENT: InferenceMode
INFERENCE_MODE_JOINT: InferenceMode
ACQUISITION_UNSPECIFIED: Acquisition
ACQUISITION_MAX_INFO: Acquisition
ACQUISITION_RANDOM: Acquisition
ACQUISITION_DIFFICULT: Acquisition
ACQUISITION_VIOLATIONS: Acquisition
PROGRESS_STAGE_UNSPECIFIED: ProgressStage
PROGRESS_STAGE_PLANNING: ProgressStage
INTERVAL_KIND_UNSPECIFIED: IntervalKind
INTERVAL_KIND_EQUAL_TAILED: IntervalKind
BETA_PRIOR_SHAPE_UNSPECIFIED: BetaPriorShape
BETA_PRIOR_SHAPE_LOG_UNIFORM: BetaPriorShape
BETA_PRIOR_SHAPE_LOG_NORMAL: BetaPriorShape
DEPLOY_OBJECTIVE_KIND_UNSPECIFIED: DeployObjectiveKind
DEPLOY_OBJECTIVE_KIND_MEAN: DeployObjectiveKind
DEPLOY_OBJECTIVE_KIND_MAP: DeployObjectiveKind
DEPLOY_OBJECTIVE_KIND_WORST_CASE: DeployObjectiveKind
DEPLOY_OBJECTIVE_KIND_SOFT_WORST_CASE: DeployObjectiveKind
DEPLOY_OBJECTIVE_KIND_BROIL: DeployObjectiveKind
DEPLOY_OBJECTIVE_KIND_WORST_CASE_STEPWISE: DeployObjectiveKind
DEPLOY_OBJECTIVE_KIND_SOFT_WORST_CASE_STEPWISE: DeployObjectiveKind
DEPLOY_BASELINE_UNSPECIFIED: DeployBaseline
DEPLOY_BASELINE_OPTIMUM: DeployBaseline
DEPLOY_BASELINE_NONE: DeployBaseline
DEPLOY_BASELINE_DESIGNER: DeployBaseline
DEPLOY_SCALE_UNSPECIFIED: DeployScale
DEPLOY_SCALE_NONE: DeployScale
DEPLOY_SCALE_DESIGNER: DeployScale

class Environment(_message.Message):
    __slots__ = ("task",)
    TASK_FIELD_NUMBER: _ClassVar[int]
    task: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, task: _Optional[_Iterable[float]] = ...) -> None: ...

class EnvironmentRef(_message.Message):
    __slots__ = ("environment", "environment_id")
    ENVIRONMENT_FIELD_NUMBER: _ClassVar[int]
    ENVIRONMENT_ID_FIELD_NUMBER: _ClassVar[int]
    environment: Environment
    environment_id: str
    def __init__(self, environment: _Optional[_Union[Environment, _Mapping]] = ..., environment_id: _Optional[str] = ...) -> None: ...

class KnownEnvironment(_message.Message):
    __slots__ = ("environment_id", "environment")
    ENVIRONMENT_ID_FIELD_NUMBER: _ClassVar[int]
    ENVIRONMENT_FIELD_NUMBER: _ClassVar[int]
    environment_id: str
    environment: Environment
    def __init__(self, environment_id: _Optional[str] = ..., environment: _Optional[_Union[Environment, _Mapping]] = ...) -> None: ...

class SessionConfig(_message.Message):
    __slots__ = ("world", "features", "prior_low", "prior_high", "backend", "mode", "num_particles", "num_normalisers", "num_candidates", "num_proposal_particles", "beta", "seed", "initial_environments", "rejuvenation_steps", "planner", "beta_prior")
    WORLD_FIELD_NUMBER: _ClassVar[int]
    FEATURES_FIELD_NUMBER: _ClassVar[int]
    PRIOR_LOW_FIELD_NUMBER: _ClassVar[int]
    PRIOR_HIGH_FIELD_NUMBER: _ClassVar[int]
    BACKEND_FIELD_NUMBER: _ClassVar[int]
    MODE_FIELD_NUMBER: _ClassVar[int]
    NUM_PARTICLES_FIELD_NUMBER: _ClassVar[int]
    NUM_NORMALISERS_FIELD_NUMBER: _ClassVar[int]
    NUM_CANDIDATES_FIELD_NUMBER: _ClassVar[int]
    NUM_PROPOSAL_PARTICLES_FIELD_NUMBER: _ClassVar[int]
    BETA_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    INITIAL_ENVIRONMENTS_FIELD_NUMBER: _ClassVar[int]
    REJUVENATION_STEPS_FIELD_NUMBER: _ClassVar[int]
    PLANNER_FIELD_NUMBER: _ClassVar[int]
    BETA_PRIOR_FIELD_NUMBER: _ClassVar[int]
    world: str
    features: _containers.RepeatedScalarFieldContainer[str]
    prior_low: float
    prior_high: float
    backend: Backend
    mode: InferenceMode
    num_particles: int
    num_normalisers: int
    num_candidates: int
    num_proposal_particles: int
    beta: float
    seed: int
    initial_environments: _containers.RepeatedCompositeFieldContainer[Environment]
    rejuvenation_steps: int
    planner: str
    beta_prior: BetaPrior
    def __init__(self, world: _Optional[str] = ..., features: _Optional[_Iterable[str]] = ..., prior_low: _Optional[float] = ..., prior_high: _Optional[float] = ..., backend: _Optional[_Union[Backend, str]] = ..., mode: _Optional[_Union[InferenceMode, str]] = ..., num_particles: _Optional[int] = ..., num_normalisers: _Optional[int] = ..., num_candidates: _Optional[int] = ..., num_proposal_particles: _Optional[int] = ..., beta: _Optional[float] = ..., seed: _Optional[int] = ..., initial_environments: _Optional[_Iterable[_Union[Environment, _Mapping]]] = ..., rejuvenation_steps: _Optional[int] = ..., planner: _Optional[str] = ..., beta_prior: _Optional[_Union[BetaPrior, _Mapping]] = ...) -> None: ...

class BetaPrior(_message.Message):
    __slots__ = ("decades", "num_points", "shape", "log10_sd", "decades_above")
    DECADES_FIELD_NUMBER: _ClassVar[int]
    NUM_POINTS_FIELD_NUMBER: _ClassVar[int]
    SHAPE_FIELD_NUMBER: _ClassVar[int]
    LOG10_SD_FIELD_NUMBER: _ClassVar[int]
    DECADES_ABOVE_FIELD_NUMBER: _ClassVar[int]
    decades: float
    num_points: int
    shape: BetaPriorShape
    log10_sd: float
    decades_above: float
    def __init__(self, decades: _Optional[float] = ..., num_points: _Optional[int] = ..., shape: _Optional[_Union[BetaPriorShape, str]] = ..., log10_sd: _Optional[float] = ..., decades_above: _Optional[float] = ...) -> None: ...

class Session(_message.Message):
    __slots__ = ("session_id", "config", "version", "features", "environments", "create_time", "updates")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    CONFIG_FIELD_NUMBER: _ClassVar[int]
    VERSION_FIELD_NUMBER: _ClassVar[int]
    FEATURES_FIELD_NUMBER: _ClassVar[int]
    ENVIRONMENTS_FIELD_NUMBER: _ClassVar[int]
    CREATE_TIME_FIELD_NUMBER: _ClassVar[int]
    UPDATES_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    config: SessionConfig
    version: int
    features: _containers.RepeatedScalarFieldContainer[str]
    environments: _containers.RepeatedCompositeFieldContainer[KnownEnvironment]
    create_time: _timestamp_pb2.Timestamp
    updates: _containers.RepeatedCompositeFieldContainer[SessionUpdate]
    def __init__(self, session_id: _Optional[str] = ..., config: _Optional[_Union[SessionConfig, _Mapping]] = ..., version: _Optional[int] = ..., features: _Optional[_Iterable[str]] = ..., environments: _Optional[_Iterable[_Union[KnownEnvironment, _Mapping]]] = ..., create_time: _Optional[_Union[datetime.datetime, _timestamp_pb2.Timestamp, _Mapping]] = ..., updates: _Optional[_Iterable[_Union[SessionUpdate, _Mapping]]] = ...) -> None: ...

class SessionUpdate(_message.Message):
    __slots__ = ("version", "proxy", "environment_ids", "add_feature")
    class ProxyEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    VERSION_FIELD_NUMBER: _ClassVar[int]
    PROXY_FIELD_NUMBER: _ClassVar[int]
    ENVIRONMENT_IDS_FIELD_NUMBER: _ClassVar[int]
    ADD_FEATURE_FIELD_NUMBER: _ClassVar[int]
    version: int
    proxy: _containers.ScalarMap[str, float]
    environment_ids: _containers.RepeatedScalarFieldContainer[str]
    add_feature: str
    def __init__(self, version: _Optional[int] = ..., proxy: _Optional[_Mapping[str, float]] = ..., environment_ids: _Optional[_Iterable[str]] = ..., add_feature: _Optional[str] = ...) -> None: ...

class CreateSessionRequest(_message.Message):
    __slots__ = ("config",)
    CONFIG_FIELD_NUMBER: _ClassVar[int]
    config: SessionConfig
    def __init__(self, config: _Optional[_Union[SessionConfig, _Mapping]] = ...) -> None: ...

class CreateSessionResponse(_message.Message):
    __slots__ = ("session",)
    SESSION_FIELD_NUMBER: _ClassVar[int]
    session: Session
    def __init__(self, session: _Optional[_Union[Session, _Mapping]] = ...) -> None: ...

class GetSessionRequest(_message.Message):
    __slots__ = ("session_id",)
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    def __init__(self, session_id: _Optional[str] = ...) -> None: ...

class GetSessionResponse(_message.Message):
    __slots__ = ("session",)
    SESSION_FIELD_NUMBER: _ClassVar[int]
    session: Session
    def __init__(self, session: _Optional[_Union[Session, _Mapping]] = ...) -> None: ...

class ListSessionsRequest(_message.Message):
    __slots__ = ("page_size", "page_token")
    PAGE_SIZE_FIELD_NUMBER: _ClassVar[int]
    PAGE_TOKEN_FIELD_NUMBER: _ClassVar[int]
    page_size: int
    page_token: str
    def __init__(self, page_size: _Optional[int] = ..., page_token: _Optional[str] = ...) -> None: ...

class ListSessionsResponse(_message.Message):
    __slots__ = ("sessions", "next_page_token")
    SESSIONS_FIELD_NUMBER: _ClassVar[int]
    NEXT_PAGE_TOKEN_FIELD_NUMBER: _ClassVar[int]
    sessions: _containers.RepeatedCompositeFieldContainer[Session]
    next_page_token: str
    def __init__(self, sessions: _Optional[_Iterable[_Union[Session, _Mapping]]] = ..., next_page_token: _Optional[str] = ...) -> None: ...

class DeleteSessionRequest(_message.Message):
    __slots__ = ("session_id",)
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    def __init__(self, session_id: _Optional[str] = ...) -> None: ...

class DeleteSessionResponse(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class UpdateBeliefRequest(_message.Message):
    __slots__ = ("session_id", "proxy", "environments", "add_feature", "request_id", "expected_version")
    class ProxyEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    PROXY_FIELD_NUMBER: _ClassVar[int]
    ENVIRONMENTS_FIELD_NUMBER: _ClassVar[int]
    ADD_FEATURE_FIELD_NUMBER: _ClassVar[int]
    REQUEST_ID_FIELD_NUMBER: _ClassVar[int]
    EXPECTED_VERSION_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    proxy: _containers.ScalarMap[str, float]
    environments: _containers.RepeatedCompositeFieldContainer[EnvironmentRef]
    add_feature: str
    request_id: str
    expected_version: int
    def __init__(self, session_id: _Optional[str] = ..., proxy: _Optional[_Mapping[str, float]] = ..., environments: _Optional[_Iterable[_Union[EnvironmentRef, _Mapping]]] = ..., add_feature: _Optional[str] = ..., request_id: _Optional[str] = ..., expected_version: _Optional[int] = ...) -> None: ...

class FeatureSummary(_message.Message):
    __slots__ = ("feature", "mean", "sd", "interval_low", "interval_high", "ess", "rhat", "weight_mean")
    FEATURE_FIELD_NUMBER: _ClassVar[int]
    MEAN_FIELD_NUMBER: _ClassVar[int]
    SD_FIELD_NUMBER: _ClassVar[int]
    INTERVAL_LOW_FIELD_NUMBER: _ClassVar[int]
    INTERVAL_HIGH_FIELD_NUMBER: _ClassVar[int]
    ESS_FIELD_NUMBER: _ClassVar[int]
    RHAT_FIELD_NUMBER: _ClassVar[int]
    WEIGHT_MEAN_FIELD_NUMBER: _ClassVar[int]
    feature: str
    mean: float
    sd: float
    interval_low: float
    interval_high: float
    ess: float
    rhat: float
    weight_mean: float
    def __init__(self, feature: _Optional[str] = ..., mean: _Optional[float] = ..., sd: _Optional[float] = ..., interval_low: _Optional[float] = ..., interval_high: _Optional[float] = ..., ess: _Optional[float] = ..., rhat: _Optional[float] = ..., weight_mean: _Optional[float] = ...) -> None: ...

class PosteriorSummary(_message.Message):
    __slots__ = ("features", "interval_kind", "interval_probability", "backend", "num_observations", "warnings")
    FEATURES_FIELD_NUMBER: _ClassVar[int]
    INTERVAL_KIND_FIELD_NUMBER: _ClassVar[int]
    INTERVAL_PROBABILITY_FIELD_NUMBER: _ClassVar[int]
    BACKEND_FIELD_NUMBER: _ClassVar[int]
    NUM_OBSERVATIONS_FIELD_NUMBER: _ClassVar[int]
    WARNINGS_FIELD_NUMBER: _ClassVar[int]
    features: _containers.RepeatedCompositeFieldContainer[FeatureSummary]
    interval_kind: IntervalKind
    interval_probability: float
    backend: Backend
    num_observations: int
    warnings: _containers.RepeatedScalarFieldContainer[str]
    def __init__(self, features: _Optional[_Iterable[_Union[FeatureSummary, _Mapping]]] = ..., interval_kind: _Optional[_Union[IntervalKind, str]] = ..., interval_probability: _Optional[float] = ..., backend: _Optional[_Union[Backend, str]] = ..., num_observations: _Optional[int] = ..., warnings: _Optional[_Iterable[str]] = ...) -> None: ...

class UpdateBeliefResponse(_message.Message):
    __slots__ = ("version", "summary", "evidence_increment", "environments")
    VERSION_FIELD_NUMBER: _ClassVar[int]
    SUMMARY_FIELD_NUMBER: _ClassVar[int]
    EVIDENCE_INCREMENT_FIELD_NUMBER: _ClassVar[int]
    ENVIRONMENTS_FIELD_NUMBER: _ClassVar[int]
    version: int
    summary: PosteriorSummary
    evidence_increment: float
    environments: _containers.RepeatedCompositeFieldContainer[KnownEnvironment]
    def __init__(self, version: _Optional[int] = ..., summary: _Optional[_Union[PosteriorSummary, _Mapping]] = ..., evidence_increment: _Optional[float] = ..., environments: _Optional[_Iterable[_Union[KnownEnvironment, _Mapping]]] = ...) -> None: ...

class ProposeEnvironmentRequest(_message.Message):
    __slots__ = ("session_id", "acquisition", "num_candidates", "top_k", "seed")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    ACQUISITION_FIELD_NUMBER: _ClassVar[int]
    NUM_CANDIDATES_FIELD_NUMBER: _ClassVar[int]
    TOP_K_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    acquisition: Acquisition
    num_candidates: int
    top_k: int
    seed: int
    def __init__(self, session_id: _Optional[str] = ..., acquisition: _Optional[_Union[Acquisition, str]] = ..., num_candidates: _Optional[int] = ..., top_k: _Optional[int] = ..., seed: _Optional[int] = ...) -> None: ...

class Progress(_message.Message):
    __slots__ = ("stage", "done", "total")
    STAGE_FIELD_NUMBER: _ClassVar[int]
    DONE_FIELD_NUMBER: _ClassVar[int]
    TOTAL_FIELD_NUMBER: _ClassVar[int]
    stage: ProgressStage
    done: int
    total: int
    def __init__(self, stage: _Optional[_Union[ProgressStage, str]] = ..., done: _Optional[int] = ..., total: _Optional[int] = ...) -> None: ...

class Proposal(_message.Message):
    __slots__ = ("environment_id", "environment", "score", "standard_error")
    ENVIRONMENT_ID_FIELD_NUMBER: _ClassVar[int]
    ENVIRONMENT_FIELD_NUMBER: _ClassVar[int]
    SCORE_FIELD_NUMBER: _ClassVar[int]
    STANDARD_ERROR_FIELD_NUMBER: _ClassVar[int]
    environment_id: str
    environment: Environment
    score: float
    standard_error: float
    def __init__(self, environment_id: _Optional[str] = ..., environment: _Optional[_Union[Environment, _Mapping]] = ..., score: _Optional[float] = ..., standard_error: _Optional[float] = ...) -> None: ...

class ProposeEnvironmentResult(_message.Message):
    __slots__ = ("proposals", "acquisition", "version")
    PROPOSALS_FIELD_NUMBER: _ClassVar[int]
    ACQUISITION_FIELD_NUMBER: _ClassVar[int]
    VERSION_FIELD_NUMBER: _ClassVar[int]
    proposals: _containers.RepeatedCompositeFieldContainer[Proposal]
    acquisition: Acquisition
    version: int
    def __init__(self, proposals: _Optional[_Iterable[_Union[Proposal, _Mapping]]] = ..., acquisition: _Optional[_Union[Acquisition, str]] = ..., version: _Optional[int] = ...) -> None: ...

class ProposeEnvironmentResponse(_message.Message):
    __slots__ = ("progress", "result")
    PROGRESS_FIELD_NUMBER: _ClassVar[int]
    RESULT_FIELD_NUMBER: _ClassVar[int]
    progress: Progress
    result: ProposeEnvironmentResult
    def __init__(self, progress: _Optional[_Union[Progress, _Mapping]] = ..., result: _Optional[_Union[ProposeEnvironmentResult, _Mapping]] = ...) -> None: ...

class GetPosteriorRequest(_message.Message):
    __slots__ = ("session_id", "include_netcdf")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    INCLUDE_NETCDF_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    include_netcdf: bool
    def __init__(self, session_id: _Optional[str] = ..., include_netcdf: _Optional[bool] = ...) -> None: ...

class GetPosteriorResponse(_message.Message):
    __slots__ = ("features", "num_chains", "num_draws", "log_weights", "log_particle_weights", "netcdf", "version", "backend", "beta_grid", "beta_posterior")
    FEATURES_FIELD_NUMBER: _ClassVar[int]
    NUM_CHAINS_FIELD_NUMBER: _ClassVar[int]
    NUM_DRAWS_FIELD_NUMBER: _ClassVar[int]
    LOG_WEIGHTS_FIELD_NUMBER: _ClassVar[int]
    LOG_PARTICLE_WEIGHTS_FIELD_NUMBER: _ClassVar[int]
    NETCDF_FIELD_NUMBER: _ClassVar[int]
    VERSION_FIELD_NUMBER: _ClassVar[int]
    BACKEND_FIELD_NUMBER: _ClassVar[int]
    BETA_GRID_FIELD_NUMBER: _ClassVar[int]
    BETA_POSTERIOR_FIELD_NUMBER: _ClassVar[int]
    features: _containers.RepeatedScalarFieldContainer[str]
    num_chains: int
    num_draws: int
    log_weights: _containers.RepeatedScalarFieldContainer[float]
    log_particle_weights: _containers.RepeatedScalarFieldContainer[float]
    netcdf: bytes
    version: int
    backend: Backend
    beta_grid: _containers.RepeatedScalarFieldContainer[float]
    beta_posterior: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, features: _Optional[_Iterable[str]] = ..., num_chains: _Optional[int] = ..., num_draws: _Optional[int] = ..., log_weights: _Optional[_Iterable[float]] = ..., log_particle_weights: _Optional[_Iterable[float]] = ..., netcdf: _Optional[bytes] = ..., version: _Optional[int] = ..., backend: _Optional[_Union[Backend, str]] = ..., beta_grid: _Optional[_Iterable[float]] = ..., beta_posterior: _Optional[_Iterable[float]] = ...) -> None: ...

class Weights(_message.Message):
    __slots__ = ("weights", "label")
    class WeightsEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    WEIGHTS_FIELD_NUMBER: _ClassVar[int]
    LABEL_FIELD_NUMBER: _ClassVar[int]
    weights: _containers.ScalarMap[str, float]
    label: str
    def __init__(self, weights: _Optional[_Mapping[str, float]] = ..., label: _Optional[str] = ...) -> None: ...

class EvaluateRequest(_message.Message):
    __slots__ = ("session_id", "weights", "num_posterior_samples", "num_deploy_tasks", "environments")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    WEIGHTS_FIELD_NUMBER: _ClassVar[int]
    NUM_POSTERIOR_SAMPLES_FIELD_NUMBER: _ClassVar[int]
    NUM_DEPLOY_TASKS_FIELD_NUMBER: _ClassVar[int]
    ENVIRONMENTS_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    weights: _containers.RepeatedCompositeFieldContainer[Weights]
    num_posterior_samples: int
    num_deploy_tasks: int
    environments: _containers.RepeatedCompositeFieldContainer[Environment]
    def __init__(self, session_id: _Optional[str] = ..., weights: _Optional[_Iterable[_Union[Weights, _Mapping]]] = ..., num_posterior_samples: _Optional[int] = ..., num_deploy_tasks: _Optional[int] = ..., environments: _Optional[_Iterable[_Union[Environment, _Mapping]]] = ...) -> None: ...

class Evaluation(_message.Message):
    __slots__ = ("label", "mean_regret", "violations")
    class ViolationsEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    LABEL_FIELD_NUMBER: _ClassVar[int]
    MEAN_REGRET_FIELD_NUMBER: _ClassVar[int]
    VIOLATIONS_FIELD_NUMBER: _ClassVar[int]
    label: str
    mean_regret: float
    violations: _containers.ScalarMap[str, float]
    def __init__(self, label: _Optional[str] = ..., mean_regret: _Optional[float] = ..., violations: _Optional[_Mapping[str, float]] = ...) -> None: ...

class EvaluateResponse(_message.Message):
    __slots__ = ("evaluations", "num_tasks")
    EVALUATIONS_FIELD_NUMBER: _ClassVar[int]
    NUM_TASKS_FIELD_NUMBER: _ClassVar[int]
    evaluations: _containers.RepeatedCompositeFieldContainer[Evaluation]
    num_tasks: int
    def __init__(self, evaluations: _Optional[_Iterable[_Union[Evaluation, _Mapping]]] = ..., num_tasks: _Optional[int] = ...) -> None: ...

class RenderRequest(_message.Message):
    __slots__ = ("session_id", "environment", "weights", "title")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    ENVIRONMENT_FIELD_NUMBER: _ClassVar[int]
    WEIGHTS_FIELD_NUMBER: _ClassVar[int]
    TITLE_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    environment: EnvironmentRef
    weights: _containers.RepeatedCompositeFieldContainer[Weights]
    title: str
    def __init__(self, session_id: _Optional[str] = ..., environment: _Optional[_Union[EnvironmentRef, _Mapping]] = ..., weights: _Optional[_Iterable[_Union[Weights, _Mapping]]] = ..., title: _Optional[str] = ...) -> None: ...

class RenderResponse(_message.Message):
    __slots__ = ("png",)
    PNG_FIELD_NUMBER: _ClassVar[int]
    png: bytes
    def __init__(self, png: _Optional[bytes] = ...) -> None: ...

class ListWorldsRequest(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class WorldInfo(_message.Message):
    __slots__ = ("name", "features", "extra_features", "violation_names", "task_dim", "task_fields", "planners", "has_true_reward", "has_scene", "can_render", "has_difficulty", "horizon")
    NAME_FIELD_NUMBER: _ClassVar[int]
    FEATURES_FIELD_NUMBER: _ClassVar[int]
    EXTRA_FEATURES_FIELD_NUMBER: _ClassVar[int]
    VIOLATION_NAMES_FIELD_NUMBER: _ClassVar[int]
    TASK_DIM_FIELD_NUMBER: _ClassVar[int]
    TASK_FIELDS_FIELD_NUMBER: _ClassVar[int]
    PLANNERS_FIELD_NUMBER: _ClassVar[int]
    HAS_TRUE_REWARD_FIELD_NUMBER: _ClassVar[int]
    HAS_SCENE_FIELD_NUMBER: _ClassVar[int]
    CAN_RENDER_FIELD_NUMBER: _ClassVar[int]
    HAS_DIFFICULTY_FIELD_NUMBER: _ClassVar[int]
    HORIZON_FIELD_NUMBER: _ClassVar[int]
    name: str
    features: _containers.RepeatedScalarFieldContainer[str]
    extra_features: _containers.RepeatedScalarFieldContainer[str]
    violation_names: _containers.RepeatedScalarFieldContainer[str]
    task_dim: int
    task_fields: _containers.RepeatedScalarFieldContainer[str]
    planners: _containers.RepeatedScalarFieldContainer[str]
    has_true_reward: bool
    has_scene: bool
    can_render: bool
    has_difficulty: bool
    horizon: int
    def __init__(self, name: _Optional[str] = ..., features: _Optional[_Iterable[str]] = ..., extra_features: _Optional[_Iterable[str]] = ..., violation_names: _Optional[_Iterable[str]] = ..., task_dim: _Optional[int] = ..., task_fields: _Optional[_Iterable[str]] = ..., planners: _Optional[_Iterable[str]] = ..., has_true_reward: _Optional[bool] = ..., has_scene: _Optional[bool] = ..., can_render: _Optional[bool] = ..., has_difficulty: _Optional[bool] = ..., horizon: _Optional[int] = ...) -> None: ...

class ListWorldsResponse(_message.Message):
    __slots__ = ("worlds",)
    WORLDS_FIELD_NUMBER: _ClassVar[int]
    worlds: _containers.RepeatedCompositeFieldContainer[WorldInfo]
    def __init__(self, worlds: _Optional[_Iterable[_Union[WorldInfo, _Mapping]]] = ...) -> None: ...

class GetSceneRequest(_message.Message):
    __slots__ = ("session_id", "environment")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    ENVIRONMENT_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    environment: EnvironmentRef
    def __init__(self, session_id: _Optional[str] = ..., environment: _Optional[_Union[EnvironmentRef, _Mapping]] = ...) -> None: ...

class GetSceneResponse(_message.Message):
    __slots__ = ("scene",)
    SCENE_FIELD_NUMBER: _ClassVar[int]
    scene: _scene_pb2.Scene
    def __init__(self, scene: _Optional[_Union[_scene_pb2.Scene, _Mapping]] = ...) -> None: ...

class PlanTrajectoriesRequest(_message.Message):
    __slots__ = ("session_id", "environment", "weights", "num_posterior_samples", "seed")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    ENVIRONMENT_FIELD_NUMBER: _ClassVar[int]
    WEIGHTS_FIELD_NUMBER: _ClassVar[int]
    NUM_POSTERIOR_SAMPLES_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    environment: EnvironmentRef
    weights: _containers.RepeatedCompositeFieldContainer[Weights]
    num_posterior_samples: int
    seed: int
    def __init__(self, session_id: _Optional[str] = ..., environment: _Optional[_Union[EnvironmentRef, _Mapping]] = ..., weights: _Optional[_Iterable[_Union[Weights, _Mapping]]] = ..., num_posterior_samples: _Optional[int] = ..., seed: _Optional[int] = ...) -> None: ...

class PlannedTrajectory(_message.Message):
    __slots__ = ("label", "weights", "features", "violations", "reward", "positions")
    class WeightsEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    class FeaturesEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    class ViolationsEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    LABEL_FIELD_NUMBER: _ClassVar[int]
    WEIGHTS_FIELD_NUMBER: _ClassVar[int]
    FEATURES_FIELD_NUMBER: _ClassVar[int]
    VIOLATIONS_FIELD_NUMBER: _ClassVar[int]
    REWARD_FIELD_NUMBER: _ClassVar[int]
    POSITIONS_FIELD_NUMBER: _ClassVar[int]
    label: str
    weights: _containers.ScalarMap[str, float]
    features: _containers.ScalarMap[str, float]
    violations: _containers.ScalarMap[str, float]
    reward: float
    positions: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, label: _Optional[str] = ..., weights: _Optional[_Mapping[str, float]] = ..., features: _Optional[_Mapping[str, float]] = ..., violations: _Optional[_Mapping[str, float]] = ..., reward: _Optional[float] = ..., positions: _Optional[_Iterable[float]] = ...) -> None: ...

class FeatureSpread(_message.Message):
    __slots__ = ("feature", "mean", "sd", "relative_spread")
    FEATURE_FIELD_NUMBER: _ClassVar[int]
    MEAN_FIELD_NUMBER: _ClassVar[int]
    SD_FIELD_NUMBER: _ClassVar[int]
    RELATIVE_SPREAD_FIELD_NUMBER: _ClassVar[int]
    feature: str
    mean: float
    sd: float
    relative_spread: float
    def __init__(self, feature: _Optional[str] = ..., mean: _Optional[float] = ..., sd: _Optional[float] = ..., relative_spread: _Optional[float] = ...) -> None: ...

class PlanTrajectoriesResponse(_message.Message):
    __slots__ = ("trajectories", "spreads", "version", "compute_ms")
    TRAJECTORIES_FIELD_NUMBER: _ClassVar[int]
    SPREADS_FIELD_NUMBER: _ClassVar[int]
    VERSION_FIELD_NUMBER: _ClassVar[int]
    COMPUTE_MS_FIELD_NUMBER: _ClassVar[int]
    trajectories: _containers.RepeatedCompositeFieldContainer[PlannedTrajectory]
    spreads: _containers.RepeatedCompositeFieldContainer[FeatureSpread]
    version: int
    compute_ms: float
    def __init__(self, trajectories: _Optional[_Iterable[_Union[PlannedTrajectory, _Mapping]]] = ..., spreads: _Optional[_Iterable[_Union[FeatureSpread, _Mapping]]] = ..., version: _Optional[int] = ..., compute_ms: _Optional[float] = ...) -> None: ...

class DeployObjective(_message.Message):
    __slots__ = ("kind", "baseline", "temperature", "broil_lambda", "cvar_alpha", "scale")
    KIND_FIELD_NUMBER: _ClassVar[int]
    BASELINE_FIELD_NUMBER: _ClassVar[int]
    TEMPERATURE_FIELD_NUMBER: _ClassVar[int]
    BROIL_LAMBDA_FIELD_NUMBER: _ClassVar[int]
    CVAR_ALPHA_FIELD_NUMBER: _ClassVar[int]
    SCALE_FIELD_NUMBER: _ClassVar[int]
    kind: DeployObjectiveKind
    baseline: DeployBaseline
    temperature: float
    broil_lambda: float
    cvar_alpha: float
    scale: DeployScale
    def __init__(self, kind: _Optional[_Union[DeployObjectiveKind, str]] = ..., baseline: _Optional[_Union[DeployBaseline, str]] = ..., temperature: _Optional[float] = ..., broil_lambda: _Optional[float] = ..., cvar_alpha: _Optional[float] = ..., scale: _Optional[_Union[DeployScale, str]] = ...) -> None: ...

class PlanDeploymentRequest(_message.Message):
    __slots__ = ("session_id", "environment", "objective", "num_samples", "seed")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    ENVIRONMENT_FIELD_NUMBER: _ClassVar[int]
    OBJECTIVE_FIELD_NUMBER: _ClassVar[int]
    NUM_SAMPLES_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    environment: EnvironmentRef
    objective: DeployObjective
    num_samples: int
    seed: int
    def __init__(self, session_id: _Optional[str] = ..., environment: _Optional[_Union[EnvironmentRef, _Mapping]] = ..., objective: _Optional[_Union[DeployObjective, _Mapping]] = ..., num_samples: _Optional[int] = ..., seed: _Optional[int] = ...) -> None: ...

class PlanDeploymentResponse(_message.Message):
    __slots__ = ("controls", "control_dim", "states", "state_dim", "features", "violations", "value", "solver", "num_samples", "objective", "version", "positions", "compute_ms")
    class FeaturesEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    class ViolationsEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    CONTROLS_FIELD_NUMBER: _ClassVar[int]
    CONTROL_DIM_FIELD_NUMBER: _ClassVar[int]
    STATES_FIELD_NUMBER: _ClassVar[int]
    STATE_DIM_FIELD_NUMBER: _ClassVar[int]
    FEATURES_FIELD_NUMBER: _ClassVar[int]
    VIOLATIONS_FIELD_NUMBER: _ClassVar[int]
    VALUE_FIELD_NUMBER: _ClassVar[int]
    SOLVER_FIELD_NUMBER: _ClassVar[int]
    NUM_SAMPLES_FIELD_NUMBER: _ClassVar[int]
    OBJECTIVE_FIELD_NUMBER: _ClassVar[int]
    VERSION_FIELD_NUMBER: _ClassVar[int]
    POSITIONS_FIELD_NUMBER: _ClassVar[int]
    COMPUTE_MS_FIELD_NUMBER: _ClassVar[int]
    controls: _containers.RepeatedScalarFieldContainer[float]
    control_dim: int
    states: _containers.RepeatedScalarFieldContainer[float]
    state_dim: int
    features: _containers.ScalarMap[str, float]
    violations: _containers.ScalarMap[str, float]
    value: float
    solver: str
    num_samples: int
    objective: DeployObjective
    version: int
    positions: _containers.RepeatedScalarFieldContainer[float]
    compute_ms: float
    def __init__(self, controls: _Optional[_Iterable[float]] = ..., control_dim: _Optional[int] = ..., states: _Optional[_Iterable[float]] = ..., state_dim: _Optional[int] = ..., features: _Optional[_Mapping[str, float]] = ..., violations: _Optional[_Mapping[str, float]] = ..., value: _Optional[float] = ..., solver: _Optional[str] = ..., num_samples: _Optional[int] = ..., objective: _Optional[_Union[DeployObjective, _Mapping]] = ..., version: _Optional[int] = ..., positions: _Optional[_Iterable[float]] = ..., compute_ms: _Optional[float] = ...) -> None: ...

class ExportRewardCardRequest(_message.Message):
    __slots__ = ("session_id",)
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    def __init__(self, session_id: _Optional[str] = ...) -> None: ...

class ExportRewardCardResponse(_message.Message):
    __slots__ = ("card_json", "netcdf", "netcdf_file_name", "version")
    CARD_JSON_FIELD_NUMBER: _ClassVar[int]
    NETCDF_FIELD_NUMBER: _ClassVar[int]
    NETCDF_FILE_NAME_FIELD_NUMBER: _ClassVar[int]
    VERSION_FIELD_NUMBER: _ClassVar[int]
    card_json: str
    netcdf: bytes
    netcdf_file_name: str
    version: int
    def __init__(self, card_json: _Optional[str] = ..., netcdf: _Optional[bytes] = ..., netcdf_file_name: _Optional[str] = ..., version: _Optional[int] = ...) -> None: ...

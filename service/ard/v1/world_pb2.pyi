from ard_pp_service.ard.v1 import scene_pb2 as _scene_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class EnvironmentSet(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    ENVIRONMENT_SET_UNSPECIFIED: _ClassVar[EnvironmentSet]
    ENVIRONMENT_SET_INITIAL: _ClassVar[EnvironmentSet]
    ENVIRONMENT_SET_CANDIDATE: _ClassVar[EnvironmentSet]
    ENVIRONMENT_SET_DEPLOY: _ClassVar[EnvironmentSet]

class PlanLayout(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    PLAN_LAYOUT_UNSPECIFIED: _ClassVar[PlanLayout]
    PLAN_LAYOUT_PAIRS: _ClassVar[PlanLayout]
    PLAN_LAYOUT_PRODUCT: _ClassVar[PlanLayout]
ENVIRONMENT_SET_UNSPECIFIED: EnvironmentSet
ENVIRONMENT_SET_INITIAL: EnvironmentSet
ENVIRONMENT_SET_CANDIDATE: EnvironmentSet
ENVIRONMENT_SET_DEPLOY: EnvironmentSet
PLAN_LAYOUT_UNSPECIFIED: PlanLayout
PLAN_LAYOUT_PAIRS: PlanLayout
PLAN_LAYOUT_PRODUCT: PlanLayout

class DescribeWorldRequest(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class DescribeWorldResponse(_message.Message):
    __slots__ = ("name", "features", "extra_features", "environment_fields", "violation_names", "num_initial_environments", "num_candidate_environments", "num_deploy_environments", "reward_min", "true_weights", "has_difficulty", "can_render", "has_scene")
    class TrueWeightsEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    NAME_FIELD_NUMBER: _ClassVar[int]
    FEATURES_FIELD_NUMBER: _ClassVar[int]
    EXTRA_FEATURES_FIELD_NUMBER: _ClassVar[int]
    ENVIRONMENT_FIELDS_FIELD_NUMBER: _ClassVar[int]
    VIOLATION_NAMES_FIELD_NUMBER: _ClassVar[int]
    NUM_INITIAL_ENVIRONMENTS_FIELD_NUMBER: _ClassVar[int]
    NUM_CANDIDATE_ENVIRONMENTS_FIELD_NUMBER: _ClassVar[int]
    NUM_DEPLOY_ENVIRONMENTS_FIELD_NUMBER: _ClassVar[int]
    REWARD_MIN_FIELD_NUMBER: _ClassVar[int]
    TRUE_WEIGHTS_FIELD_NUMBER: _ClassVar[int]
    HAS_DIFFICULTY_FIELD_NUMBER: _ClassVar[int]
    CAN_RENDER_FIELD_NUMBER: _ClassVar[int]
    HAS_SCENE_FIELD_NUMBER: _ClassVar[int]
    name: str
    features: _containers.RepeatedScalarFieldContainer[str]
    extra_features: _containers.RepeatedScalarFieldContainer[str]
    environment_fields: _containers.RepeatedScalarFieldContainer[str]
    violation_names: _containers.RepeatedScalarFieldContainer[str]
    num_initial_environments: int
    num_candidate_environments: int
    num_deploy_environments: int
    reward_min: float
    true_weights: _containers.ScalarMap[str, float]
    has_difficulty: bool
    can_render: bool
    has_scene: bool
    def __init__(self, name: _Optional[str] = ..., features: _Optional[_Iterable[str]] = ..., extra_features: _Optional[_Iterable[str]] = ..., environment_fields: _Optional[_Iterable[str]] = ..., violation_names: _Optional[_Iterable[str]] = ..., num_initial_environments: _Optional[int] = ..., num_candidate_environments: _Optional[int] = ..., num_deploy_environments: _Optional[int] = ..., reward_min: _Optional[float] = ..., true_weights: _Optional[_Mapping[str, float]] = ..., has_difficulty: _Optional[bool] = ..., can_render: _Optional[bool] = ..., has_scene: _Optional[bool] = ...) -> None: ...

class GetEnvironmentsRequest(_message.Message):
    __slots__ = ("environment_set", "offset", "limit")
    ENVIRONMENT_SET_FIELD_NUMBER: _ClassVar[int]
    OFFSET_FIELD_NUMBER: _ClassVar[int]
    LIMIT_FIELD_NUMBER: _ClassVar[int]
    environment_set: EnvironmentSet
    offset: int
    limit: int
    def __init__(self, environment_set: _Optional[_Union[EnvironmentSet, str]] = ..., offset: _Optional[int] = ..., limit: _Optional[int] = ...) -> None: ...

class GetEnvironmentsResponse(_message.Message):
    __slots__ = ("offset", "count", "values", "difficulty")
    OFFSET_FIELD_NUMBER: _ClassVar[int]
    COUNT_FIELD_NUMBER: _ClassVar[int]
    VALUES_FIELD_NUMBER: _ClassVar[int]
    DIFFICULTY_FIELD_NUMBER: _ClassVar[int]
    offset: int
    count: int
    values: _containers.RepeatedScalarFieldContainer[float]
    difficulty: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, offset: _Optional[int] = ..., count: _Optional[int] = ..., values: _Optional[_Iterable[float]] = ..., difficulty: _Optional[_Iterable[float]] = ...) -> None: ...

class EnvironmentIndices(_message.Message):
    __slots__ = ("environment_set", "indices")
    ENVIRONMENT_SET_FIELD_NUMBER: _ClassVar[int]
    INDICES_FIELD_NUMBER: _ClassVar[int]
    environment_set: EnvironmentSet
    indices: _containers.RepeatedScalarFieldContainer[int]
    def __init__(self, environment_set: _Optional[_Union[EnvironmentSet, str]] = ..., indices: _Optional[_Iterable[int]] = ...) -> None: ...

class EnvironmentValues(_message.Message):
    __slots__ = ("values",)
    VALUES_FIELD_NUMBER: _ClassVar[int]
    values: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, values: _Optional[_Iterable[float]] = ...) -> None: ...

class PlanEnvironments(_message.Message):
    __slots__ = ("values", "indices")
    VALUES_FIELD_NUMBER: _ClassVar[int]
    INDICES_FIELD_NUMBER: _ClassVar[int]
    values: EnvironmentValues
    indices: EnvironmentIndices
    def __init__(self, values: _Optional[_Union[EnvironmentValues, _Mapping]] = ..., indices: _Optional[_Union[EnvironmentIndices, _Mapping]] = ...) -> None: ...

class PlanRequest(_message.Message):
    __slots__ = ("features", "weights", "environments", "layout", "include_positions")
    FEATURES_FIELD_NUMBER: _ClassVar[int]
    WEIGHTS_FIELD_NUMBER: _ClassVar[int]
    ENVIRONMENTS_FIELD_NUMBER: _ClassVar[int]
    LAYOUT_FIELD_NUMBER: _ClassVar[int]
    INCLUDE_POSITIONS_FIELD_NUMBER: _ClassVar[int]
    features: _containers.RepeatedScalarFieldContainer[str]
    weights: _containers.RepeatedScalarFieldContainer[float]
    environments: PlanEnvironments
    layout: PlanLayout
    include_positions: bool
    def __init__(self, features: _Optional[_Iterable[str]] = ..., weights: _Optional[_Iterable[float]] = ..., environments: _Optional[_Union[PlanEnvironments, _Mapping]] = ..., layout: _Optional[_Union[PlanLayout, str]] = ..., include_positions: _Optional[bool] = ...) -> None: ...

class PlanResponse(_message.Message):
    __slots__ = ("first_row", "num_rows", "features", "feature_sums", "violation_counts", "positions")
    FIRST_ROW_FIELD_NUMBER: _ClassVar[int]
    NUM_ROWS_FIELD_NUMBER: _ClassVar[int]
    FEATURES_FIELD_NUMBER: _ClassVar[int]
    FEATURE_SUMS_FIELD_NUMBER: _ClassVar[int]
    VIOLATION_COUNTS_FIELD_NUMBER: _ClassVar[int]
    POSITIONS_FIELD_NUMBER: _ClassVar[int]
    first_row: int
    num_rows: int
    features: _containers.RepeatedScalarFieldContainer[str]
    feature_sums: _containers.RepeatedScalarFieldContainer[float]
    violation_counts: _containers.RepeatedScalarFieldContainer[float]
    positions: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, first_row: _Optional[int] = ..., num_rows: _Optional[int] = ..., features: _Optional[_Iterable[str]] = ..., feature_sums: _Optional[_Iterable[float]] = ..., violation_counts: _Optional[_Iterable[float]] = ..., positions: _Optional[_Iterable[float]] = ...) -> None: ...

class LabelledWeights(_message.Message):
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

class RenderEnvironmentRequest(_message.Message):
    __slots__ = ("environment", "weights", "title")
    ENVIRONMENT_FIELD_NUMBER: _ClassVar[int]
    WEIGHTS_FIELD_NUMBER: _ClassVar[int]
    TITLE_FIELD_NUMBER: _ClassVar[int]
    environment: _containers.RepeatedScalarFieldContainer[float]
    weights: _containers.RepeatedCompositeFieldContainer[LabelledWeights]
    title: str
    def __init__(self, environment: _Optional[_Iterable[float]] = ..., weights: _Optional[_Iterable[_Union[LabelledWeights, _Mapping]]] = ..., title: _Optional[str] = ...) -> None: ...

class RenderEnvironmentResponse(_message.Message):
    __slots__ = ("png",)
    PNG_FIELD_NUMBER: _ClassVar[int]
    png: bytes
    def __init__(self, png: _Optional[bytes] = ...) -> None: ...

class DescribeSceneRequest(_message.Message):
    __slots__ = ("environment",)
    ENVIRONMENT_FIELD_NUMBER: _ClassVar[int]
    environment: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, environment: _Optional[_Iterable[float]] = ...) -> None: ...

class DescribeSceneResponse(_message.Message):
    __slots__ = ("scene",)
    SCENE_FIELD_NUMBER: _ClassVar[int]
    scene: _scene_pb2.Scene
    def __init__(self, scene: _Optional[_Union[_scene_pb2.Scene, _Mapping]] = ...) -> None: ...

from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class ShapeKind(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    SHAPE_KIND_UNSPECIFIED: _ClassVar[ShapeKind]
    SHAPE_KIND_RECT: _ClassVar[ShapeKind]
    SHAPE_KIND_POLYGON: _ClassVar[ShapeKind]
    SHAPE_KIND_POLYLINE: _ClassVar[ShapeKind]
    SHAPE_KIND_CIRCLE: _ClassVar[ShapeKind]
    SHAPE_KIND_TEXT: _ClassVar[ShapeKind]
SHAPE_KIND_UNSPECIFIED: ShapeKind
SHAPE_KIND_RECT: ShapeKind
SHAPE_KIND_POLYGON: ShapeKind
SHAPE_KIND_POLYLINE: ShapeKind
SHAPE_KIND_CIRCLE: ShapeKind
SHAPE_KIND_TEXT: ShapeKind

class SceneBox(_message.Message):
    __slots__ = ("x", "y", "width", "height")
    X_FIELD_NUMBER: _ClassVar[int]
    Y_FIELD_NUMBER: _ClassVar[int]
    WIDTH_FIELD_NUMBER: _ClassVar[int]
    HEIGHT_FIELD_NUMBER: _ClassVar[int]
    x: float
    y: float
    width: float
    height: float
    def __init__(self, x: _Optional[float] = ..., y: _Optional[float] = ..., width: _Optional[float] = ..., height: _Optional[float] = ...) -> None: ...

class SceneShape(_message.Message):
    __slots__ = ("kind", "points", "size", "text", "fill", "stroke", "stroke_width", "opacity", "label", "track", "dash")
    KIND_FIELD_NUMBER: _ClassVar[int]
    POINTS_FIELD_NUMBER: _ClassVar[int]
    SIZE_FIELD_NUMBER: _ClassVar[int]
    TEXT_FIELD_NUMBER: _ClassVar[int]
    FILL_FIELD_NUMBER: _ClassVar[int]
    STROKE_FIELD_NUMBER: _ClassVar[int]
    STROKE_WIDTH_FIELD_NUMBER: _ClassVar[int]
    OPACITY_FIELD_NUMBER: _ClassVar[int]
    LABEL_FIELD_NUMBER: _ClassVar[int]
    TRACK_FIELD_NUMBER: _ClassVar[int]
    DASH_FIELD_NUMBER: _ClassVar[int]
    kind: ShapeKind
    points: _containers.RepeatedScalarFieldContainer[float]
    size: float
    text: str
    fill: str
    stroke: str
    stroke_width: float
    opacity: float
    label: str
    track: _containers.RepeatedScalarFieldContainer[float]
    dash: _containers.RepeatedScalarFieldContainer[float]
    def __init__(self, kind: _Optional[_Union[ShapeKind, str]] = ..., points: _Optional[_Iterable[float]] = ..., size: _Optional[float] = ..., text: _Optional[str] = ..., fill: _Optional[str] = ..., stroke: _Optional[str] = ..., stroke_width: _Optional[float] = ..., opacity: _Optional[float] = ..., label: _Optional[str] = ..., track: _Optional[_Iterable[float]] = ..., dash: _Optional[_Iterable[float]] = ...) -> None: ...

class Scene(_message.Message):
    __slots__ = ("view", "shapes", "horizon", "time_step", "agent_size")
    VIEW_FIELD_NUMBER: _ClassVar[int]
    SHAPES_FIELD_NUMBER: _ClassVar[int]
    HORIZON_FIELD_NUMBER: _ClassVar[int]
    TIME_STEP_FIELD_NUMBER: _ClassVar[int]
    AGENT_SIZE_FIELD_NUMBER: _ClassVar[int]
    view: SceneBox
    shapes: _containers.RepeatedCompositeFieldContainer[SceneShape]
    horizon: int
    time_step: float
    agent_size: float
    def __init__(self, view: _Optional[_Union[SceneBox, _Mapping]] = ..., shapes: _Optional[_Iterable[_Union[SceneShape, _Mapping]]] = ..., horizon: _Optional[int] = ..., time_step: _Optional[float] = ..., agent_size: _Optional[float] = ...) -> None: ...

"""Scenes: an environment as vector shapes, for clients that draw it themselves (the studio, as SVG).

The library's side of protos/ard/v1/scene.proto: frozen values, checked when built, so that a
world (installed or remote) can never hand a client markup, a colour it cannot parse or a shape
it cannot draw. Coordinates are the scene's own plane, x to the right and y downwards (as in SVG),
in any unit; a trajectory is drawn as positions in that plane, one per time step (H + 1 of them).

Every refusal is an `ard_pp.errors.InvalidInputError` whose `field` is the offending part's path
relative to the value built (`fill`, `points`, `shapes[3].track`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, Literal, get_args

from ard_pp.errors import InvalidInputError

ShapeKind = Literal["rect", "polygon", "polyline", "circle", "text"]
SHAPE_KINDS: tuple[ShapeKind, ...] = get_args(ShapeKind)
MAX_TEXT_LENGTH = 200
MAX_LABEL_LENGTH = 64
# Bounds that keep one scene a reasonable message (a 100 x 100 grid of cells fits).
MAX_SHAPES = 20_000
MAX_POINTS = 20_000  # numbers per shape
MAX_HORIZON = 10_000
# "#rgb", "#rrggbb", or a CSS colour name (letters only: nothing a client could read as markup or url()).
COLOUR = re.compile(r"^(#[0-9a-fA-F]{3}|#[0-9a-fA-F]{6}|[a-z]{3,20})$")


def _numbers(values: Iterable[float], path: str) -> tuple[float, ...]:
    numbers = tuple(float(v) for v in values)
    for i, value in enumerate(numbers):
        if not math.isfinite(value):
            raise InvalidInputError(f"{path} must be finite numbers, got {value} at {i}", f"{path}[{i}]")
    return numbers


def _finite(value: float, path: str, low: float = -math.inf) -> float:
    value = float(value)
    if not math.isfinite(value) or value < low:
        bound = "" if low == -math.inf else f" and >= {low:g}"
        raise InvalidInputError(f"{path} must be finite{bound}, got {value}", path)
    return value


def check_colour(colour: str, path: str) -> str:
    """`colour` if it is empty, "#rgb", "#rrggbb" or a CSS colour name (InvalidInputError at `path`)."""
    if colour and not COLOUR.match(colour):
        raise InvalidInputError(
            f"{path} must be '#rgb', '#rrggbb' or a CSS colour name (3-20 lowercase letters), got {colour[:40]!r}",
            path,
        )
    return colour


def _check_points(kind: ShapeKind, points: tuple[float, ...], size: float, text: str) -> None:
    count = len(points)
    if count > MAX_POINTS:
        raise InvalidInputError(f"a shape has at most {MAX_POINTS} numbers in points, got {count}", "points")
    if kind == "rect":
        if count != 4:
            raise InvalidInputError(f"a rect's points are (x, y, width, height), got {count} numbers", "points")
        if points[2] < 0 or points[3] < 0:
            raise InvalidInputError(f"a rect's width and height must be >= 0, got {points[2:]}", "points")
    elif kind in ("polygon", "polyline"):
        least = 3 if kind == "polygon" else 2
        if count % 2 or count < 2 * least:
            raise InvalidInputError(
                f"a {kind}'s points are (x0, y0, x1, y1, ...), at least {least} points, got {count} numbers", "points"
            )
    else:
        if count != 2:
            raise InvalidInputError(f"a {kind}'s points are one (x, y), got {count} numbers", "points")
        if kind == "circle" and not size > 0:
            raise InvalidInputError(f"a circle's size (its radius) must be > 0, got {size}", "size")
        if kind == "text" and not text:
            raise InvalidInputError("a text shape needs its text", "text")


@dataclass(frozen=True)
class Shape:
    """One shape of a scene (scene.proto's SceneShape), drawn in its scene's order.

    Attributes:
      kind: "rect" points (x, y, width, height); "polygon" (closed, >= 3 points) and "polyline"
        (open, >= 2 points) points (x0, y0, x1, y1, ...); "circle" points (cx, cy) with radius
        `size`; "text" anchored at points (x, y).
      points: coordinates as the kind says, in scene units.
      size: a circle's radius; a text's font size (0: the client's default).
      text: a text shape's text (<= 200 characters; drawn as text, never as markup).
      fill, stroke: colours: "#rgb", "#rrggbb", a CSS colour name, or "" (none).
      stroke_width: outline width in scene units (0: a hairline).
      opacity: in [0, 1]; 0 means 1.
      label: what it is, for legends and screen readers (<= 64 characters).
      track: a moving shape's offset (dx, dy) at each time step 0..H, (H + 1) * 2 numbers (the
        scene checks H); empty: it stands still.
      dash: the outline's dash pattern, lengths >= 0 in scene units (empty: solid).
    """

    kind: ShapeKind
    points: tuple[float, ...]
    size: float = 0.0
    text: str = ""
    fill: str = ""
    stroke: str = ""
    stroke_width: float = 0.0
    opacity: float = 0.0
    label: str = ""
    track: tuple[float, ...] = ()
    dash: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if self.kind not in SHAPE_KINDS:
            raise InvalidInputError(f"unknown shape kind {str(self.kind)[:40]!r}; known: {list(SHAPE_KINDS)}", "kind")
        points = _numbers(self.points, "points")
        size = _finite(self.size, "size", 0.0)
        _check_points(self.kind, points, size, self.text)
        if len(self.text) > MAX_TEXT_LENGTH:
            raise InvalidInputError(f"texts have at most {MAX_TEXT_LENGTH} characters, got {len(self.text)}", "text")
        if len(self.label) > MAX_LABEL_LENGTH:
            raise InvalidInputError(
                f"labels have at most {MAX_LABEL_LENGTH} characters, got {len(self.label)}", "label"
            )
        check_colour(self.fill, "fill")
        check_colour(self.stroke, "stroke")
        opacity = _finite(self.opacity, "opacity", 0.0)
        if opacity > 1:
            raise InvalidInputError(f"opacity must be in [0, 1] (0 means 1), got {opacity}", "opacity")
        track = _numbers(self.track, "track")
        if len(track) % 2:
            raise InvalidInputError(f"a track is (dx, dy) per time step, got {len(track)} numbers", "track")
        dash = _numbers(self.dash, "dash")
        if any(d < 0 for d in dash) or len(dash) > 16:
            raise InvalidInputError(f"a dash pattern is at most 16 lengths >= 0, got {dash[:16]}", "dash")
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "size", size)
        object.__setattr__(self, "stroke_width", _finite(self.stroke_width, "stroke_width", 0.0))
        object.__setattr__(self, "opacity", opacity)
        object.__setattr__(self, "track", track)
        object.__setattr__(self, "dash", dash)


@dataclass(frozen=True)
class Scene:
    """An environment as shapes (scene.proto's Scene), drawn in order (later shapes on top).

    Attributes:
      view: the rectangle of the plane to show, (x, y, width, height), width and height > 0.
      shapes: the shapes.
      horizon: the time steps H of a trajectory (positions come H + 1 per trajectory).
      time_step: seconds of the world's time per step, for animation (0: unknown).
      agent_size: the size of the robot's marker at a trajectory's position, in scene units.
    """

    view: tuple[float, float, float, float]
    shapes: tuple[Shape, ...] = field(default=())
    horizon: int = 1
    time_step: float = 0.0
    agent_size: float = 0.0

    def __post_init__(self) -> None:
        view = _numbers(self.view, "view")
        if len(view) != 4 or not (view[2] > 0 and view[3] > 0):
            raise InvalidInputError(f"a view is (x, y, width, height) with width, height > 0, got {view}", "view")
        if isinstance(self.horizon, bool) or int(self.horizon) != self.horizon or not 1 <= self.horizon <= MAX_HORIZON:
            raise InvalidInputError(f"horizon must be an integer in [1, {MAX_HORIZON}], got {self.horizon}", "horizon")
        shapes = tuple(self.shapes)
        if len(shapes) > MAX_SHAPES:
            raise InvalidInputError(f"a scene has at most {MAX_SHAPES} shapes, got {len(shapes)}", "shapes")
        steps = (int(self.horizon) + 1) * 2
        for i, shape in enumerate(shapes):
            if not isinstance(shape, Shape):
                raise InvalidInputError(f"shapes must be Shape values, got {type(shape).__name__}", f"shapes[{i}]")
            if shape.track and len(shape.track) != steps:
                raise InvalidInputError(
                    f"a track has (horizon + 1) * 2 = {steps} numbers, got {len(shape.track)}", f"shapes[{i}].track"
                )
        object.__setattr__(self, "view", view)
        object.__setattr__(self, "shapes", shapes)
        object.__setattr__(self, "horizon", int(self.horizon))
        object.__setattr__(self, "time_step", _finite(self.time_step, "time_step", 0.0))
        object.__setattr__(self, "agent_size", _finite(self.agent_size, "agent_size", 0.0))


def shape_at(path: str, **fields: Any) -> Shape:
    """`Shape(**fields)` with a refusal's field path put under `path` (`shapes[3]`): for shapes
    read from elsewhere (a remote world's reply)."""
    try:
        return Shape(**fields)
    except InvalidInputError as error:
        raise InvalidInputError(str(error), f"{path}.{error.field}" if error.field else path) from error

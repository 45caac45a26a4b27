"""Scenes on the wire: `ard_pp.scene` values as scene.proto messages and back (a remote world's
reply is checked as the library checks its own, with field paths)."""

from __future__ import annotations

from ard_pp.errors import InvalidInputError
from ard_pp.scene import SHAPE_KINDS, Scene, Shape, shape_at
from ard_pp_service.ard.v1 import scene_pb2 as spb

# Library kind -> wire enum (SHAPE_KIND_RECT, ...), in scene.proto's order.
KINDS = {kind: spb.ShapeKind.Value(f"SHAPE_KIND_{kind.upper()}") for kind in SHAPE_KINDS}
KIND_NAMES = {number: kind for kind, number in KINDS.items()}


def shape_message(shape: Shape) -> spb.SceneShape:
    return spb.SceneShape(
        kind=KINDS[shape.kind],
        points=shape.points,
        size=shape.size,
        text=shape.text,
        fill=shape.fill,
        stroke=shape.stroke,
        stroke_width=shape.stroke_width,
        opacity=shape.opacity,
        label=shape.label,
        track=shape.track,
        dash=shape.dash,
    )


def scene_message(scene: Scene) -> spb.Scene:
    x, y, width, height = scene.view
    return spb.Scene(
        view=spb.SceneBox(x=x, y=y, width=width, height=height),
        shapes=[shape_message(s) for s in scene.shapes],
        horizon=scene.horizon,
        time_step=scene.time_step,
        agent_size=scene.agent_size,
    )


def scene_from_message(message: spb.Scene) -> Scene:
    """The `Scene` of a message, checked (InvalidInputError at its path: `shapes[3].fill`)."""
    shapes = []
    for i, shape in enumerate(message.shapes):
        kind = KIND_NAMES.get(shape.kind)
        if kind is None:
            raise InvalidInputError(f"unknown shape kind {shape.kind}", f"shapes[{i}].kind")
        shapes.append(
            shape_at(
                f"shapes[{i}]",
                kind=kind,
                points=tuple(shape.points),
                size=shape.size,
                text=shape.text,
                fill=shape.fill,
                stroke=shape.stroke,
                stroke_width=shape.stroke_width,
                opacity=shape.opacity,
                label=shape.label,
                track=tuple(shape.track),
                dash=tuple(shape.dash),
            )
        )
    view = message.view
    return Scene(
        view=(view.x, view.y, view.width, view.height),
        shapes=tuple(shapes),
        horizon=message.horizon,
        time_step=message.time_step,
        agent_size=message.agent_size,
    )

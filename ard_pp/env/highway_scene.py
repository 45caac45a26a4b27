"""Highway environments as scenes (`ard_pp.scene`): the road, its lanes and fences, the two other
cars (moving: each has a track), the cones and the ego car's start.

The plane is the one `highway_drawing` draws: scene x is the driving direction (the world's y),
left to right; scene y is the world's x, downwards = the driver's right, so the goal lane
(x = -0.13) is at the top. Units are the world's. Only `HighwayWorld.scene` and
`HighwayWorld.scene_positions` import this module.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ard_pp.env import highway
from ard_pp.errors import InvalidInputError
from ard_pp.scene import Scene, Shape

ROAD_FILL = "#e0e0e0"
EDGE_COLOUR = "#333333"
OTHER_CAR_COLOUR = "dimgray"
CONE_COLOUR = "darkorange"
FENCE_COLOUR = "firebrick"
# Margin (world units) around what the scene shows in the driving direction.
MARGIN = 0.3
HALF_HEIGHT = 0.3  # the view's half height across the road: the fences (0.26) and a margin


def _car(x: float, y: float, colour: str, label: str, fill: bool = True, track: tuple[float, ...] = ()) -> Shape:
    """A car (polygon) centred at world (x, y), heading along +y (scene x)."""
    half_length, half_width = highway.CAR_LENGTH / 2, highway.CAR_WIDTH / 2
    left, right, top, bottom = y - half_length, y + half_length, x - half_width, x + half_width
    return Shape(
        "polygon",
        (left, top, right, top, right, bottom, left, bottom),
        fill=colour if fill else "",
        stroke=colour,
        stroke_width=0.006,
        label=label,
        track=track,
    )


def _cone(x: float, y: float, label: str) -> Shape:
    """A cone (a triangle pointing in the driving direction) at world (x, y)."""
    return Shape("polygon", (y - 0.03, x - 0.025, y - 0.03, x + 0.025, y + 0.03, x), fill=CONE_COLOUR, label=label)


def _line(
    y: float, left: float, right: float, colour: str, width: float, label: str, dash: tuple[float, ...] = ()
) -> Shape:
    return Shape("polyline", (left, y, right, y), stroke=colour, stroke_width=width, label=label, dash=dash)


def highway_scene(task: ArrayLike, horizon: int = highway.HORIZON) -> Scene:
    """The scene of one highway environment `task` (6,) for trajectories of `horizon` steps."""
    task = np.asarray(task, dtype=np.float64).reshape(-1)
    if task.shape != (6,):
        raise InvalidInputError(f"a highway environment has 6 numbers, got {task.shape}")
    car_travel = highway.OTHER_CAR_SPEED * highway.DT
    # The view reaches at least as far as the ego car gets in the horizon at its start speed.
    ego_reach = highway.EGO_START[3] * highway.DT * horizon
    ends = [0.0, ego_reach, *task[:2], *(task[:2] + car_travel * horizon), task[3], task[5]]
    left, right = min(ends) - MARGIN, max(ends) + MARGIN
    low, high = highway.ROAD_EDGES
    goal = highway.LANE_CENTRES[highway.GOAL_LANE]
    # The other cars move at constant speed along the driving direction: scene offset (dx, 0) per step.
    track = tuple(float(v) for t in range(horizon + 1) for v in (car_travel * t, 0.0))
    shapes = [
        Shape("rect", (left, low, right - left, high - low), fill=ROAD_FILL, label="road"),
        *(_line(edge, left, right, EDGE_COLOUR, 0.008, "road edge") for edge in highway.ROAD_EDGES),
        *(
            _line(centre + highway.LANE_WIDTH / 2, left, right, "white", 0.006, "lane line", (0.06, 0.06))
            for centre in highway.LANE_CENTRES[:-1]
        ),
        *(_line(fence, left, right, FENCE_COLOUR, 0.005, "fence", (0.015, 0.015)) for fence in highway.FENCE_CENTRES),
        Shape("text", (left + 0.02, goal), size=0.035, text="goal lane", fill="#595959", label="goal lane"),
        _car(highway.OTHER_CAR_X[0], float(task[0]), OTHER_CAR_COLOUR, "car 0 (ego lane)", track=track),
        _car(highway.OTHER_CAR_X[1], float(task[1]), OTHER_CAR_COLOUR, "car 1 (goal lane)", track=track),
        _cone(float(task[2]), float(task[3]), "cone 0"),
        _cone(float(task[4]), float(task[5]), "cone 1"),
        _car(highway.EGO_START[0], highway.EGO_START[1], "black", "ego start", fill=False),
    ]
    return Scene(
        view=(left, -HALF_HEIGHT, right - left, 2 * HALF_HEIGHT),
        shapes=tuple(shapes),
        horizon=horizon,
        time_step=highway.DT,
        agent_size=highway.CAR_WIDTH,
    )


def highway_positions(states: ArrayLike) -> NDArray[np.float64]:
    """Scene positions (N, H + 1, 2) of ego states (N, H + 1, 4) (x, y, heading, speed): (y, x)."""
    states = np.asarray(states, dtype=np.float64)
    if states.ndim != 3 or states.shape[-1] != 4:
        raise InvalidInputError(f"highway states have shape (N, H + 1, 4), got {states.shape}")
    return np.ascontiguousarray(states[..., [1, 0]])

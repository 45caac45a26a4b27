"""Lavaland maps as scenes (`ard_pp.scene`): one square per cell coloured by its terrain, the start
marked. The plane is the grid's: x = column, y = row (downwards, as `lavaland_drawing` draws the
map), one unit per cell; a walk's positions are the centres of the cells it visits. Only
`LavalandWorld.scene` and `LavalandWorld.scene_positions` import this module.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ard_pp.env.lavaland import TERRAIN_COLOURS, TERRAINS
from ard_pp.errors import InvalidInputError
from ard_pp.scene import Scene, Shape

GRID_COLOUR = "#ffffff"


def lavaland_scene(task: ArrayLike, size: int, horizon: int) -> Scene:
    """The scene of map `task` (size² + 2,) for walks of `horizon` steps."""
    task = np.asarray(task, dtype=np.float64).reshape(-1)
    if task.shape != (size * size + 2,):
        raise InvalidInputError(f"a Lavaland map has {size * size + 2} numbers, got {task.shape}")
    codes = np.rint(task[: size * size]).astype(np.int64).reshape(size, size)
    start_row, start_col = (int(v) for v in np.rint(task[size * size :]))
    shapes = [
        Shape(
            "rect",
            (float(col), float(row), 1.0, 1.0),
            fill=TERRAIN_COLOURS[codes[row, col]],
            stroke=GRID_COLOUR,
            stroke_width=0.03,
            label=TERRAINS[codes[row, col]],
        )
        for row in range(size)
        for col in range(size)
    ]
    shapes.append(
        Shape(
            "circle",
            (start_col + 0.5, start_row + 0.5),
            size=0.3,
            fill="white",
            stroke="black",
            stroke_width=0.06,
            label="start",
        )
    )
    return Scene(view=(0.0, 0.0, float(size), float(size)), shapes=tuple(shapes), horizon=horizon, agent_size=0.5)


def lavaland_positions(states: ArrayLike) -> NDArray[np.float64]:
    """Scene positions (N, H + 1, 2) of walks' cells (N, H + 1, 2) (row, col): (col + ½, row + ½)."""
    states = np.asarray(states, dtype=np.float64)
    if states.ndim != 3 or states.shape[-1] != 2:
        raise InvalidInputError(f"Lavaland states have shape (N, H + 1, 2), got {states.shape}")
    return states[..., [1, 0]] + 0.5

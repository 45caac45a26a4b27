"""Pictures of highway environments with planned trajectories over them (matplotlib).

The road is drawn left to right in the driving direction (+y), with the driver's left (−x, the
goal lane) at the top. Other cars are drawn where they start, with faded copies where they are at
the end of the horizon; every trajectory is a line through the ego positions with the ego car
outlined at its final state. Only `HighwayWorld.draw` imports this module.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from matplotlib.patches import Polygon, Rectangle
from numpy.typing import NDArray

from ard_pp.env import highway

# The figure size that suits one road (width, height in inches).
FIGURE_SIZE = (11, 3.2)

TRAJECTORY_COLOURS = ("tab:blue", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:olive")


def _car(
    ax: Any, y: float, x: float, colour: str, alpha: float = 1.0, heading: float = np.pi / 2, fill: bool = True
) -> None:
    """Draw a car centred at world (x, y) with the given heading (radians from +x)."""
    length, width = highway.CAR_LENGTH, highway.CAR_WIDTH
    # Screen coordinates: (y, -x); heading pi/2 is along the screen's +horizontal.
    angle = heading - np.pi / 2
    corners = np.array(
        [[-length / 2, -width / 2], [length / 2, -width / 2], [length / 2, width / 2], [-length / 2, width / 2]]
    )
    rotation = np.array([[np.cos(angle), np.sin(angle)], [-np.sin(angle), np.cos(angle)]])
    screen = corners @ rotation.T + np.array([y, -x])
    ax.add_patch(
        Polygon(screen, closed=True, facecolor=colour if fill else "none", edgecolor=colour, alpha=alpha, lw=1.2)
    )


def _cone(ax: Any, x: float, y: float) -> None:
    ax.add_patch(
        Polygon([[y - 0.03, -x - 0.025], [y - 0.03, -x + 0.025], [y + 0.03, -x]], closed=True, color="darkorange")
    )


def draw_highway(ax: Any, task: NDArray[Any], trajectories: Mapping[str, NDArray[Any]]) -> Any:
    """Draw one highway environment and trajectories over it on a matplotlib axis.

    Args:
      ax: the axis to draw on.
      task: the environment (6,).
      trajectories: label -> states (H + 1, 4).

    Returns:
      the axis.
    """
    task = np.asarray(task, dtype=float)
    if task.shape != (6,):
        raise ValueError(f"task must have shape (6,), got {task.shape}")

    horizon_y = highway.OTHER_CAR_SPEED * highway.DT * highway.HORIZON
    ys = [0.0, *task[:2], *task[:2] + horizon_y, task[3], task[5]]
    for states in trajectories.values():
        ys.extend(np.asarray(states)[:, 1])
    y_low, y_high = min(ys) - 0.3, max(ys) + 0.3

    ax.add_patch(
        Rectangle((y_low, -highway.ROAD_EDGES[1]), y_high - y_low, 2 * highway.ROAD_EDGES[1], color="0.88", zorder=0)
    )
    for edge in highway.ROAD_EDGES:
        ax.axhline(-edge, color="0.2", lw=1.5)
    for centre in highway.LANE_CENTRES[:-1]:
        ax.axhline(-(centre + highway.LANE_WIDTH / 2), color="white", lw=1.2, ls=(0, (6, 6)))
    for fence in highway.FENCE_CENTRES:
        ax.axhline(-fence, color="firebrick", lw=1, ls=":")
    ax.text(y_low + 0.02, -highway.LANE_CENTRES[highway.GOAL_LANE], "goal lane", va="center", fontsize=7, color="0.35")

    for car, car_x in enumerate(highway.OTHER_CAR_X):
        _car(ax, task[car], car_x, "dimgray")
        _car(ax, task[car] + horizon_y, car_x, "dimgray", alpha=0.25)
    _cone(ax, task[2], task[3])
    _cone(ax, task[4], task[5])
    _car(ax, highway.EGO_START[1], highway.EGO_START[0], "black", fill=False)

    for (label, states), colour in zip(trajectories.items(), TRAJECTORY_COLOURS * 10):
        states = np.asarray(states)
        ax.plot(states[:, 1], -states[:, 0], "-o", color=colour, ms=2.5, lw=1.4, label=label)
        _car(ax, states[-1, 1], states[-1, 0], colour, alpha=0.9, heading=states[-1, 2], fill=False)

    ax.set_xlim(y_low, y_high)
    ax.set_ylim(-0.3, 0.3)
    ax.set_aspect("equal")
    ax.set_xlabel("y (driving direction)")
    ax.set_yticks([-c for c in highway.LANE_CENTRES], ["lane 0", "lane 1", "lane 2"])
    if trajectories:
        ax.legend(loc="upper right", fontsize=7, framealpha=0.8)
    return ax

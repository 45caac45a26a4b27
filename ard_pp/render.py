"""Pictures of one environment with planned trajectories over it, for any world that can draw.

A world draws itself (`World.draw(ax, task, trajectories)`, optional in the contract); this module
only makes the figure and the PNG. It uses `matplotlib.figure.Figure` directly and never touches
matplotlib's global backend, so importing it in a notebook leaves inline plots alone.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import ArrayLike, NDArray

from ard_pp.env.base import DEFAULT_FIGURE_SIZE, DrawingWorld, World, can_draw, figure_size_of

TRAJECTORY_COLOURS = ("tab:blue", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:olive")
__all__ = ["DEFAULT_FIGURE_SIZE", "TRAJECTORY_COLOURS", "draw_environment", "figure_size", "render_environment_png"]


def _world(world: World | None) -> DrawingWorld:
    if world is None:
        from ard_pp.env import default_world

        world = default_world()
    if can_draw(world):
        return world
    raise ValueError(f"world {world.name!r} cannot draw environments (it has no draw method)")


def figure_size(world: World) -> tuple[float, float]:
    """The world's preferred size (inches) of one environment's picture (`figure_size_of`)."""
    return figure_size_of(world)


def draw_environment(
    task: ArrayLike,
    trajectories: Mapping[str, NDArray[Any]] | Sequence[NDArray[Any]] = (),
    ax: Any = None,
    title: str | None = None,
    world: World | None = None,
) -> Any:
    """Draw one environment and trajectories over it on a matplotlib axis.

    Args:
      task: the environment (task_dim,).
      trajectories: label -> visited states (H + 1, state_dim), or a list of states arrays.
      ax: the axis to draw on; a new figure when None.
      title: an optional title.
      world: the world (the default world when None).

    Returns:
      the axis.
    """
    world = _world(world)
    if not isinstance(trajectories, Mapping):
        trajectories = {f"trajectory {i}": states for i, states in enumerate(trajectories)}
    if ax is None:
        ax = Figure(figsize=figure_size(world)).subplots()
    world.draw(ax, np.asarray(task), trajectories)
    if title:
        ax.set_title(title, fontsize=9)
    return ax


def render_environment_png(
    task: ArrayLike,
    trajectories: Mapping[str, NDArray[Any]] | Sequence[NDArray[Any]] = (),
    title: str | None = None,
    path: str | None = None,
    world: World | None = None,
) -> bytes:
    """Render an environment with trajectories to PNG bytes (also written to `path` when given)."""
    world = _world(world)
    figure = Figure(figsize=figure_size(world))
    draw_environment(task, trajectories, ax=figure.subplots(), title=title, world=world)
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=110)
    data = buffer.getvalue()
    if path is not None:
        with open(path, "wb") as handle:
            handle.write(data)
    return data

"""Pictures of Lavaland maps with walks over them (matplotlib). Only `LavalandWorld.draw` imports this."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from matplotlib.colors import ListedColormap
from matplotlib.patches import Patch
from numpy.typing import NDArray

from ard_pp.env.lavaland import TERRAIN_COLOURS, TERRAINS

PATH_COLOURS = ("tab:blue", "black", "tab:purple", "tab:cyan", "tab:brown", "tab:pink", "tab:olive")


def draw_lavaland(ax: Any, task: NDArray[Any], trajectories: Mapping[str, NDArray[Any]], size: int) -> Any:
    """Draw one map and walks on `ax`.

    Args:
      ax: the axis to draw on.
      task: the map (size² + 2,).
      trajectories: label -> visited cells (H + 1, 2) as (row, col), start first.
      size: the grid's side.

    Returns:
      the axis.
    """
    task = np.asarray(task, dtype=float)
    if task.shape != (size * size + 2,):
        raise ValueError(f"a Lavaland map has {size * size + 2} numbers, got shape {task.shape}")
    codes = np.rint(task[: size * size]).astype(int).reshape(size, size)
    start = np.rint(task[size * size :]).astype(int)
    ax.imshow(codes, cmap=ListedColormap(TERRAIN_COLOURS), vmin=-0.5, vmax=3.5, origin="upper")
    ax.set_xticks(np.arange(-0.5, size, 1), minor=True)
    ax.set_yticks(np.arange(-0.5, size, 1), minor=True)
    ax.grid(which="minor", color="white", lw=0.6, alpha=0.6)
    ax.tick_params(which="both", length=0, labelsize=7)
    ax.plot(start[1], start[0], "o", ms=11, mfc="white", mec="black", mew=1.5, zorder=3)
    target = np.argwhere(codes == 3)
    if len(target):
        ax.plot(target[0][1], target[0][0], "*", ms=14, color="black", zorder=3)
    # Paths that share cells are offset a little so that each stays visible.
    offsets = np.linspace(-0.18, 0.18, max(len(trajectories), 1)) if len(trajectories) > 1 else [0.0]
    handles = []
    for (label, cells), colour, offset in zip(trajectories.items(), PATH_COLOURS * 10, offsets):
        cells = np.asarray(cells, dtype=float)
        (line,) = ax.plot(cells[:, 1] + offset, cells[:, 0] + offset, "-o", color=colour, lw=2, ms=3, label=label)
        handles.append(line)
    handles += [Patch(color=c, label=t) for c, t in zip(TERRAIN_COLOURS, TERRAINS)]
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.04), ncol=3, fontsize=7, frameon=False)
    ax.set_xlim(-0.5, size - 0.5)
    ax.set_ylim(size - 0.5, -0.5)
    return ax

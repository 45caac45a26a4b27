"""Checks of user-supplied arrays, done once at the library's entry points.

Every check raises a ValueError that names the argument and what is wrong with it, so a bad
request never turns into a silent NaN deep inside a jitted function.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:  # the world contract imports JAX; these checks need only NumPy
    from ard_pp.env.base import World


def as_finite_matrix(name: str, value: Any, num_columns: int, column_label: str) -> NDArray[np.float32]:
    """`value` as a float32 (N, num_columns) array; a single row (num_columns,) is promoted.

    Raises:
      ValueError: on a wrong shape, an empty batch, or non-finite entries.
    """
    try:
        array = np.asarray(value, dtype=np.float32)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name} must be numeric, got {type(value).__name__}: {error}") from None
    if array.ndim == 1:
        array = array[None, :]
    if array.ndim != 2 or array.shape[1] != num_columns:
        raise ValueError(
            f"{name} must have shape (batch, {num_columns}) with one column per {column_label}, "
            f"got shape {np.shape(value)}"
        )
    if array.shape[0] == 0:
        raise ValueError(f"{name} is empty: need at least one row")
    bad = ~np.isfinite(array)
    if bad.any():
        row, column = np.argwhere(bad)[0]
        raise ValueError(f"{name} has {int(bad.sum())} non-finite value(s), first at row {row}, column {column}")
    return array


def check_tasks(world: World, tasks: Any, name: str = "tasks") -> NDArray[np.float32]:
    """Tasks as float32 (B, task_dim), finite, and valid environments of `world` (`World.check_tasks`)."""
    array = as_finite_matrix(name, tasks, world.task_dim, "task field")
    world.check_tasks(array)
    return array


def check_weights(world: World, weights: Any) -> NDArray[np.float32]:
    """Reward weights as float32 (B, num_features), finite, one column per active feature."""
    return as_finite_matrix("weights", weights, len(world.features), f"feature {list(world.features)}")


def check_controls(world: World, controls: Any, num_rows: int) -> NDArray[np.float32]:
    """Control sequences as float32 (num_rows, horizon, control_dim), finite."""
    array = np.asarray(controls, dtype=np.float32)
    if array.ndim == 2:
        array = array[None]
    expected = (num_rows, world.horizon, world.control_dim)
    if array.shape != expected:
        raise ValueError(f"controls must have shape {expected}, got {np.shape(controls)}")
    if not np.isfinite(array).all():
        raise ValueError(f"controls have {int((~np.isfinite(array)).sum())} non-finite value(s)")
    return array


def check_same_batch(**arrays: NDArray[Any]) -> int:
    """The common leading size of the given arrays; ValueError naming them if they differ."""
    sizes: dict[str, int] = {name: array.shape[0] for name, array in arrays.items()}
    if len(set(sizes.values())) != 1:
        raise ValueError(f"batch sizes differ: {sizes}")
    return next(iter(sizes.values()))


def weights_by_name(world: World, weights: dict[str, float]) -> NDArray[np.float32]:
    """A feature→weight mapping as a (num_features,) vector in the world's feature order."""
    unknown = sorted(set(weights) - set(world.features))
    if unknown:
        shown = [name[:64] for name in unknown[:10]]  # a request's names are echoed, never whole
        raise ValueError(f"unknown feature(s) {shown}; this world's features are {list(world.features)}")
    missing = [f for f in world.features if f not in weights]
    if missing:
        raise ValueError(f"missing weight(s) for feature(s) {missing}")
    return np.array([weights[f] for f in world.features], dtype=np.float32)

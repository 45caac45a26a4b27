"""Worlds: the environments reward weights are designed for, found by name.

A world is any object that follows the contract in `ard_pp.env.base` (docs/worlds.md). Worlds are
registered as Python entry points in the group `ard_pp.worlds`: the built-in `highway` (the paper's
highway merge, MPC planning) and `lavaland` (IRD's gridworld, exact dynamic programming) register
there exactly as a user's own package does:

    [project.entry-points."ard_pp.worlds"]
    my-robot = "my_package.world:MyRobotWorld"

An entry point names a callable that takes `features=` (a tuple of feature names, or nothing for
the world's defaults) and returns a world. Nothing is imported until a world is asked for.
"""

from __future__ import annotations

from collections.abc import Callable
from importlib.metadata import EntryPoint, entry_points
from typing import TYPE_CHECKING

from ard_pp.env.base import (
    DynamicsWorld,
    World,
    batched_feature_sums,
    can_draw,
    can_rescore,
    describe,
    difficulty_of,
    rollout,
    rollout_reward,
    summed_features,
    true_weight_vector,
    violation_counts,
)
from ard_pp.names import DEFAULT_WORLD, ENTRY_POINT_GROUP  # noqa: E402

if TYPE_CHECKING:
    from ard_pp.env.highway import HighwayWorld


def installed_worlds() -> dict[str, EntryPoint]:
    """name -> entry point of every installed world (built-ins included), sorted by name."""
    found = {point.name: point for point in entry_points(group=ENTRY_POINT_GROUP)}
    return dict(sorted(found.items()))


def world_factory(name: str) -> Callable[..., World]:
    """The factory registered under `name`.

    Raises:
      ValueError: no installed world has that name (the message lists the installed ones).
    """
    worlds = installed_worlds()
    if name not in worlds:
        shown = name if len(name) <= 80 else name[:77] + "..."
        raise ValueError(f"unknown world {shown!r}; installed worlds: {sorted(worlds)}")
    try:
        factory: Callable[..., World] = worlds[name].load()  # a plug-in's object: checked by make_world
    except Exception as error:  # a broken plug-in must say which one
        raise ValueError(f"world {name!r} is installed but failed to load ({worlds[name].value}): {error}") from error
    return factory


def make_world(name: str = DEFAULT_WORLD, features: tuple[str, ...] | list[str] | None = None) -> World:
    """A world by name, optionally with a chosen, ordered set of active features.

    Raises:
      ValueError: unknown world, or features the world does not have.
    """
    factory = world_factory(name)
    world = factory() if not features else factory(features=tuple(features))
    if not isinstance(world, World):
        raise ValueError(f"world {name!r} does not follow the ard_pp world contract (ard_pp.env.base.World)")
    return world


def default_world() -> World:
    """The default world with its default features."""
    return make_world(DEFAULT_WORLD)


def __getattr__(name: str) -> type[HighwayWorld]:
    # Backwards-compatible lazy export; importing the highway module here eagerly would make
    # `ard_pp.env` import the MPC planner, which itself imports `ard_pp.env.base`.
    if name == "HighwayWorld":
        from ard_pp.env.highway import HighwayWorld

        return HighwayWorld
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "DEFAULT_WORLD",
    "ENTRY_POINT_GROUP",
    "DynamicsWorld",
    "World",
    "batched_feature_sums",
    "can_draw",
    "can_rescore",
    "default_world",
    "describe",
    "difficulty_of",
    "installed_worlds",
    "make_world",
    "rollout",
    "rollout_reward",
    "summed_features",
    "true_weight_vector",
    "violation_counts",
    "world_factory",
]

"""Worlds: the environments reward weights are designed for, found by name.

A world is any object that follows the contract in `ard_pp.env.base` (docs/worlds.md). Worlds are
registered as Python entry points in the group `ard_pp.worlds`: the built-in `highway` (the paper's
highway merge, MPC planning) and `lavaland` (IRD's gridworld, exact dynamic programming) register
there exactly as a user's own package does:

    [project.entry-points."ard_pp.worlds"]
    my-robot = "my_package.world:MyRobotWorld"

An entry point names a factory (`WorldFactory`): a callable that takes `features=` (a tuple of
feature names, or nothing for the world's defaults) and returns a world whose `name` is the entry
point's name (`make_world` refuses one that names itself otherwise: the name is how `ard worlds`,
`CreateSession` and stored sessions find the world again). Nothing is imported until a world is
asked for. The contract a world author meets is in docs/worlds.md.
"""

from __future__ import annotations

from importlib.metadata import EntryPoint, entry_points
from typing import TYPE_CHECKING

from ard_pp.env.base import (
    DEFAULT_FIGURE_SIZE,
    DynamicsWorld,
    Planner,
    World,
    WorldFactory,
    batched_feature_sums,
    blind_spot_of,
    can_draw,
    can_rescore,
    describe,
    difficulty_of,
    figure_size_of,
    has_control_guesses,
    has_scene,
    has_true_weights,
    plans_batches,
    plans_products,
    renders_itself,
    rollout,
    rollout_reward,
    summed_features,
    supports_difficulty,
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


def world_factory(name: str) -> WorldFactory:
    """The factory registered under `name`.

    Raises:
      ValueError: no installed world has that name (the message lists the installed ones).
    """
    worlds = installed_worlds()
    if name not in worlds:
        shown = name if len(name) <= 80 else name[:77] + "..."
        raise ValueError(f"unknown world {shown!r}; installed worlds: {sorted(worlds)}")
    try:
        factory: WorldFactory = worlds[name].load()  # a plug-in's object: checked by make_world
    except Exception as error:  # a broken plug-in must say which one
        raise ValueError(f"world {name!r} is installed but failed to load ({worlds[name].value}): {error}") from error
    return factory


def make_world(name: str = DEFAULT_WORLD, features: tuple[str, ...] | list[str] | None = None) -> World:
    """A world by name, optionally with a chosen, ordered set of active features.

    Raises:
      ValueError: unknown world, features the world does not have, or a plug-in that breaks the
        contract (not a `World`, or a `World.name` other than its entry point's name).
    """
    factory = world_factory(name)
    world = factory() if not features else factory(features=tuple(features))
    if not isinstance(world, World):
        raise ValueError(f"world {name!r} does not follow the ard_pp world contract (ard_pp.env.base.World)")
    if world.name != name:
        point = installed_worlds()[name].value
        raise ValueError(
            f"world {name!r} ({point}) names itself {world.name!r}: a world's name must be the name it is "
            f"registered under in the entry-point group {ENTRY_POINT_GROUP!r} (it is how sessions find it "
            f"again); register it as {world.name!r} or give it name={name!r}"
        )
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
    "DEFAULT_FIGURE_SIZE",
    "DEFAULT_WORLD",
    "ENTRY_POINT_GROUP",
    "DynamicsWorld",
    "Planner",
    "World",
    "WorldFactory",
    "batched_feature_sums",
    "blind_spot_of",
    "can_draw",
    "can_rescore",
    "default_world",
    "describe",
    "difficulty_of",
    "figure_size_of",
    "has_control_guesses",
    "has_scene",
    "has_true_weights",
    "installed_worlds",
    "make_world",
    "plans_batches",
    "plans_products",
    "renders_itself",
    "rollout",
    "rollout_reward",
    "summed_features",
    "supports_difficulty",
    "true_weight_vector",
    "violation_counts",
    "world_factory",
]

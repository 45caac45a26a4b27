"""Worlds: the environments reward weights are designed for.

`World` is the protocol a world implements; `highway` is the paper's highway merge world.
"""

from ard_pp.env.base import World, batched_feature_sums, rollout, rollout_reward, summed_features, violation_counts
from ard_pp.env.highway import HighwayWorld

WORLDS = {"highway": HighwayWorld}


def make_world(name: str = "highway", features: tuple[str, ...] | None = None) -> World:
    """A world by name, optionally with a chosen set of active features."""
    if name not in WORLDS:
        raise ValueError(f"unknown world {name!r}; known: {sorted(WORLDS)}")
    return WORLDS[name]() if features is None else WORLDS[name](features=tuple(features))


__all__ = [
    "WORLDS",
    "HighwayWorld",
    "World",
    "batched_feature_sums",
    "make_world",
    "rollout",
    "rollout_reward",
    "summed_features",
    "violation_counts",
]

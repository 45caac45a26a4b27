"""Checks of a request against its session's world, made before any planning (InvalidArgument)."""

from __future__ import annotations

import numpy as np

from ard_pp.env import World
from ard_pp.validation import check_tasks, weights_by_name
from ard_pp_service.errors import InvalidArgument, invalid_input
from ard_pp_service.schemas import ProposeSpec, UpdateSpec


def check_update(world: World, spec: UpdateSpec) -> None:
    """InvalidArgument unless the proxy and environments fit the session's world (after add_feature)."""
    with invalid_input():
        if spec.add_feature:
            if len(spec.add_feature) > 100:
                raise InvalidArgument(f"feature names have at most 100 characters, got {len(spec.add_feature)}")
            world = world.with_feature(spec.add_feature)
        weights_by_name(world, spec.proxy)
        check_tasks(world, np.array(spec.tasks, np.float32), "environments")


def check_proposal(world: World, spec: ProposeSpec) -> None:
    """InvalidArgument where the session's world cannot serve the proposal asked for."""
    if spec.acquisition == "difficult" and not callable(getattr(world, "difficulty", None)):
        raise InvalidArgument(
            f"world {world.name!r} has no difficulty score, so 'difficult' is not available on it; "
            "use max_info, random or violations"
        )
    with invalid_input():
        available = len(world.devel_tasks())
    if spec.num_candidates > available:
        raise InvalidArgument(f"num_candidates={spec.num_candidates} exceeds the world's {available} candidates")

"""Checks of a request against its session's world, made before any planning (InvalidArgument at
the request's field path)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from ard_pp.env import World, supports_difficulty
from ard_pp_service.errors import InvalidArgument, echo, key_path
from ard_pp_service.schemas import EvaluateSpec, LabelledWeights, ProposeSpec, UpdateSpec, check_environments


def check_weights(world: World, weights: Mapping[str, float], field: str) -> None:
    """InvalidArgument (at `field["key"]`) unless `weights` has exactly the world's active features."""
    active = set(world.features)
    for key in sorted(weights):
        if key in active:
            continue
        if key in world.extra_features:
            raise InvalidArgument(
                f"feature {echo(key)} is not active in this session; add it first (UpdateBelief.add_feature)",
                key_path(field, key),
            )
        raise InvalidArgument(
            f"unknown feature {echo(key)}; the active features are {list(world.features)}", key_path(field, key)
        )
    missing = [f for f in world.features if f not in weights]
    if missing:
        raise InvalidArgument(f"missing weight(s) for feature(s) {missing}", key_path(field, missing[0]))


def check_update(world: World, spec: UpdateSpec) -> None:
    """InvalidArgument unless the proxy and environments fit the session's world (after add_feature)."""
    if spec.add_feature:
        try:
            world = world.with_feature(spec.add_feature)
        except ValueError as error:  # unknown, or already active: the world says which
            raise InvalidArgument.at("add_feature", error) from error
    check_weights(world, spec.proxy, "proxy")
    paths = [f"environments[{i}].environment.task" for i in range(len(spec.tasks))]
    check_environments(world, spec.tasks, paths, "environments")


def check_proposal(world: World, spec: ProposeSpec) -> None:
    """InvalidArgument where the session's world cannot serve the proposal asked for."""
    if spec.acquisition == "difficult" and not supports_difficulty(world):
        raise InvalidArgument(
            f"world {world.name!r} has no difficulty score, so 'difficult' is not available on it; "
            "use max_info, random or violations",
            "acquisition",
        )
    available = len(world.devel_tasks())
    if spec.num_candidates > available:
        raise InvalidArgument(
            f"num_candidates={spec.num_candidates} exceeds the world's {available} candidates", "num_candidates"
        )


def check_evaluate(world: World, spec: EvaluateSpec) -> None:
    """InvalidArgument unless every weight set and environment fits the session's world."""
    for i, (_, weights) in enumerate(spec.weights):
        check_weights(world, weights, f"weights[{i}].weights")
    paths = [f"environments[{i}].task" for i in range(len(spec.tasks))]
    check_environments(world, spec.tasks, paths, "environments")


def check_render(world: World, task: Sequence[float], task_field: str, weights: Sequence[LabelledWeights]) -> None:
    """InvalidArgument unless the environment (at `task_field`) and every weight set fit `world`."""
    check_environments(world, [task], [task_field], "environment")
    for i, (_, values) in enumerate(weights):
        check_weights(world, values, f"weights[{i}].weights")

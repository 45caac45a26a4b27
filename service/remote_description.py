"""What a remote world says it is: a validated DescribeWorld reply, and its environment sets fetched
page by page (GetEnvironments) and checked.

Environments travel as doubles and are kept as float32 (the library plans in float32): see
"Float precision" in docs/remote-worlds.md. A set keeps the SHA-256 of the doubles the world sent,
so a world that comes back after a restart can be compared with the one that left, to the bit.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ard_pp_service.ard.v1 import world_pb2 as wpb
from ard_pp_service.remote_calls import WorldReplyError

PAGE_SIZE = 2000  # environments asked for per GetEnvironments call
SETS = {
    "initial": wpb.ENVIRONMENT_SET_INITIAL,
    "candidate": wpb.ENVIRONMENT_SET_CANDIDATE,
    "deploy": wpb.ENVIRONMENT_SET_DEPLOY,
}


@dataclass(frozen=True)
class WorldDescription:
    """A validated DescribeWorld reply (equal replies give equal values)."""

    name: str
    features: tuple[str, ...]
    extra_features: tuple[str, ...]
    environment_fields: tuple[str, ...]
    violation_names: tuple[str, ...]
    set_sizes: tuple[tuple[str, int], ...]
    reward_min: float
    true_weights: tuple[tuple[str, float], ...] | None
    has_difficulty: bool
    can_render: bool
    has_scene: bool = False

    @property
    def all_features(self) -> tuple[str, ...]:
        return self.features + self.extra_features


@dataclass(frozen=True)
class EnvironmentSet:
    """One of a world's sets as the service holds it.

    Attributes:
      tasks: the environments (N, D) float32, each the nearest float32 of the world's doubles.
      difficulty: the world's difficulty of each (N,), for the candidate set of a world that has it.
      digest: SHA-256 of the doubles (and difficulty scores) as the world sent them.
    """

    tasks: NDArray[np.float32]
    difficulty: NDArray[np.float64] | None
    digest: str


def _distinct(label: str, given: Iterable[str], allow_empty: bool = False) -> tuple[str, ...]:
    names = tuple(given)
    if not names and not allow_empty:
        raise WorldReplyError(f"DescribeWorld gave no {label}")
    if len(set(names)) != len(names) or any(not n or len(n) > 200 for n in names):
        raise WorldReplyError(f"DescribeWorld's {label} must be distinct, non-empty names, got {list(names)[:20]}")
    return names


def describe_reply(reply: wpb.DescribeWorldResponse) -> WorldDescription:
    """Validate a DescribeWorld reply (WorldReplyError naming the problem)."""
    features = _distinct("features", reply.features)
    extra = _distinct("extra features", reply.extra_features, allow_empty=True)
    if set(features) & set(extra):
        both = sorted(set(features) & set(extra))
        raise WorldReplyError(f"DescribeWorld lists {both} as both features and extra features")
    fields = _distinct("environment fields", reply.environment_fields)
    violations = _distinct("violation names", reply.violation_names, allow_empty=True)
    sizes = {
        "initial": reply.num_initial_environments,
        "candidate": reply.num_candidate_environments,
        "deploy": reply.num_deploy_environments,
    }
    if sizes["initial"] < 1 or sizes["candidate"] < 1:
        raise WorldReplyError(f"a world needs initial and candidate environments, got {sizes}")
    if not math.isfinite(reply.reward_min):
        raise WorldReplyError(f"DescribeWorld's reward_min must be finite, got {reply.reward_min}")
    true_weights = dict(reply.true_weights)
    unknown = sorted(set(true_weights) - set(features) - set(extra))
    if unknown:
        raise WorldReplyError(f"DescribeWorld's true_weights name unknown feature(s) {unknown}")
    if not all(math.isfinite(v) for v in true_weights.values()):
        raise WorldReplyError("DescribeWorld's true_weights must be finite")
    return WorldDescription(
        name=reply.name or "remote",
        features=features,
        extra_features=extra,
        environment_fields=fields,
        violation_names=violations,
        set_sizes=tuple(sizes.items()),
        reward_min=float(reply.reward_min),
        true_weights=tuple(sorted(true_weights.items())) if true_weights else None,
        has_difficulty=reply.has_difficulty,
        can_render=reply.can_render,
        has_scene=reply.has_scene,
    )


def fetch_set(
    endpoint: str,
    name: str,
    description: WorldDescription,
    get_page: Callable[[wpb.GetEnvironmentsRequest], wpb.GetEnvironmentsResponse],
) -> EnvironmentSet:
    """The world's set `name`, page by page (PAGE_SIZE at a time), every page checked.

    Raises:
      WorldReplyError: a page at the wrong offset, of the wrong length, or with non-finite numbers.
    """
    size = dict(description.set_sizes)[name]
    width = len(description.environment_fields)
    with_difficulty = name == "candidate" and description.has_difficulty
    rows: list[NDArray[np.float64]] = []
    scores: list[NDArray[np.float64]] = []
    where = f"world endpoint {endpoint}"
    offset = 0
    while offset < size:
        page = get_page(wpb.GetEnvironmentsRequest(environment_set=SETS[name], offset=offset, limit=PAGE_SIZE))
        if page.offset != offset or not 1 <= page.count <= size - offset or len(page.values) != page.count * width:
            raise WorldReplyError(
                f"{where} sent a malformed page of its {name} set at offset {offset} "
                f"(offset {page.offset}, count {page.count}, {len(page.values)} values for {width} fields)"
            )
        values = np.asarray(page.values, dtype=np.float64).reshape(page.count, width)
        if not np.isfinite(values).all():
            raise WorldReplyError(f"{where} sent non-finite {name} environments")
        rows.append(values)
        if with_difficulty:
            if len(page.difficulty) != page.count or not np.isfinite(page.difficulty).all():
                raise WorldReplyError(f"{where} sent malformed difficulty scores")
            scores.append(np.asarray(page.difficulty, np.float64))
        offset += page.count
    exact = np.concatenate(rows)
    digest = hashlib.sha256(exact.tobytes())
    difficulty = np.concatenate(scores) if scores else None
    if difficulty is not None:
        digest.update(difficulty.tobytes())
    return EnvironmentSet(exact.astype(np.float32), difficulty, digest.hexdigest())

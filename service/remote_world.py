"""A world served by someone else: the `World` contract over the ard.v1 WorldService (world.proto).

`RemoteWorld` plans by calling a WorldService endpoint; the work is split over small modules, one
job each: `remote_settings` (endpoint names, the `WorldCallPolicy` of timeouts and retries),
`remote_calls` (the errors, the caller's deadline, the retry loop), `remote_description`
(DescribeWorld and the environment sets, validated), `remote_connection` (one channel per
endpoint, its cached sets, and the check that the world is still the one described) and
`remote_plan` (Plan requests and their streamed replies). Public names stay importable from here.

A remote world's "trajectory" is what the service can know of it: the feature sums over *all* of
the world's features (active and extra). They are kept as the plan's controls (B, 1, n_all), so
that feature augmentation can re-score old proxies without replanning them. The world is asked for
every feature's sum, with weight 0 on the features this world does not use (docs/remote-worlds.md).

Every error raised here is the library's: `ard_pp.errors.InvalidInputError` for bad input (the
world answered INVALID_ARGUMENT, an environment of the wrong length) and `WorldError` (its
subclasses `WorldUnavailable`, `WorldDeadlineExceeded`, `WorldReplyError`) for a world that is down,
slow, or answers against the contract.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, TypedDict, Unpack

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ard_pp.env.base import SelfRenderingWorld, World, check_feature_names, renders_itself
from ard_pp.errors import InvalidInputError, WorldError
from ard_pp.scene import Scene
from ard_pp_service.ard.v1 import world_pb2 as wpb
from ard_pp_service.remote_calls import (
    WorldDeadlineExceeded,
    WorldReplyError,
    WorldUnavailable,
    planning_deadline,
)
from ard_pp_service.remote_connection import WorldConnection
from ard_pp_service.remote_description import WorldDescription, describe_reply
from ard_pp_service.remote_plan import PlanJob, RemotePlanner, check_block, run_jobs
from ard_pp_service.remote_settings import SCHEME, WorldCallPolicy, endpoint_of, parse_endpoint
from ard_pp_service.scenes import scene_from_message

__all__ = [
    "SCHEME",
    "ConnectionOptions",
    "RemotePlanner",
    "RemoteWorld",
    "SelfRenderingWorld",
    "WorldCallPolicy",
    "WorldConnection",
    "WorldDeadlineExceeded",
    "WorldDescription",
    "WorldReplyError",
    "WorldUnavailable",
    "check_block",
    "describe_reply",
    "endpoint_of",
    "parse_endpoint",
    "planning_deadline",
    "renders_itself",
]

# A plan's outputs for B pairs: controls (B, 1, n_all), states (B, 1, 0) (with positions asked for:
# the scene positions (B, H + 1, 2)), feature sums Φ (B, F), violation counts (B, V) (the world
# contract's ChunkOutputs, as NumPy arrays).
PlanOutputs = tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32], NDArray[np.int32]]


class ConnectionOptions(TypedDict, total=False):
    """`WorldConnection`'s keyword options (`RemoteWorld.connect`)."""

    token: str | None
    root_certificates: bytes | None
    max_message_bytes: int
    policy: WorldCallPolicy | None


@dataclass(frozen=True)
class RemoteWorld:
    """A world behind a WorldService endpoint, with a chosen, ordered set of active features.

    Hashable (endpoint and features) so it can key caches; the connection is shared and not part
    of its identity.
    """

    endpoint: str
    features: tuple[str, ...]
    connection: WorldConnection = field(compare=False, hash=False, repr=False)
    planner: RemotePlanner = field(default=RemotePlanner(), compare=False, hash=False, repr=False)

    def __post_init__(self) -> None:
        known = self.description.all_features
        object.__setattr__(self, "features", check_feature_names(self.features, known))

    @classmethod
    def connect(
        cls, endpoint: str, features: Iterable[str] | None = None, **connection_options: Unpack[ConnectionOptions]
    ) -> RemoteWorld:
        """Dial `endpoint` ("host:port") and describe its world (WorldUnavailable if it does not answer)."""
        connection = WorldConnection(endpoint, **connection_options)
        return cls(endpoint, tuple(features or connection.description.features), connection)

    @property
    def description(self) -> WorldDescription:
        return self.connection.description

    # --- the contract's names and sizes ------------------------------------------------------------

    @property
    def name(self) -> str:
        return f"{SCHEME}{self.endpoint}"

    @property
    def extra_features(self) -> tuple[str, ...]:
        return tuple(f for f in self.description.all_features if f not in self.features)

    @property
    def violation_names(self) -> tuple[str, ...]:
        return self.description.violation_names

    @property
    def task_fields(self) -> tuple[str, ...]:
        return self.description.environment_fields

    @property
    def task_dim(self) -> int:
        return len(self.description.environment_fields)

    # A trajectory is known by its feature sums over all of the world's features (see the module doc).
    horizon = 1
    state_dim = 0

    @property
    def control_dim(self) -> int:
        return len(self.description.all_features)

    @property
    def default_planner(self) -> RemotePlanner:
        return self.planner

    @property
    def planner_presets(self) -> dict[str, RemotePlanner]:
        return {self.planner.name: self.planner}

    @property
    def true_weights(self) -> dict[str, float] | None:
        weights = self.description.true_weights
        return dict(weights) if weights is not None else None

    @property
    def reward_min(self) -> float:
        return self.description.reward_min

    def with_feature(self, name: str) -> RemoteWorld:
        if name in self.features:
            raise InvalidInputError(f"feature {name[:64]!r} is already active", field="add_feature")
        return replace(self, features=self.features + (name,))

    # --- environments ------------------------------------------------------------------------------

    def check_tasks(self, tasks: ArrayLike) -> None:
        """Shapes and finiteness only: what else makes an environment valid is the world's to say
        (it answers INVALID_ARGUMENT to Plan)."""
        array = np.asarray(tasks)
        if array.ndim != 2 or array.shape[1] != self.task_dim:
            raise InvalidInputError(
                f"environments of {self.name} have {self.task_dim} numbers, got shape {array.shape}",
                field="environments",
            )
        finite = np.isfinite(array.astype(np.float64)).all(axis=1)
        if not finite.all():
            row = int(np.argmin(finite))
            raise InvalidInputError(f"environment {row} has non-finite numbers", field=f"environments[{row}]")

    def initial_tasks(self) -> NDArray[np.float32]:
        return self.connection.environments("initial").copy()

    def devel_tasks(self) -> NDArray[np.float32]:
        return self.connection.environments("candidate")

    def deploy_tasks(self) -> NDArray[np.float32]:
        if dict(self.description.set_sizes)["deploy"] < 1:
            raise WorldError(f"world {self.name} has no deploy environments: it cannot be evaluated")
        return self.connection.environments("deploy")

    @property
    def difficulty(self) -> Callable[[np.ndarray], NDArray[np.float64]] | None:
        """The world's difficulty of candidates (None where the world has none: no `difficult` baseline)."""
        return self.connection.difficulty_of if self.description.has_difficulty else None

    # --- planning ----------------------------------------------------------------------------------

    def plan_chunk(self, planner: RemotePlanner | None, weights: ArrayLike, tasks: ArrayLike) -> PlanOutputs:
        """The contract's fixed-size batch (any size works: a remote world plans whole batches)."""
        return self.plan_batch(planner, weights, tasks)

    def plan_batch(
        self,
        planner: RemotePlanner | None,
        weights: ArrayLike,
        tasks: ArrayLike,
        progress: Callable[[int, int], None] | None = None,
    ) -> PlanOutputs:
        """Plan (weights (B, F), tasks (B, D)) pairs: controls (B, 1, n_all), states (B, 1, 0), Φ, counts."""
        weights, tasks = np.asarray(weights, np.float64), np.asarray(tasks, np.float32)
        size = (planner or self.planner).max_pairs_per_request
        all_weights = self._all_feature_weights(weights)
        blocks = [(start, min(start + size, len(tasks))) for start in range(0, len(tasks), size)]
        include_positions = self._positions_asked(planner)

        def request(start: int, stop: int) -> wpb.PlanRequest:
            return wpb.PlanRequest(
                features=self.description.all_features,
                weights=all_weights[start:stop].ravel(),
                environments=self.connection.environment_source(tasks[start:stop]),
                layout=wpb.PLAN_LAYOUT_PAIRS,
                include_positions=include_positions,
            )

        jobs: list[PlanJob] = [(request, b, b[1] - b[0]) for b in blocks]
        return self._outputs(*self._run(planner, jobs, len(tasks), progress))

    def plan_product(
        self,
        planner: RemotePlanner | None,
        weights: ArrayLike,
        tasks: ArrayLike,
        progress: Callable[[int, int], None] | None = None,
    ) -> PlanOutputs:
        """Plan every (weights p, environment c) of weights (P, F) x tasks (C, D); rows c * P + p."""
        weights, tasks = np.asarray(weights, np.float64), np.asarray(tasks, np.float32)
        num_weights = len(weights)
        per_request = max(1, (planner or self.planner).max_pairs_per_request // num_weights)
        all_weights = self._all_feature_weights(weights).ravel()
        blocks = [(start, min(start + per_request, len(tasks))) for start in range(0, len(tasks), per_request)]

        include_positions = self._positions_asked(planner)

        def request(start: int, stop: int) -> wpb.PlanRequest:
            return wpb.PlanRequest(
                features=self.description.all_features,
                weights=all_weights,
                environments=self.connection.environment_source(tasks[start:stop]),
                layout=wpb.PLAN_LAYOUT_PRODUCT,
                include_positions=include_positions,
            )

        jobs: list[PlanJob] = [(request, b, (b[1] - b[0]) * num_weights) for b in blocks]
        return self._outputs(*self._run(planner, jobs, len(tasks) * num_weights, progress))

    def _all_feature_weights(self, weights: NDArray[Any]) -> NDArray[np.float64]:
        # The world is asked for every feature's sum (feature augmentation re-scores from them), so
        # the weights are over all of its features: 0 on those this world does not use (world.proto).
        if not (np.isfinite(weights).all() and (weights >= 0).all()):
            raise InvalidInputError("weights must be finite and non-negative", field="weights")
        full = np.zeros((len(weights), len(self.description.all_features)))
        columns = [self.description.all_features.index(f) for f in self.features]
        full[:, columns] = weights
        return full

    def _run(
        self,
        planner: RemotePlanner | None,
        jobs: list[PlanJob],
        total_rows: int,
        progress: Callable[[int, int], None] | None,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64] | None]:
        num_violations = len(self.violation_names)
        return run_jobs(self.connection, planner or self.planner, jobs, total_rows, num_violations, progress)

    def _positions_asked(self, planner: RemotePlanner | None) -> bool:
        """Whether to ask for positions: the planner says so, and the world has a scene."""
        if not (planner or self.planner).include_positions:
            return False
        if not self.description.has_scene:
            raise WorldError(f"world {self.name} has no scene: its plans have no positions")
        return True

    def _outputs(self, sums: np.ndarray, counts: np.ndarray, positions: np.ndarray | None = None) -> PlanOutputs:
        columns = [self.description.all_features.index(f) for f in self.features]
        features = sums[:, columns].astype(np.float32)
        controls = sums.astype(np.float32)[:, None, :]
        states = np.zeros((len(sums), 1, 0), np.float32) if positions is None else positions.astype(np.float32)
        return controls, states, features, counts.astype(np.int32)

    def rescore(self, tasks: ArrayLike, controls: ArrayLike) -> NDArray[np.float32]:
        """Feature sums (B, F) of planned trajectories (their all-feature sums, kept as controls)."""
        controls = np.asarray(controls, np.float32)
        columns = [self.description.all_features.index(f) for f in self.features]
        sums: NDArray[np.float32] = controls[:, 0, columns]
        return sums

    # --- pictures ----------------------------------------------------------------------------------

    @property
    def can_render(self) -> bool:
        return self.description.can_render

    def render_png(self, task: ArrayLike, weights: list[tuple[str, Mapping[str, float]]], title: str = "") -> bytes:
        """The world's own picture of `task` with the behaviour of each labelled weight set."""
        request = wpb.RenderEnvironmentRequest(
            environment=np.asarray(task, np.float64).ravel(),
            weights=[wpb.LabelledWeights(weights=dict(w), label=label) for label, w in weights],
            title=title,
        )
        limit = self.connection.policy.render_timeout_s
        reply: wpb.RenderEnvironmentResponse = self.connection.call("RenderEnvironment", request, limit=limit)
        return reply.png

    # --- scenes (only where the world says has_scene) -------------------------------------------

    @property
    def scene(self) -> Callable[[ArrayLike], Scene] | None:
        """The world's scene of an environment (DescribeScene), or None where it has none."""
        return self._scene if self.description.has_scene else None

    @property
    def scene_positions(self) -> Callable[[ArrayLike], NDArray[np.float64]] | None:
        """Positions (N, H + 1, 2) of plans made with `RemotePlanner(include_positions=True)` (their
        states), or None where the world has no scene."""
        return self._scene_positions if self.description.has_scene else None

    def _scene(self, task: ArrayLike) -> Scene:
        request = wpb.DescribeSceneRequest(environment=np.asarray(task, np.float64).ravel())
        limit = self.connection.policy.render_timeout_s
        reply: wpb.DescribeSceneResponse = self.connection.call("DescribeScene", request, limit=limit)
        try:
            return scene_from_message(reply.scene)
        except InvalidInputError as error:
            raise WorldReplyError(f"world endpoint {self.endpoint} answered an invalid scene: {error}") from None

    def _scene_positions(self, states: ArrayLike) -> NDArray[np.float64]:
        positions = np.asarray(states, np.float64)
        if positions.ndim != 3 or positions.shape[-1] != 2:
            raise WorldError(
                f"plans of world {self.name} carry positions only when planned with include_positions, "
                f"got states of shape {positions.shape}"
            )
        return positions


if TYPE_CHECKING:  # a remote world follows the contract, with RemotePlanner as its planner type

    def _follows_the_contract(world: RemoteWorld) -> World[RemotePlanner]:
        return world

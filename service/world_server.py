"""`ard world serve`: any installed world as an ard.v1 WorldService (world.proto).

Started by `ard world serve` (`ard_pp_service.world_cli`). Planning can then live on another
machine (one with a GPU, say) than the RewardDesign service, which dials it as the world
"grpc://HOST:PORT" (`ard serve --allow-world-endpoint HOST:PORT`).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Iterator
from concurrent import futures
from functools import lru_cache

import grpc
import numpy as np
from grpc_health.v1 import health, health_pb2, health_pb2_grpc
from numpy.typing import NDArray

from ard_pp.env import World, can_draw, difficulty_of, has_scene, make_world, supports_difficulty
from ard_pp.plan import plan_product, plan_trajectories
from ard_pp_service.ard.v1 import world_pb2 as wpb
from ard_pp_service.ard.v1 import world_pb2_grpc
from ard_pp_service.auth import UNAUTHENTICATED_DETAILS, Authenticator
from ard_pp_service.scenes import scene_message

log = logging.getLogger(__name__)
SERVICE_NAME = wpb.DESCRIPTOR.services_by_name["WorldService"].full_name
MAX_PAGE = 5000
ROWS_PER_BLOCK = 8192  # rows per streamed PlanResponse: ~0.5 MB on Lavaland


class InvalidRequest(Exception):
    """A request the world cannot plan (INVALID_ARGUMENT)."""


class WorldServicer(world_pb2_grpc.WorldServiceServicer):
    """Serves one installed world; requests may choose any ordered subset of its features."""

    def __init__(self, world: World, tokens: list[str] | None = None) -> None:
        self.world = world
        self.all_features = tuple(world.features) + tuple(world.extra_features)
        self.auth = Authenticator(tokens or [])
        self._sets_lock = threading.Lock()

    @lru_cache(maxsize=16)  # noqa: B019 - one servicer per process; the worlds are small values
    def world_with(self, features: tuple[str, ...]) -> World:
        return make_world(self.world.name, features)

    def sets(self, environment_set: int) -> np.ndarray:
        with self._sets_lock:  # the first call generates the set
            if environment_set == wpb.ENVIRONMENT_SET_INITIAL:
                return self.world.initial_tasks()
            if environment_set == wpb.ENVIRONMENT_SET_CANDIDATE:
                return self.world.devel_tasks()
            if environment_set == wpb.ENVIRONMENT_SET_DEPLOY:
                return self.world.deploy_tasks()
        raise InvalidRequest(f"unknown environment set {environment_set}")

    def _authorise(self, context: grpc.ServicerContext) -> None:
        if self.auth.owner(context) is None:
            context.abort(grpc.StatusCode.UNAUTHENTICATED, UNAUTHENTICATED_DETAILS)

    def DescribeWorld(
        self, request: wpb.DescribeWorldRequest, context: grpc.ServicerContext
    ) -> wpb.DescribeWorldResponse:
        self._authorise(context)
        world = self.world
        true_weights = world.true_weights or {}
        return wpb.DescribeWorldResponse(
            name=world.name,
            features=world.features,
            extra_features=world.extra_features,
            environment_fields=world.task_fields,
            violation_names=world.violation_names,
            num_initial_environments=len(world.initial_tasks()),
            num_candidate_environments=len(world.devel_tasks()),
            num_deploy_environments=len(world.deploy_tasks()),
            reward_min=world.reward_min,
            true_weights=true_weights,
            has_difficulty=supports_difficulty(world),
            can_render=can_draw(world),
            has_scene=has_scene(world),
        )

    def GetEnvironments(
        self, request: wpb.GetEnvironmentsRequest, context: grpc.ServicerContext
    ) -> wpb.GetEnvironmentsResponse:
        self._authorise(context)
        try:
            tasks = self.sets(request.environment_set)
        except InvalidRequest as error:
            context.abort(grpc.StatusCode.INVALID_ARGUMENT, str(error))
        stop = min(len(tasks), request.offset + max(1, min(request.limit or MAX_PAGE, MAX_PAGE)))
        page = tasks[request.offset : stop]
        difficulty: list[float] | NDArray[np.float64] = []
        if request.environment_set == wpb.ENVIRONMENT_SET_CANDIDATE and supports_difficulty(self.world):
            difficulty = difficulty_of(self.world, page)
        return wpb.GetEnvironmentsResponse(
            offset=request.offset, count=len(page), values=page.ravel().astype(np.float64), difficulty=difficulty
        )

    def _environments(self, source: wpb.PlanEnvironments) -> np.ndarray:
        kind = source.WhichOneof("source")
        if kind == "values":
            values = np.asarray(source.values.values, np.float32)
            if len(values) % self.world.task_dim:
                raise InvalidRequest(f"{len(values)} environment values are not rows of {self.world.task_dim}")
            return values.reshape(-1, self.world.task_dim)
        if kind == "indices":
            tasks = self.sets(source.indices.environment_set)
            index = np.asarray(source.indices.indices, np.int64)
            if index.size and index.max() >= len(tasks):
                raise InvalidRequest(f"environment index {int(index.max())} is outside the set of {len(tasks)}")
            return tasks[index]
        raise InvalidRequest("the request names no environments")

    def _plan(self, request: wpb.PlanRequest) -> tuple[tuple[str, ...], np.ndarray, np.ndarray, np.ndarray | None]:
        features = tuple(request.features)
        unknown = [f for f in features if f not in self.all_features]
        if not features or unknown or len(set(features)) != len(features):
            raise InvalidRequest(f"features must be distinct names of {list(self.all_features)}, got {list(features)}")
        world = self.world_with(features)
        weights = np.asarray(request.weights, np.float64)
        if len(weights) % len(features) or not len(weights):
            raise InvalidRequest(f"{len(weights)} weights are not rows of {len(features)} features")
        # world.proto: finite and non-negative; 0 for a feature the session does not use.
        bad = ~(np.isfinite(weights) & (weights >= 0))
        if bad.any():
            index = int(np.argmax(bad))
            raise InvalidRequest(
                f"weights must be finite and non-negative, got {weights[index]} "
                f"(row {index // len(features)}, feature {features[index % len(features)]!r})"
            )
        if request.include_positions and not has_scene(world):
            raise InvalidRequest(f"world {world.name!r} has no scene: include_positions cannot be answered")
        weights = weights.astype(np.float32)
        weights = weights.reshape(-1, len(features))
        tasks = self._environments(request.environments)
        try:
            if request.layout == wpb.PLAN_LAYOUT_PAIRS:
                if len(tasks) != len(weights):
                    raise InvalidRequest(
                        f"pairs need as many environments as weights, got {len(tasks)} and {len(weights)}"
                    )
                result = plan_trajectories(weights, tasks, None, world)
            elif request.layout == wpb.PLAN_LAYOUT_PRODUCT:
                result = plan_product(weights, tasks, None, world)
            else:
                raise InvalidRequest("layout must be PLAN_LAYOUT_PAIRS or PLAN_LAYOUT_PRODUCT")
        except ValueError as error:  # the library's checks of weights and environments
            raise InvalidRequest(str(error)[:1000]) from None
        counts = np.stack([result.violations[name] for name in world.violation_names], axis=1)
        positions = world.scene_positions(result.states) if request.include_positions and has_scene(world) else None
        return features, result.features, counts, positions

    def Plan(self, request: wpb.PlanRequest, context: grpc.ServicerContext) -> Iterator[wpb.PlanResponse]:
        self._authorise(context)
        try:
            features, sums, counts, positions = self._plan(request)
        except InvalidRequest as error:
            context.abort(grpc.StatusCode.INVALID_ARGUMENT, str(error))
        # Positions are (H + 1) * 2 numbers a row where counts are a few: fewer rows per block.
        rows_per_block = ROWS_PER_BLOCK if positions is None else max(1, ROWS_PER_BLOCK // positions.shape[1])
        for start in range(0, len(sums), rows_per_block):
            stop = min(start + rows_per_block, len(sums))
            yield wpb.PlanResponse(
                first_row=start,
                num_rows=stop - start,
                features=features,
                feature_sums=sums[start:stop].ravel().astype(np.float64),
                violation_counts=counts[start:stop].ravel().astype(np.float64),
                positions=positions[start:stop].ravel() if positions is not None else [],
            )

    def RenderEnvironment(
        self, request: wpb.RenderEnvironmentRequest, context: grpc.ServicerContext
    ) -> wpb.RenderEnvironmentResponse:
        self._authorise(context)
        if not can_draw(self.world):
            context.abort(grpc.StatusCode.UNIMPLEMENTED, f"world {self.world.name!r} cannot draw")
        from ard_pp.render import render_environment_png
        from ard_pp.validation import check_tasks, weights_by_name

        try:
            task = check_tasks(self.world, np.asarray(request.environment, np.float32).reshape(1, -1), "environment")
            vectors = [weights_by_name(self.world, dict(w.weights)) for w in request.weights]
            trajectories: dict[str, np.ndarray] = {}
            if vectors:
                plans = plan_trajectories(np.array(vectors), np.repeat(task, len(vectors), 0), None, self.world)
                labels = [w.label or f"weights {i}" for i, w in enumerate(request.weights)]
                trajectories = dict(zip(labels, plans.states))
        except ValueError as error:
            context.abort(grpc.StatusCode.INVALID_ARGUMENT, str(error)[:1000])
        png = render_environment_png(task[0], trajectories, title=request.title or None, world=self.world)
        return wpb.RenderEnvironmentResponse(png=png)

    def DescribeScene(
        self, request: wpb.DescribeSceneRequest, context: grpc.ServicerContext
    ) -> wpb.DescribeSceneResponse:
        self._authorise(context)
        world = self.world
        if not has_scene(world):
            context.abort(grpc.StatusCode.UNIMPLEMENTED, f"world {world.name!r} has no scene")
            raise AssertionError("ServicerContext.abort returned")  # it raises (grpc has no NoReturn)
        from ard_pp.validation import check_tasks

        try:
            task = check_tasks(world, np.asarray(request.environment, np.float32).reshape(1, -1), "environment")
            scene = world.scene(task[0])
        except ValueError as error:
            context.abort(grpc.StatusCode.INVALID_ARGUMENT, str(error)[:1000])
        return wpb.DescribeSceneResponse(scene=scene_message(scene))


def build_world_server(
    servicer: WorldServicer,
    host: str,
    port: int,
    tls_cert: str | None = None,
    tls_key: str | None = None,
    workers: int = 4,
) -> tuple[grpc.Server, int]:
    """A gRPC server of `servicer` with health checking, not yet started; returns (server, bound port)."""
    options = [
        ("grpc.max_receive_message_length", 64 * 1024 * 1024),
        ("grpc.max_send_message_length", 64 * 1024 * 1024),
        ("grpc.so_reuseport", 0),
    ]
    server = grpc.server(futures.ThreadPoolExecutor(max_workers=workers), options=options)
    world_pb2_grpc.add_WorldServiceServicer_to_server(servicer, server)
    health_servicer = health.HealthServicer()
    health_pb2_grpc.add_HealthServicer_to_server(health_servicer, server)
    health_servicer.set(SERVICE_NAME, health_pb2.HealthCheckResponse.SERVING)
    health_servicer.set("", health_pb2.HealthCheckResponse.SERVING)
    address = f"{host}:{port}"
    if tls_cert and tls_key:
        with open(tls_key, "rb") as key, open(tls_cert, "rb") as cert:
            bound = server.add_secure_port(address, grpc.ssl_server_credentials([(key.read(), cert.read())]))
    else:
        bound = server.add_insecure_port(address)
    return server, bound

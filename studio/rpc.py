"""The studio's asynchronous gRPC client of the RewardDesignService, and its errors as HTTP errors.

Every call is a `grpc.aio` call on one channel, so a long proposal stream of one design never holds
up another design's plans (the service plans PlanTrajectories on its own pool). A failed call raises
`ServiceError`: the HTTP status the studio answers with (docs/studio-api.md), the service's message
and the field path of its BadRequest, translated to the studio's request body where it can be.
"""

from __future__ import annotations

import re
import uuid
from collections.abc import AsyncGenerator, Mapping, Sequence
from typing import cast

import grpc
from grpc_health.v1 import health_pb2, health_pb2_grpc

from ard_pp_service.ard.v1 import ard_pb2 as pb
from ard_pp_service.ard.v1 import ard_pb2_grpc, scene_pb2
from ard_pp_service.client import SERVICE_NAME, field_violations
from ard_pp_studio.errors import ApiError

# gRPC status -> the studio's HTTP status. UNAUTHENTICATED from the service means the studio's own
# service token is wrong: the service is unusable to the studio (503), not the caller's fault.
HTTP_STATUS = {
    grpc.StatusCode.INVALID_ARGUMENT: 400,
    grpc.StatusCode.OUT_OF_RANGE: 400,
    grpc.StatusCode.PERMISSION_DENIED: 403,
    grpc.StatusCode.NOT_FOUND: 404,
    grpc.StatusCode.ABORTED: 409,
    grpc.StatusCode.ALREADY_EXISTS: 409,
    grpc.StatusCode.FAILED_PRECONDITION: 412,
    grpc.StatusCode.RESOURCE_EXHAUSTED: 429,
    grpc.StatusCode.UNAUTHENTICATED: 503,
    grpc.StatusCode.UNAVAILABLE: 503,
    grpc.StatusCode.CANCELLED: 503,
    grpc.StatusCode.DEADLINE_EXCEEDED: 504,
}

# The service's field paths: names, [i] for list elements, ["key"] for map entries.
_PATH_TOKEN = re.compile(r'\.?([A-Za-z_][A-Za-z0-9_]*)|\[(\d+)\]|\["((?:[^"\\]|\\.)*)"\]')


class ServiceError(ApiError):
    """A refused or failed service call, as the studio answers it (`code`: the gRPC status's name)."""

    def __init__(self, status: int, message: str, field: str | None, code: str) -> None:
        super().__init__(status, message, field)
        self.code = code


def path_parts(path: str) -> list[str]:
    """A service field path as its parts: 'weights[0].weights["lava"]' -> ['weights', '0', 'weights', 'lava']."""
    parts: list[str] = []
    position = 0
    while position < len(path):
        match = _PATH_TOKEN.match(path, position)
        if match is None or match.end() == position:
            return [path]  # not a path of the service's form: kept whole
        name, index, key = match.groups()
        parts.append(name if name is not None else index if index is not None else key.replace('\\"', '"'))
        position = match.end()
    return parts


def studio_field(path: str, fields: Mapping[str, str]) -> str | None:
    """The studio's dotted body path of a service field path.

    Args:
      path: the service's path ("config.num_particles", 'proxy["lava"]').
      fields: service path prefixes (dotted parts) -> the studio's path they came from; the longest
        matching prefix is replaced and the rest kept ("config" -> "body": "body.num_particles"). A
        target ending in "!" drops the rest (the studio's field is that one value, e.g. an id).
    Returns:
      The studio's path; the service's own (dotted) where no prefix matches; None for an empty path.
    """
    parts = path_parts(path)
    if not path:
        return None
    for length in range(len(parts), 0, -1):
        prefix = ".".join(parts[:length])
        if prefix in fields:
            target = fields[prefix]
            rest = parts[length:]
            if target.endswith("!"):  # the studio's field is this one value: the rest is dropped
                return target[:-1]
            return ".".join([target, *rest])
    return ".".join(parts)


def service_error(error: grpc.RpcError, fields: Mapping[str, str] | None = None) -> ServiceError:
    """A failed call as a ServiceError (HTTP status, the service's message and translated field path)."""
    code: grpc.StatusCode = error.code()
    message = error.details() or code.name.lower()
    field = None
    if code == grpc.StatusCode.INVALID_ARGUMENT:
        violations = field_violations(error)
        if violations:
            field = studio_field(violations[0][0], fields or {})
    if code == grpc.StatusCode.UNAUTHENTICATED:
        message = f"the studio's service token was refused by the service ({message})"
    return ServiceError(HTTP_STATUS.get(code, 500), message, field, code.name)


# How each call's service fields map to the studio's request bodies ("!": the field is that value).
CREATE_FIELDS: dict[str, str] = {"config": "body"}
ANSWER_FIELDS: dict[str, str] = {
    "proxy": "body.proxy",
    "environments": "body.environment_id!",
    "add_feature": "body.add_feature",
    "expected_version": "body.expected_version",
}
PROPOSE_FIELDS: dict[str, str] = {"acquisition": "body.acquisition", "num_candidates": "body.num_candidates"}


def plan_fields(index: int) -> dict[str, str]:
    """PlanTrajectories' fields in a plan request over several environments (this one is `index`)."""
    return {
        "environment": f"body.environment_ids.{index}!",
        "weights.0.weights": "body.weights",
        "num_posterior_samples": "body.posterior_samples",
    }


def environment_ref(environment_id: str) -> pb.EnvironmentRef:
    return pb.EnvironmentRef(environment_id=environment_id)


class ServiceClient:
    """The RewardDesignService over one asyncio channel (open it inside the running event loop).

    Args:
      address: "HOST:PORT" of `ard serve`.
      token: the service's bearer token, or None.
      timeout: seconds each unary call may take (proposals stream without a deadline).
    """

    def __init__(self, address: str, token: str | None = None, timeout: float = 600.0) -> None:
        limit = 64 * 1024 * 1024
        options = [("grpc.max_receive_message_length", limit), ("grpc.max_send_message_length", limit)]
        self.address = address
        self.channel = grpc.aio.insecure_channel(address, options=options)
        self.stub = ard_pb2_grpc.RewardDesignServiceStub(self.channel)
        self.metadata = (("authorization", f"Bearer {token}"),) if token else ()
        self.timeout = timeout

    async def close(self) -> None:
        await self.channel.close()

    async def healthy(self, timeout: float = 5.0) -> bool:
        """Whether the service answers health checks with SERVING for the RewardDesignService."""
        try:
            response = await health_pb2_grpc.HealthStub(self.channel).Check(
                health_pb2.HealthCheckRequest(service=SERVICE_NAME), timeout=timeout
            )
        except grpc.RpcError:
            return False
        return bool(response.status == health_pb2.HealthCheckResponse.SERVING)

    async def list_worlds(self) -> list[pb.WorldInfo]:
        try:
            response = await self.stub.ListWorlds(pb.ListWorldsRequest(), metadata=self.metadata, timeout=self.timeout)
        except grpc.RpcError as error:
            raise service_error(error) from None
        return list(response.worlds)

    async def create_session(self, config: pb.SessionConfig) -> pb.Session:
        request = pb.CreateSessionRequest(config=config)
        try:
            response = await self.stub.CreateSession(request, metadata=self.metadata, timeout=self.timeout)
        except grpc.RpcError as error:
            raise service_error(error, CREATE_FIELDS) from None
        session: pb.Session = response.session
        return session

    async def get_session(self, session_id: str) -> pb.Session:
        try:
            response = await self.stub.GetSession(
                pb.GetSessionRequest(session_id=session_id), metadata=self.metadata, timeout=self.timeout
            )
        except grpc.RpcError as error:
            raise service_error(error, {"session_id": "path.design_id"}) from None
        session: pb.Session = response.session
        return session

    async def list_sessions(self) -> list[pb.Session]:
        """Every session the studio's service token sees (all pages), oldest first."""
        sessions: list[pb.Session] = []
        token = ""
        while True:
            try:
                page = await self.stub.ListSessions(
                    pb.ListSessionsRequest(page_size=500, page_token=token),
                    metadata=self.metadata,
                    timeout=self.timeout,
                )
            except grpc.RpcError as error:
                raise service_error(error) from None
            sessions.extend(page.sessions)
            token = page.next_page_token
            if not token:
                return sessions

    async def update_belief(
        self,
        session_id: str,
        proxy: Mapping[str, float],
        environment_ids: Sequence[str],
        add_feature: str = "",
        expected_version: int | None = None,
        request_id: str | None = None,
    ) -> pb.UpdateBeliefResponse:
        request = pb.UpdateBeliefRequest(
            session_id=session_id,
            proxy=dict(proxy),
            environments=[environment_ref(e) for e in environment_ids],
            add_feature=add_feature,
            request_id=request_id or uuid.uuid4().hex,
        )
        if expected_version is not None:
            request.expected_version = expected_version
        try:
            response: pb.UpdateBeliefResponse = await self.stub.UpdateBelief(
                request, metadata=self.metadata, timeout=self.timeout
            )
        except grpc.RpcError as error:
            raise service_error(error, ANSWER_FIELDS) from None
        return response

    async def propose(
        self, session_id: str, acquisition: int, num_candidates: int = 0
    ) -> AsyncGenerator[pb.ProposeEnvironmentResponse]:
        """ProposeEnvironment's events (progress, then one result); closing the iterator cancels the call."""
        request = pb.ProposeEnvironmentRequest(
            # proto3 enums are open: any number is the enum's wire value (the service checks it).
            session_id=session_id,
            acquisition=cast(pb.Acquisition, acquisition),
            num_candidates=num_candidates,
            top_k=1,
        )
        call = self.stub.ProposeEnvironment(request, metadata=self.metadata)
        try:
            async for event in call:
                yield event
        except grpc.RpcError as error:
            raise service_error(error, PROPOSE_FIELDS) from None
        finally:
            call.cancel()  # a no-op once the call has ended; stops the service's work when the client left

    async def plan(
        self,
        session_id: str,
        environment_id: str,
        weights: Sequence[tuple[str, Mapping[str, float]]],
        num_posterior_samples: int = 0,
        fields: Mapping[str, str] | None = None,
    ) -> pb.PlanTrajectoriesResponse:
        """PlanTrajectories: `weights` as (label, feature -> weight) pairs, then posterior draws."""
        request = pb.PlanTrajectoriesRequest(
            session_id=session_id,
            environment=environment_ref(environment_id),
            weights=[pb.Weights(label=label, weights=dict(w)) for label, w in weights],
            num_posterior_samples=num_posterior_samples,
        )
        try:
            response: pb.PlanTrajectoriesResponse = await self.stub.PlanTrajectories(
                request, metadata=self.metadata, timeout=self.timeout
            )
        except grpc.RpcError as error:
            raise service_error(error, fields if fields is not None else plan_fields(0)) from None
        return response

    async def get_scene(self, session_id: str, environment_id: str) -> scene_pb2.Scene:
        request = pb.GetSceneRequest(session_id=session_id, environment=environment_ref(environment_id))
        try:
            response = await self.stub.GetScene(request, metadata=self.metadata, timeout=self.timeout)
        except grpc.RpcError as error:
            raise service_error(error, {"environment": "query.environment_id!"}) from None
        scene: scene_pb2.Scene = response.scene
        return scene

    async def render(self, session_id: str, environment_id: str, weights: Mapping[str, float] | None) -> bytes:
        """Render's PNG of an environment, with the plan of `weights` when given."""
        request = pb.RenderRequest(
            session_id=session_id,
            environment=environment_ref(environment_id),
            weights=[pb.Weights(label="proxy", weights=dict(weights))] if weights else [],
        )
        try:
            response = await self.stub.Render(request, metadata=self.metadata, timeout=self.timeout)
        except grpc.RpcError as error:
            raise service_error(
                error, {"environment": "query.environment_id!", "weights.0.weights": "query.weights"}
            ) from None
        png: bytes = response.png
        return png

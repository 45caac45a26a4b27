"""The RewardDesign servicer: thin methods that authenticate, validate, call the session manager and
translate errors to status codes."""

from __future__ import annotations

import asyncio
import functools
import logging
import threading
from collections.abc import Awaitable, Callable
from typing import NoReturn

import grpc
from google.rpc import error_details_pb2, status_pb2
from pydantic import ValidationError

from ard_pp import design
from ard_pp.acquire import Proposal
from ard_pp.env import DEFAULT_WORLD
from ard_pp.errors import InvalidInputError, WorldError
from ard_pp_service import convert
from ard_pp_service.ard.v1 import ard_pb2 as pb
from ard_pp_service.ard.v1 import ard_pb2_grpc
from ard_pp_service.auth import UNAUTHENTICATED_DETAILS, Authenticator
from ard_pp_service.errors import (
    MAX_FIELD_PATH,
    MAX_MESSAGE,
    Cancelled,
    InvalidArgument,
    NotFound,
    PreconditionFailed,
    RequestIdReused,
    VersionConflict,
    join_path,
)
from ard_pp_service.remote_world import WorldDeadlineExceeded, planning_deadline
from ard_pp_service.sessions import LiveSession, SessionManager
from ard_pp_service.summaries import Summary
from ard_pp_service.worlds import EndpointNotAllowed

log = logging.getLogger(__name__)
# Trailing metadata of a call: (key, value) pairs; values of "-bin" keys are bytes.
Metadata = tuple[tuple[str, str | bytes], ...]

ERRORS = (
    (EndpointNotAllowed, grpc.StatusCode.PERMISSION_DENIED),
    (WorldDeadlineExceeded, grpc.StatusCode.DEADLINE_EXCEEDED),
    (NotFound, grpc.StatusCode.NOT_FOUND),
    (PreconditionFailed, grpc.StatusCode.FAILED_PRECONDITION),
    (VersionConflict, grpc.StatusCode.ABORTED),
    (RequestIdReused, grpc.StatusCode.ALREADY_EXISTS),
    (Cancelled, grpc.StatusCode.CANCELLED),
    (InvalidArgument, grpc.StatusCode.INVALID_ARGUMENT),
)


def location_path(location: tuple[int | str, ...]) -> str:
    """A pydantic error location as a field path: ("initial_environments", 2) -> "initial_environments[2]"."""
    path = ""
    for part in location:
        path = f"{path}[{part}]" if isinstance(part, int) else join_path(path, str(part))
    return path


def validation_violations(error: ValidationError, prefix: str = "") -> list[tuple[str, str]]:
    """(field path, reason) of each of pydantic's errors (the first 10): a schema's own check names
    its path (an InvalidArgument, relative to the schema); pydantic's constraints have their location."""
    rows = []
    for item in error.errors()[:10]:
        cause = item.get("ctx", {}).get("error")
        if isinstance(cause, InvalidArgument) and cause.field:
            rows.append((join_path(prefix, cause.field), str(cause)))
        else:
            rows.append((join_path(prefix, location_path(item["loc"])), item["msg"].removeprefix("Value error, ")))
    return rows


def validation_message(error: ValidationError, prefix: str = "") -> str:
    """The reasons of a schema's refusal; pydantic's own messages ("Input should be ...") get their
    field in front, since they do not name it."""
    parts = []
    for item, (field, reason) in zip(error.errors()[:10], validation_violations(error, prefix)):
        named = isinstance(item.get("ctx", {}).get("error"), InvalidArgument)
        parts.append(reason if named or not field else f"{field}: {reason}")
    return "; ".join(parts)


def status_of(error: Exception, prefix: str = "") -> tuple[grpc.StatusCode, str]:
    """The status code and message of an exception; anything not ours to report is INTERNAL.

    Every `ValueError` is the caller's mistake (INVALID_ARGUMENT): the library raises them for bad
    input only (`ard_pp.errors`). Requests are validated with field paths before any work
    (schemas, checks), so one that gets here unnamed is a gap in that validation, logged as such.

    Args:
      prefix: the request field a schema's paths are relative to (`config` in CreateSession).
    """
    if isinstance(error, ValidationError):
        return grpc.StatusCode.INVALID_ARGUMENT, clipped(validation_message(error, prefix))
    for kind, code in ERRORS:
        if isinstance(error, kind):
            return code, clipped(str(error))
    if isinstance(error, WorldError):  # docs/remote-worlds.md: down (may recover) or against the contract
        code = grpc.StatusCode.UNAVAILABLE if error.retryable else grpc.StatusCode.FAILED_PRECONDITION
        return code, clipped(str(error))
    if isinstance(error, ValueError):
        if not isinstance(error, InvalidInputError):
            log.warning("unvalidated ValueError answered as INVALID_ARGUMENT (validate its field)", exc_info=error)
        return grpc.StatusCode.INVALID_ARGUMENT, clipped(str(error))
    log.error("internal error", exc_info=error)
    return grpc.StatusCode.INTERNAL, clipped(f"internal error ({type(error).__name__}); the server log has the details")


def field_violations(error: Exception, prefix: str = "") -> list[tuple[str, str]]:
    """(field path, description) pairs of an invalid request, for google.rpc.BadRequest."""
    if isinstance(error, ValidationError):
        return validation_violations(error, prefix)
    if isinstance(error, InvalidArgument):
        return [(error.field, str(error))]
    if isinstance(error, ValueError):
        return [("", str(error))]  # not validated where its field is known (status_of logs it)
    return []


def error_trailer(error: Exception, code: grpc.StatusCode, message: str, prefix: str = "") -> Metadata:
    """The `grpc-status-details-bin` trailer of an INVALID_ARGUMENT: a google.rpc.Status holding a
    google.rpc.BadRequest with one violation per offending field (empty for other codes)."""
    violations = field_violations(error, prefix) if code == grpc.StatusCode.INVALID_ARGUMENT else []
    if not violations:
        return ()
    bad_request = error_details_pb2.BadRequest(
        field_violations=[
            error_details_pb2.BadRequest.FieldViolation(field=field[:MAX_FIELD_PATH], description=clipped(text)[:500])
            for field, text in violations
        ]
    )
    status = status_pb2.Status(code=code.value[0], message=message)
    status.details.add().Pack(bad_request)
    return (("grpc-status-details-bin", status.SerializeToString()),)


def clipped(message: str) -> str:
    """A message cut to MAX_MESSAGE characters (status messages travel in metadata, 16 KiB at most)."""
    return message if len(message) <= MAX_MESSAGE else message[: MAX_MESSAGE - 20] + " ... (cut)"


async def abort(
    context: grpc.aio.ServicerContext, code: grpc.StatusCode, message: str, trailing_metadata: Metadata = ()
) -> NoReturn:
    """End the call with `code` and `message`: `context.abort`, which always raises (AbortError; grpc
    ships no type information to say so)."""
    await context.abort(code, message, trailing_metadata=trailing_metadata)
    raise AssertionError("ServicerContext.abort returned")


async def authenticate(auth: Authenticator, context: grpc.aio.ServicerContext) -> str:
    """The caller's owner id; ends the call as UNAUTHENTICATED when authentication fails."""
    owner = auth.owner(context)
    if owner is None:
        await abort(context, grpc.StatusCode.UNAUTHENTICATED, UNAUTHENTICATED_DETAILS)
    return owner


def unary[Request, Response](
    method: Callable[[RewardDesignServicer, Request, grpc.aio.ServicerContext, str], Awaitable[Response]],
) -> Callable[[RewardDesignServicer, Request, grpc.aio.ServicerContext], Awaitable[Response]]:
    """Authenticate, run, and map exceptions to status codes with their messages."""

    @functools.wraps(method)
    async def wrapper(self: RewardDesignServicer, request: Request, context: grpc.aio.ServicerContext) -> Response:
        owner = await authenticate(self.auth, context)
        try:
            # Work for this call (planning on a remote world included) ends with the call's deadline.
            with planning_deadline(context.time_remaining()):
                return await method(self, request, context, owner)
        except (asyncio.CancelledError, grpc.aio.AbortError):
            raise
        except Exception as error:  # translated, never leaked as a stack trace
            # CreateSession's schema is its request's `config`: its paths are relative to it.
            prefix = "config" if method.__name__ == "CreateSession" else ""
            code, message = status_of(error, prefix)
            await abort(context, code, message, error_trailer(error, code, message, prefix))

    return wrapper


class RewardDesignServicer(ard_pb2_grpc.RewardDesignServiceServicer):
    def __init__(self, manager: SessionManager, auth: Authenticator) -> None:
        self.manager = manager
        self.auth = auth

    @unary
    async def CreateSession(
        self, request: pb.CreateSessionRequest, context: grpc.aio.ServicerContext, owner: str
    ) -> pb.CreateSessionResponse:
        live = await self.manager.create(owner, convert.session_spec(request.config))
        return pb.CreateSessionResponse(session=convert.session_message(live))

    @unary
    async def GetSession(
        self, request: pb.GetSessionRequest, context: grpc.aio.ServicerContext, owner: str
    ) -> pb.GetSessionResponse:
        live = await self.manager.get(owner, request.session_id)
        return pb.GetSessionResponse(session=convert.session_message(live))

    @unary
    async def ListSessions(
        self, request: pb.ListSessionsRequest, context: grpc.aio.ServicerContext, owner: str
    ) -> pb.ListSessionsResponse:
        sessions, next_token = await self.manager.list(owner, request.page_size, request.page_token)
        return pb.ListSessionsResponse(
            sessions=[convert.session_message(s) for s in sessions], next_page_token=next_token
        )

    @unary
    async def DeleteSession(
        self, request: pb.DeleteSessionRequest, context: grpc.aio.ServicerContext, owner: str
    ) -> pb.DeleteSessionResponse:
        await self.manager.delete(owner, request.session_id)
        return pb.DeleteSessionResponse()

    @unary
    async def UpdateBelief(
        self, request: pb.UpdateBeliefRequest, context: grpc.aio.ServicerContext, owner: str
    ) -> pb.UpdateBeliefResponse:
        live = await self.manager.get(owner, request.session_id)
        tasks = self.manager.resolve(live, convert.environment_refs(request.environments))
        spec = convert.update_spec(request, tasks)
        expected = request.expected_version if request.HasField("expected_version") else None

        def build(
            live: LiveSession, state: design.DesignSession, _new: list[tuple[str, list[float]]], summary: Summary | None
        ) -> bytes:
            response = convert.update_response(live, state, state.history[-1].tasks, live.version + 1, summary)
            data: bytes = response.SerializeToString()  # protobuf ships no type information
            return data

        data, seconds = await self.manager.update(owner, request.session_id, spec, request.request_id, expected, build)
        # The library's compute time, so clients (and bench_service.py) can see the service's overhead.
        context.set_trailing_metadata((("ard-compute-ms", f"{seconds * 1000:.3f}"),))
        reply: pb.UpdateBeliefResponse = pb.UpdateBeliefResponse.FromString(data)
        return reply

    async def ProposeEnvironment(
        self, request: pb.ProposeEnvironmentRequest, context: grpc.aio.ServicerContext
    ) -> None:
        owner = await authenticate(self.auth, context)
        loop = asyncio.get_running_loop()
        events: asyncio.Queue[tuple[str, int, int]] = asyncio.Queue()
        cancel = threading.Event()

        def on_progress(done: int, total: int) -> None:
            loop.call_soon_threadsafe(events.put_nowait, ("progress", done, total))

        async def compute() -> tuple[LiveSession, design.DesignSession, Proposal]:
            live = await self.manager.get(owner, request.session_id)
            spec = convert.propose_spec(request, live)
            return await self.manager.propose(owner, request.session_id, spec, on_progress, cancel)

        with planning_deadline(context.time_remaining()):
            task = asyncio.ensure_future(compute())  # the task copies the context, deadline included

        def finished(done_task: asyncio.Task[object]) -> None:
            # Retrieve the outcome even when the client has gone (no "exception was never retrieved").
            if not done_task.cancelled():
                done_task.exception()
            loop.call_soon_threadsafe(events.put_nowait, ("done", 0, 0))

        task.add_done_callback(finished)
        try:
            while True:
                kind, done, total = await events.get()
                if kind == "done":
                    break
                await context.write(
                    pb.ProposeEnvironmentResponse(
                        progress=pb.Progress(stage=pb.PROGRESS_STAGE_PLANNING, done=done, total=total)
                    )
                )
            live, state, proposal = task.result()
            result = convert.propose_result(live, proposal, live.version)
            await context.write(pb.ProposeEnvironmentResponse(result=result))
        except asyncio.CancelledError:
            cancel.set()  # the planner stops at its next chunk
            raise
        except Exception as error:
            code, message = status_of(error)
            await abort(context, code, message, error_trailer(error, code, message))

    @unary
    async def GetPosterior(
        self, request: pb.GetPosteriorRequest, context: grpc.aio.ServicerContext, owner: str
    ) -> pb.GetPosteriorResponse:
        live, posterior = await self.manager.posterior(owner, request.session_id)
        netcdf = b""
        if request.include_netcdf:
            from ard_pp.diagnostics import to_netcdf_bytes

            netcdf = await self.manager._run(to_netcdf_bytes, posterior)
        rationality = None
        if live.spec.beta_prior is not None and live.state is not None:
            from ard_pp.design import rationality_posterior

            rationality = await self.manager._run(rationality_posterior, live.state)
        return convert.posterior_response(live, posterior, netcdf, rationality)

    @unary
    async def Evaluate(
        self, request: pb.EvaluateRequest, context: grpc.aio.ServicerContext, owner: str
    ) -> pb.EvaluateResponse:
        spec = convert.evaluate_spec(request)
        results, num_tasks = await self.manager.evaluate(owner, request.session_id, spec)
        return convert.evaluate_response(results, num_tasks)

    @unary
    async def Render(
        self, request: pb.RenderRequest, context: grpc.aio.ServicerContext, owner: str
    ) -> pb.RenderResponse:
        spec = convert.render_spec(request)  # before any work
        live = await self.manager.get(owner, spec.session_id) if spec.session_id else None
        features, world_name = (live.features, live.spec.world) if live is not None else (None, DEFAULT_WORLD)
        planner = live.spec.planner if live is not None else ""  # a session's pictures plan as it does
        if spec.task is None:
            assert live is not None  # RenderSpec: an environment id comes with a session_id
            task = self.manager.resolve(live, [("id", spec.environment_id)], ["environment"])[0]
            task_field = "environment.environment_id"
        else:
            task, task_field = spec.task, "environment.environment.task"
        weights = list(spec.weights)
        png = await self.manager.render(
            world_name, tuple(features or ()), task, weights, spec.title, task_field, planner
        )
        return pb.RenderResponse(png=png)

    @unary
    async def ListWorlds(
        self, request: pb.ListWorldsRequest, context: grpc.aio.ServicerContext, owner: str
    ) -> pb.ListWorldsResponse:
        return convert.list_worlds_response(await self.manager.list_worlds())

    @unary
    async def GetScene(
        self, request: pb.GetSceneRequest, context: grpc.aio.ServicerContext, owner: str
    ) -> pb.GetSceneResponse:
        environment = convert.environment_spec(request)  # before any work
        scene = await self.manager.scene(owner, request.session_id, environment)
        return convert.scene_response(scene)

    @unary
    async def PlanTrajectories(
        self, request: pb.PlanTrajectoriesRequest, context: grpc.aio.ServicerContext, owner: str
    ) -> pb.PlanTrajectoriesResponse:
        spec = convert.plan_spec(request)  # before any work
        planned = await self.manager.plan_trajectories(owner, request.session_id, spec)
        return convert.plan_response(planned)

    @unary
    async def PlanDeployment(
        self, request: pb.PlanDeploymentRequest, context: grpc.aio.ServicerContext, owner: str
    ) -> pb.PlanDeploymentResponse:
        spec = convert.deployment_spec(request)  # before any work
        result = await self.manager.plan_deployment(owner, request.session_id, spec)
        return convert.deployment_response(result)

    @unary
    async def ExportRewardCard(
        self, request: pb.ExportRewardCardRequest, context: grpc.aio.ServicerContext, owner: str
    ) -> pb.ExportRewardCardResponse:
        card, netcdf = await self.manager.export_reward_card(owner, request.session_id)
        return pb.ExportRewardCardResponse(
            card_json=card.to_json(),
            netcdf=netcdf,
            netcdf_file_name=card.posterior.samples.file,
            version=card.session_version,
        )

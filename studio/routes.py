"""The studio's HTTP API over designs (docs/studio-api.md): thin handlers over `designs`.

The admin may open any design; a participant only their own (403 otherwise), and only to look and
plan: a participant's answers and proposals go through the study's steps (study_routes, /api/me).
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import json
import logging
from collections.abc import AsyncIterator
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query
from fastapi.responses import Response, StreamingResponse
from pydantic import TypeAdapter, ValidationError

from ard_pp_studio import designs, schemas, views
from ard_pp_studio.auth import AdminCaller, AnyCaller, check_design
from ard_pp_studio.context import StudioContext, studio_of
from ard_pp_studio.errors import ApiError, error_body

logger = logging.getLogger(__name__)
router = APIRouter(prefix="/api")
Studio = Annotated[StudioContext, Depends(studio_of)]
EnvironmentQuery = Annotated[str, Query(min_length=1, max_length=schemas.MAX_ID)]
# How long a proposal's first event is awaited before the stream starts: the service refuses a bad
# request before any work, so its refusal still answers with an HTTP status (400, 404, 412) rather
# than an error event; a proposal that has started streams its progress.
FIRST_EVENT_WAIT_S = 1.0
_WEIGHTS = TypeAdapter(schemas.WeightMap)


@router.get("/health")
async def health(studio: Studio) -> dict[str, Any]:
    """Whether the studio runs and its service answers (no token needed; it tells nothing else)."""
    return {"studio": "serving", "service": "serving" if await studio.service.healthy() else "not serving"}


@router.get("/caller")
async def caller_role(caller: AnyCaller) -> schemas.Role:
    """Whose token this is, so the page shows the admin's or the participant's view."""
    return schemas.Role(role=caller.kind)


@router.get("/worlds")
async def worlds(studio: Studio, _: AnyCaller) -> schemas.Worlds:
    return schemas.Worlds(worlds=[views.world_info(w) for w in await studio.service.list_worlds()])


@router.post("/designs")
async def create_design(body: schemas.CreateDesign, studio: Studio, caller: AdminCaller) -> schemas.Design:
    return await designs.create(studio, body, caller.owner)


@router.get("/designs")
async def list_designs(studio: Studio, _: AdminCaller) -> schemas.Designs:
    return schemas.Designs(designs=await designs.headers(studio))


@router.get("/designs/{design_id}")
async def get_design(design_id: str, studio: Studio, caller: AnyCaller) -> schemas.Design:
    owner = check_design(caller, studio, design_id)
    return await designs.state(studio, design_id, owner)


@router.get("/designs/{design_id}/scene")
async def scene(design_id: str, environment_id: EnvironmentQuery, studio: Studio, caller: AnyCaller) -> dict[str, Any]:
    """The environment as shapes; for a world without a scene, a PNG of it as a data URL instead."""
    check_design(caller, studio, design_id)
    try:
        return {"scene": views.scene(await studio.service.get_scene(design_id, environment_id))}
    except ApiError as error:
        if error.status != 412:  # FAILED_PRECONDITION: the world has no scene
            raise
    png = await studio.service.render(design_id, environment_id, None)
    return {"scene": None, "png": "data:image/png;base64," + base64.b64encode(png).decode()}


@router.post("/designs/{design_id}/plan")
async def plan(design_id: str, body: schemas.PlanRequest, studio: Studio, caller: AnyCaller) -> schemas.PlanResponse:
    check_design(caller, studio, design_id)
    return await designs.plan(studio, design_id, body)


@router.post("/designs/{design_id}/answers")
async def answer(design_id: str, body: schemas.AnswerRequest, studio: Studio, caller: AdminCaller) -> schemas.Design:
    owner = check_design(caller, studio, design_id)
    return await designs.answer(studio, design_id, body, owner)


def sse(kind: str, data: dict[str, Any]) -> bytes:
    """One server-sent event (its JSON on one line)."""
    return f"event: {kind}\ndata: {json.dumps(data, separators=(',', ':'))}\n\n".encode()


@router.post("/designs/{design_id}/proposals", response_model=None)
async def propose(
    design_id: str, body: schemas.ProposalRequest, studio: Studio, caller: AdminCaller
) -> StreamingResponse:
    """`text/event-stream`: `progress` events, then one `proposal` (or one `error`)."""
    check_design(caller, studio, design_id)
    events = designs.propose(studio, design_id, body.acquisition or "max_info", body.num_candidates or 0)
    first = asyncio.ensure_future(anext(events))
    await asyncio.wait({first}, timeout=FIRST_EVENT_WAIT_S)
    refusal = first.exception() if first.done() else None
    if refusal is not None:  # an ApiError (or a bug) as an HTTP answer
        await events.aclose()
        raise refusal

    async def stream() -> AsyncIterator[bytes]:
        try:
            yield b": proposing\n\n"  # headers and a first byte at once: the page knows it started
            kind, data = await first
            yield sse(kind, data)
            async for kind, data in events:
                yield sse(kind, data)
        except ApiError as error:
            yield sse("error", error.body())
        except Exception:  # a bug: logged, and the page told rather than left waiting
            logger.exception("design %s: proposal failed", design_id)
            yield sse("error", error_body("internal error; the studio's log has the details"))
        finally:
            if not first.done():
                first.cancel()
            with contextlib.suppress(RuntimeError):  # already closed, or still running in `first`
                await events.aclose()

    return StreamingResponse(stream(), media_type="text/event-stream", headers={"X-Accel-Buffering": "no"})


@router.get("/designs/{design_id}/png", response_model=None)
async def png(
    design_id: str,
    environment_id: EnvironmentQuery,
    studio: Studio,
    caller: AnyCaller,
    weights: Annotated[str | None, Query(max_length=20_000)] = None,
) -> Response:
    """Render's picture of an environment, with the plan of `weights` (JSON) when given."""
    check_design(caller, studio, design_id)
    parsed = None
    if weights is not None:
        try:
            parsed = _WEIGHTS.validate_json(weights)
        except ValidationError as error:
            first = error.errors()[0]
            path = ".".join(["query", "weights", *(str(p) for p in first["loc"])])
            raise ApiError(400, first["msg"], path) from None
    return Response(await studio.service.render(design_id, environment_id, parsed), media_type="image/png")

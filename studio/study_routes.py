"""The studio's HTTP API of study mode (docs/studio-api.md, "Studies"): thin handlers over `studies`.

The admin creates and watches studies (/api/studies); a participant, by their own token, sees only
their own study (blinded: block letters, never the acquisition) and steps (/api/me).
"""

from __future__ import annotations

import asyncio
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Depends, Request
from pydantic import BaseModel, ConfigDict, Field

from ard_pp_studio import designs, schemas
from ard_pp_studio.auth import AdminCaller, AnyCaller
from ard_pp_studio.context import StudioContext, studio_of
from ard_pp_studio.errors import ApiError
from ard_pp_studio.storage import Participant
from ard_pp_studio.studies import (
    DEFAULT_STATEMENTS,
    MAX_PARTICIPANTS,
    MAX_ROUNDS,
    RATING_MAX,
    RATING_MIN,
    Studies,
    StudyConfig,
    is_carryover_balanced,
    iso_time,
    latin_square,
    step_json,
)

router = APIRouter(prefix="/api")
Studio = Annotated[StudioContext, Depends(studio_of)]
StudyAcquisition = Literal["max_info", "random", "difficult"]
Statement = Annotated[str, Field(min_length=1, max_length=500)]


class StudySession(schemas.Request):
    """The service settings of every design of a study (left out: the service's defaults)."""

    planner: str = Field(default="", max_length=64)
    backend: schemas.BackendName | None = None
    num_particles: int | None = Field(default=None, ge=1, le=50_000)
    num_normalisers: int | None = Field(default=None, ge=1, le=20_000)
    num_candidates: int | None = Field(default=None, ge=1, le=1024)
    num_proposal_particles: int | None = Field(default=None, ge=1, le=2000)
    rejuvenation_steps: int | None = Field(default=None, ge=0, le=1000)
    beta: float | None = Field(default=None, gt=0, allow_inf_nan=False)
    seed: int | None = Field(default=None, ge=0, lt=2**63)


class CreateStudy(schemas.Request):
    """POST /api/studies."""

    name: str = Field(min_length=1, max_length=200)
    world: str = Field(min_length=1, max_length=schemas.MAX_WORLD)
    acquisitions: list[StudyAcquisition] = Field(
        default=["max_info", "random", "difficult"], min_length=1, max_length=3
    )
    rounds: int = Field(default=3, ge=1, le=MAX_ROUNDS)
    statements: list[Statement] = Field(default=list(DEFAULT_STATEMENTS), min_length=1, max_length=10)
    participants: int = Field(default=3, ge=1, le=MAX_PARTICIPANTS)
    mode: schemas.Mode = "independent"
    session: StudySession = Field(default_factory=StudySession)


class StudyAnswer(schemas.Request):
    """POST /api/me/answers: the proxy of the current design step."""

    proxy: schemas.WeightMap
    expected_step: int = Field(ge=0)


class StudyRatings(schemas.Request):
    """POST /api/me/ratings: one rating per statement for the current rate step."""

    ratings: list[Annotated[int, Field(ge=RATING_MIN, le=RATING_MAX)]] = Field(min_length=1, max_length=10)
    expected_step: int = Field(ge=0)


class Empty(BaseModel):
    model_config = ConfigDict(extra="forbid")


async def participant_of(caller: AnyCaller, studio: Studio) -> Participant:
    """The calling participant (a FastAPI dependency); 403 for the admin, who takes no study steps."""
    if caller.participant_id is None:
        raise ApiError(403, "only a participant has a study step; open a participant's link")
    participant = studio.store.participant(caller.participant_id)
    if participant is None:  # authenticated by a token the store no longer has
        raise ApiError(401, "unknown participant")
    return participant


Me = Annotated[Participant, Depends(participant_of)]


def study_json(
    studies: Studies, study_id: str, request: Request, tokens: dict[str, str] | None = None, progress: bool = False
) -> dict[str, Any]:
    """A study as the admin sees it: its settings, and per participant their order (unblinded), their
    token and link (only when just created: the store keeps hashes) and their progress."""
    row = studies.store.study(study_id)
    if row is None:
        raise ApiError(404, f"no study {study_id[:64]!r}", "path.study_id")
    config = StudyConfig.from_json(row.config)
    people: list[dict[str, Any]] = []
    for p in studies.store.participants(study_id):
        person: dict[str, Any] = {"id": p.participant_id, "position": p.position, "order": list(p.acquisitions)}
        if tokens is not None:
            person["token"] = tokens[p.participant_id]
            person["link"] = f"{str(request.base_url).rstrip('/')}/#token={tokens[p.participant_id]}"
        if progress:
            person["progress"] = studies.progress(p)
        people.append(person)
    n = len(config.acquisitions)
    return {
        "id": row.study_id,
        **config.to_json(),
        "num_participants": config.participants,
        "latin_square": {"rows": latin_square(n), "carryover_balanced": is_carryover_balanced(n)},
        "created_at": iso_time(row.created_at),
        "participants": people,
    }


@router.post("/studies")
async def create_study(body: CreateStudy, request: Request, studio: Studio, _: AdminCaller) -> dict[str, Any]:
    world = await designs.world_info(studio, body.world)
    if world is None and not body.world.startswith("grpc://"):
        raise ApiError(400, f"the service has no world {body.world[:64]!r}", "body.world")
    if world is not None and "difficult" in body.acquisitions and not world.has_difficulty:
        raise ApiError(400, f"{body.world} has no difficulty score for 'difficult'", "body.acquisitions")
    config = StudyConfig(
        name=body.name,
        world=body.world,
        acquisitions=tuple(body.acquisitions),
        rounds=body.rounds,
        statements=tuple(body.statements),
        participants=body.participants,
        mode=body.mode,
        session=body.session.model_dump(exclude_none=True, exclude_defaults=True),
    )
    studies = Studies(studio.store, studio.service)
    created = await asyncio.to_thread(studies.create, config)  # its writes wait for the disk
    tokens = {p.participant_id: token for p, token in created.participants}
    return study_json(studies, created.study.study_id, request, tokens=tokens, progress=True)


@router.get("/studies")
async def list_studies(request: Request, studio: Studio, _: AdminCaller) -> dict[str, Any]:
    studies = Studies(studio.store, studio.service)
    return {"studies": [study_json(studies, row.study_id, request) for row in studio.store.studies()]}


@router.get("/studies/{study_id}")
async def get_study(study_id: str, request: Request, studio: Studio, _: AdminCaller) -> dict[str, Any]:
    return study_json(Studies(studio.store, studio.service), study_id, request, progress=True)


@router.get("/me")
async def me(participant: Me, studio: Studio) -> dict[str, Any]:
    return Studies(studio.store, studio.service).me(participant)


@router.post("/me/start")
async def start(_body: Empty, participant: Me, studio: Studio) -> dict[str, Any]:
    return step_json(await Studies(studio.store, studio.service).start(participant))


@router.post("/me/answers")
async def answer(body: StudyAnswer, participant: Me, studio: Studio) -> dict[str, Any]:
    step = await Studies(studio.store, studio.service).answer(participant, body.proxy, body.expected_step)
    return step_json(step)


@router.post("/me/ratings")
async def rate(body: StudyRatings, participant: Me, studio: Studio) -> dict[str, Any]:
    step = await Studies(studio.store, studio.service).rate(participant, body.ratings, body.expected_step)
    return step_json(step)

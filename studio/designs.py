"""What the studio does with a design (a service session): create it, assemble its state, plan on its
environments, take an answer, propose the next environment with its reason.

The routes (HTTP) and the study routes call these; they talk to the service (rpc) and record what
the service does not keep (the posterior summary shown each round, the proposals with their reasons)
in the studio's store. The store's writes wait for the disk (synchronous=FULL), so they run on a
thread: the event loop, and every other design's plans, never wait for an fsync.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import AsyncGenerator, Mapping
from typing import Any

from ard_pp_service.ard.v1 import ard_pb2 as pb
from ard_pp_studio import schemas, views
from ard_pp_studio.context import StudioContext
from ard_pp_studio.errors import ApiError
from ard_pp_studio.rpc import ServiceError, plan_fields

logger = logging.getLogger(__name__)

# One event of a proposal: ("progress", {"done", "total"}) ... then ("proposal", Proposal as JSON).
ProposalEvent = tuple[str, dict[str, Any]]


async def world_info(studio: StudioContext, world: str) -> pb.WorldInfo | None:
    """The installed world's description (ListWorlds, asked once per studio); None for a world the
    service does not list (a remote grpc:// world)."""
    if not studio.worlds:
        studio.worlds.update({w.name: w for w in await studio.service.list_worlds()})
    return studio.worlds.get(world)


def session_config(body: schemas.CreateDesign) -> pb.SessionConfig:
    """The service's SessionConfig of a design request (sizes left out take the service's defaults)."""
    config = pb.SessionConfig(
        world=body.world,
        features=body.features or [],
        planner=body.planner,
        backend=views.BACKENDS[body.backend],
        mode=pb.INFERENCE_MODE_JOINT if body.mode == "joint" else pb.INFERENCE_MODE_INDEPENDENT,
        num_particles=body.num_particles or 0,
        num_normalisers=body.num_normalisers or 0,
        num_candidates=body.num_candidates or 0,
        num_proposal_particles=body.num_proposal_particles or 0,
        seed=body.seed or 0,
    )
    for name in ("prior_low", "prior_high", "beta", "rejuvenation_steps"):
        value = getattr(body, name)
        if value is not None:
            setattr(config, name, value)
    return config


async def create(studio: StudioContext, body: schemas.CreateDesign, owner: str) -> schemas.Design:
    """A new session, recorded as `owner`'s design."""
    session = await studio.service.create_session(session_config(body))
    await asyncio.to_thread(studio.store.add_design, session.session_id, owner)
    logger.info("design %s created (%s, %s) for %s", session.session_id, body.world, body.mode, owner)
    return await state(studio, session.session_id, owner, session)


async def state(
    studio: StudioContext, design_id: str, owner: str | None, session: pb.Session | None = None
) -> schemas.Design:
    """A design as the page shows it: the session (environments, answers) and what the studio
    recorded (each round's posterior summary, the latest proposal)."""
    if session is None:
        session = await studio.service.get_session(design_id)
    world = await world_info(studio, session.config.world)
    # Off the event loop: reading the rounds and building the view grow with the design's rounds,
    # and every participant's slider request waits for the loop.
    return await asyncio.to_thread(design_view, studio, design_id, owner, session, world)


def design_view(
    studio: StudioContext, design_id: str, owner: str | None, session: pb.Session, world: pb.WorldInfo | None
) -> schemas.Design:
    """The page's view of a design from its session and the studio's records (blocking: SQLite)."""
    stored = studio.store.latest_proposal(design_id)
    proposal = schemas.Proposal.model_validate(stored) if stored is not None else None
    environments = views.environments(session)
    if proposal is not None:
        current = proposal.environment_id
    else:
        current = environments[0].id if environments else ""
    return schemas.Design(
        id=session.session_id,
        world=session.config.world,
        mode=views.mode(session),
        owner=owner,
        features=list(session.features),
        extra_features=[f for f in (world.extra_features if world else []) if f not in session.features],
        prior_low=session.config.prior_low,
        prior_high=session.config.prior_high,
        version=session.version,
        has_scene=bool(world and world.has_scene),
        environments=environments,
        current_environment_id=current,
        answers=views.answers(session),
        rounds=[schemas.Round.model_validate(r) for r in studio.store.rounds(design_id)],
        proposal=proposal,
    )


async def headers(studio: StudioContext) -> list[schemas.DesignHeader]:
    """Every session the studio's service token sees, with the owner the studio recorded (None: not
    created through the studio)."""
    owners = dict(studio.store.designs())
    return [views.header(s, owners.get(s.session_id)) for s in await studio.service.list_sessions()]


async def plan(studio: StudioContext, design_id: str, body: schemas.PlanRequest) -> schemas.PlanResponse:
    """Plan the weights (and posterior draws) on each environment, concurrently (each is one
    PlanTrajectories call; the service plans them apart from proposals)."""
    weights = [("weights", body.weights)]
    replies = await asyncio.gather(
        *(
            studio.service.plan(design_id, environment_id, weights, body.posterior_samples, plan_fields(index))
            for index, environment_id in enumerate(body.environment_ids)
        )
    )
    plans: list[schemas.Trajectory] = []
    draws: list[schemas.Trajectory] = []
    for environment_id, reply in zip(body.environment_ids, replies):
        trajectories = [views.trajectory(environment_id, t) for t in reply.trajectories]
        plans.append(trajectories[0])
        draws.extend(trajectories[1:])
    return schemas.PlanResponse(
        plans=plans + draws,
        spreads={e: views.spreads(r) for e, r in zip(body.environment_ids, replies) if body.posterior_samples},
        version=replies[0].version,
        compute_ms=sum(r.compute_ms for r in replies),
    )


async def answer(
    studio: StudioContext, design_id: str, body: schemas.AnswerRequest, owner: str | None
) -> schemas.Design:
    """Send a proxy (UpdateBelief) and record the posterior summary it produced."""
    reply = await studio.service.update_belief(
        design_id, body.proxy, [body.environment_id], body.add_feature, body.expected_version
    )
    await asyncio.to_thread(
        studio.store.record_round, design_id, reply.version, views.summary(reply.summary).model_dump()
    )
    return await state(studio, design_id, owner)


async def reason(studio: StudioContext, design_id: str, environment_id: str) -> pb.PlanTrajectoriesResponse:
    """A few posterior draws planned on a proposed environment: why it was proposed. Empty where the
    session has no posterior to draw from yet (a random or difficult proposal before any answer)."""
    try:
        return await studio.service.plan(design_id, environment_id, [], studio.settings.reason_samples)
    except ServiceError as error:
        if error.status != 412:
            raise
        logger.info("design %s: no reason for %s (%s)", design_id, environment_id, error.message)
        return pb.PlanTrajectoriesResponse()


async def propose(
    studio: StudioContext, design_id: str, acquisition: str = "max_info", num_candidates: int = 0
) -> AsyncGenerator[ProposalEvent]:
    """ProposeEnvironment's progress, then the proposal with its reason (recorded as the design's
    latest). Raises ApiError (ServiceError) as the service refuses or fails."""
    result: pb.ProposeEnvironmentResult | None = None
    events = studio.service.propose(design_id, views.ACQUISITIONS[acquisition], num_candidates)
    try:
        async for event in events:
            if event.HasField("progress"):
                yield "progress", {"done": event.progress.done, "total": event.progress.total}
            elif event.HasField("result"):
                result = event.result
    finally:
        await events.aclose()
    if result is None or not result.proposals:
        raise ApiError(503, "the service's proposal stream ended without a proposal")
    best = result.proposals[0]
    proposal = views.proposal(result, await reason(studio, design_id, best.environment_id))
    await asyncio.to_thread(studio.store.record_proposal, design_id, proposal.model_dump())
    logger.info("design %s: proposed %s (%s)", design_id, best.environment_id, proposal.acquisition)
    yield "proposal", proposal.model_dump()


async def propose_now(
    studio: StudioContext, design_id: str, acquisition: str = "max_info", num_candidates: int = 0
) -> schemas.Proposal:
    """The proposal without its progress (for callers that need only the result)."""
    last: Mapping[str, Any] | None = None
    async for kind, data in propose(studio, design_id, acquisition, num_candidates):
        if kind == "proposal":
            last = data
    assert last is not None  # propose raises before ending without one
    return schemas.Proposal.model_validate(last)

"""Study mode: studies, their participants' block orders (Latin squares) and each participant's steps.

A participant works through one block per acquisition, in their row of a Latin square, blinded (the
page sees block letters only). A block is ``1 + 2 * rounds`` steps: "design" on the world's initial
environment env-0 (round 0), then per round "rate" the current proxy's behaviour on the
environment the block's acquisition proposed and "design" there. After the last block: "done".

Durability and idempotency: the store is the truth for steps and ratings, the service's session for
proxies. A step ends only through ``StudioStore.advance(expected_step=k)``, one transaction that
ends step k, stores its answer or rating and begins step k + 1, so a stale or repeated request
changes nothing (409, or the current step when it repeats the answer already taken). An answer is
sent to the service with the request id ``participant:step`` and checked against the session's
version first, so a retry after a crash (of the studio or the service) between the service's
acknowledgement and the store's commit takes the answer that counted instead of adding another.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
import uuid
from collections.abc import AsyncIterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

from ard_pp_service.ard.v1 import ard_pb2 as pb
from ard_pp_studio import views
from ard_pp_studio.errors import ApiError
from ard_pp_studio.storage import AnswerRow, Participant, RatingRow, StepRow, StudioStore, StudyRow, new_token

logger = logging.getLogger(__name__)

# The acquisitions a study compares (the paper's three).
STUDY_ACQUISITIONS = ("max_info", "random", "difficult")
# The paper's two statements, in our own words; rated 1 (strongly disagree) to 7 (strongly agree).
DEFAULT_STATEMENTS = (
    "The robot's behaviour in this environment is what I intended.",
    "I would be comfortable deploying this reward in environments like this one.",
)
RATING_MIN, RATING_MAX = 1, 7
MAX_PARTICIPANTS = 500
MAX_ROUNDS = 20
MODES = {"independent": pb.INFERENCE_MODE_INDEPENDENT, "joint": pb.INFERENCE_MODE_JOINT}


# ---- Latin squares ------------------------------------------------------------------------------


def williams_row(n: int) -> list[int]:
    """The first row of Williams' design: 0, 1, n-1, 2, n-2, ... (a permutation of range(n))."""
    row = [0]
    low, high = 1, n - 1
    for i in range(1, n):
        if i % 2 == 1:
            row.append(low)
            low += 1
        else:
            row.append(high)
            high -= 1
    return row


def latin_square(n: int) -> list[list[int]]:
    """The rows of block orders over ``n`` conditions; participant i gets row ``i % len(rows)``.

    Even n: Williams' balanced Latin square, n rows (each condition once per position, and each
    ordered pair of conditions adjacent in exactly one row). Odd n (> 1): no n-row square is balanced
    for carry-over, so Williams' square is followed by its rows reversed, 2n rows: rows 0..n-1 alone
    are a Latin square, and all 2n rows have each ordered pair adjacent exactly twice.
    """
    if n < 1:
        raise ValueError(f"a Latin square needs at least one condition, got {n}")
    first = williams_row(n)
    rows = [[(c + i) % n for c in first] for i in range(n)]
    if n % 2 == 1 and n > 1:
        rows += [list(reversed(r)) for r in rows]
    return rows


def is_carryover_balanced(n: int) -> bool:
    """Whether the first n rows of ``latin_square(n)`` are balanced for carry-over (even n, or n = 1)."""
    return n == 1 or n % 2 == 0


def block_order(position: int, acquisitions: Sequence[str]) -> list[str]:
    """The acquisitions of participant ``position``'s blocks, first block first."""
    rows = latin_square(len(acquisitions))
    return [acquisitions[c] for c in rows[position % len(rows)]]


def block_label(block: int) -> str:
    """The blinded name of a block: 1 -> "A", 2 -> "B", ..."""
    return chr(ord("A") + block - 1)


# ---- the step plan ------------------------------------------------------------------------------


@dataclass(frozen=True)
class PlannedStep:
    """Step ``index`` of every participant's plan: its kind, block (1-based) and round (0 = initial)."""

    index: int
    kind: str  # "design" | "rate" | "done"
    block: int
    round: int


def plan_steps(num_blocks: int, rounds: int) -> list[PlannedStep]:
    """Every participant's steps: per block design(0), then rate(r), design(r) for r = 1..rounds; then done."""
    kinds: list[tuple[str, int, int]] = []
    for block in range(1, num_blocks + 1):
        kinds.append(("design", block, 0))
        for r in range(1, rounds + 1):
            kinds += [("rate", block, r), ("design", block, r)]
    kinds.append(("done", num_blocks, rounds))
    return [PlannedStep(i, kind, block, r) for i, (kind, block, r) in enumerate(kinds)]


# ---- studies ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class StudyConfig:
    """A study's settings.

    Attributes:
      session: SessionConfig fields for every block's design (num_particles, num_normalisers,
        num_candidates, num_proposal_particles, rejuvenation_steps, planner, backend, beta, seed);
        each design's seed is ``seed + position * blocks + block - 1`` so no two designs share one.
    """

    name: str
    world: str
    acquisitions: tuple[str, ...]
    rounds: int
    statements: tuple[str, ...] = DEFAULT_STATEMENTS
    participants: int = 1
    mode: str = "independent"
    session: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        data = asdict(self)
        data["acquisitions"] = list(self.acquisitions)
        data["statements"] = list(self.statements)
        return data

    @staticmethod
    def from_json(data: Mapping[str, Any]) -> StudyConfig:
        return StudyConfig(
            name=str(data["name"]),
            world=str(data["world"]),
            acquisitions=tuple(data["acquisitions"]),
            rounds=int(data["rounds"]),
            statements=tuple(data["statements"]),
            participants=int(data["participants"]),
            mode=str(data["mode"]),
            session=dict(data["session"]),
        )

    def check(self) -> None:
        """Raise ApiError(400) naming the field of a setting the studio refuses."""
        if not self.acquisitions or len(set(self.acquisitions)) != len(self.acquisitions):
            raise ApiError(400, "acquisitions must be distinct and at least one", "body.acquisitions")
        for i, a in enumerate(self.acquisitions):
            if a not in STUDY_ACQUISITIONS:
                raise ApiError(
                    400, f"unknown acquisition {a!r}; known: {list(STUDY_ACQUISITIONS)}", f"body.acquisitions.{i}"
                )
        if not 1 <= self.rounds <= MAX_ROUNDS:
            raise ApiError(400, f"rounds must be 1 to {MAX_ROUNDS}", "body.rounds")
        if not 1 <= self.participants <= MAX_PARTICIPANTS:
            raise ApiError(400, f"participants must be 1 to {MAX_PARTICIPANTS}", "body.participants")
        if not self.statements:
            raise ApiError(400, "a study needs at least one statement to rate", "body.statements")
        if self.mode not in MODES:
            raise ApiError(400, f"unknown mode {self.mode!r}; known: {list(MODES)}", "body.mode")

    def session_config(self, position: int, block: int) -> pb.SessionConfig:
        """The SessionConfig of participant ``position``'s design for ``block``."""
        settings = dict(self.session)
        backend = settings.pop("backend", None)
        seed = int(settings.pop("seed", 0) or 0)
        config = pb.SessionConfig(world=self.world, mode=MODES[self.mode], **settings)
        if backend:
            config.backend = views.BACKENDS[backend]
        config.seed = (seed + position * len(self.acquisitions) + block - 1) % 2**64
        return config


class StudyService(Protocol):
    """The service calls a study needs (the studio's rpc.ServiceClient has them)."""

    async def create_session(self, config: pb.SessionConfig) -> pb.Session: ...

    async def get_session(self, session_id: str) -> pb.Session: ...

    async def update_belief(
        self,
        session_id: str,
        proxy: Mapping[str, float],
        environment_ids: Sequence[str],
        add_feature: str = "",
        expected_version: int | None = None,
        request_id: str | None = None,
    ) -> pb.UpdateBeliefResponse: ...

    def propose(
        self, session_id: str, acquisition: int, num_candidates: int = 0
    ) -> AsyncIterator[pb.ProposeEnvironmentResponse]: ...


def iso_time(seconds: float | None) -> str | None:
    """A Unix time as ISO 8601 UTC with milliseconds, or None."""
    if seconds is None:
        return None
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(seconds)) + f".{int(seconds % 1 * 1000):03d}Z"


def step_json(step: StepRow) -> dict[str, Any]:
    """The page's view of a step (blinded: the block's letter, never its acquisition)."""
    return {
        "index": step.step_index,
        "kind": step.kind,
        "block": step.block,
        "block_label": block_label(step.block),
        "round": step.round,
        "design_id": step.design_id,
        "environment_id": step.environment_id,
        "started_at": iso_time(step.started_at),
    }


@dataclass(frozen=True)
class CreatedStudy:
    """A new study and its participants' plain tokens (handed out once; the store keeps hashes)."""

    study: StudyRow
    participants: list[tuple[Participant, str]]


class Studies:
    """Study mode over the studio's store and the service."""

    def __init__(self, store: StudioStore, service: StudyService) -> None:
        self.store = store
        self.service = service

    # ---- admin ----

    def create(self, config: StudyConfig) -> CreatedStudy:
        """Store a study and its participants with their block orders and fresh tokens."""
        config.check()
        study_id = uuid.uuid4().hex[:16]
        people = [
            (f"{study_id}-p{i + 1}", new_token(), block_order(i, config.acquisitions))
            for i in range(config.participants)
        ]
        self.store.add_study(study_id, config.name, config.to_json(), people)
        row = self.store.study(study_id)
        assert row is not None
        by_id = {p.participant_id: p for p in self.store.participants(study_id)}
        return CreatedStudy(row, [(by_id[pid], token) for pid, token, _ in people])

    def progress(self, participant: Participant) -> dict[str, Any]:
        """Where a participant is: their current step (or None before they started) and counts."""
        config = self.config_of(participant)
        plan = plan_steps(len(config.acquisitions), config.rounds)
        current = self.store.current_step(participant.participant_id)
        return {
            "step": None if current is None else step_json(current),
            "num_steps": len(plan),
            "num_answers": len(self.store.answers(participant.participant_id)),
            "num_ratings": len(self.store.ratings(participant.participant_id)),
            "done": current is not None and current.kind == "done",
        }

    # ---- a participant ----

    def config_of(self, participant: Participant) -> StudyConfig:
        row = self.store.study(participant.study_id)
        assert row is not None  # participants reference their study
        return StudyConfig.from_json(row.config)

    def me(self, participant: Participant) -> dict[str, Any]:
        """GET /api/me: the study as the participant sees it (blinded) and their current step."""
        config = self.config_of(participant)
        current = self.store.current_step(participant.participant_id)
        return {
            "study": {
                "name": config.name,
                "world": config.world,
                "rounds": config.rounds,
                "statements": list(config.statements),
                "scale": [RATING_MIN, RATING_MAX],
                "blocks": len(config.acquisitions),
                "num_steps": len(plan_steps(len(config.acquisitions), config.rounds)),
            },
            "step": None if current is None else step_json(current),
        }

    async def start(self, participant: Participant) -> StepRow:
        """Begin the participant's first step (creating block 1's design) or return the current one."""
        current = self.store.current_step(participant.participant_id)
        if current is not None:
            return current
        design_id = await self._block_design(participant, 1)
        first = StepRow(participant.participant_id, 0, "design", 1, 0, design_id, "env-0", time.time(), None)
        return await asyncio.to_thread(self.store.begin_first_step, first)

    async def answer(self, participant: Participant, proxy: Mapping[str, float], expected_step: int) -> StepRow:
        """Take the proxy of design step ``expected_step``; returns the next step.

        Raises:
          ApiError: 409 when ``expected_step`` is not the current design step (unless the request
            repeats the answer that step already took: then the current step), the service's errors.
        """
        received = time.time()
        pid = participant.participant_id
        current = self._current(participant)
        if current.step_index != expected_step or current.kind != "design":
            return self._answered(participant, proxy, expected_step)
        assert current.design_id is not None and current.environment_id is not None
        config = self.config_of(participant)
        design_id, environment_id = current.design_id, current.environment_id
        request_id = f"{pid}:{current.step_index}"
        # The version the design had before this step: one update per earlier answer of the block.
        before = sum(1 for a in self.store.answers(pid) if a.design_id == design_id)
        session = await self.service.get_session(design_id)
        sent: Mapping[str, float] = proxy
        if session.version > before:
            # This step's answer reached the service before a crash: the one that counted stands.
            landed = session.updates[before]
            sent = dict(landed.proxy)
            logger.info(
                "participant %s step %d: the answer the service took before a restart stands", pid, expected_step
            )
        response = await self.service.update_belief(
            design_id, sent, [environment_id], expected_version=before, request_id=request_id
        )
        summary = views.summary(response.summary).model_dump()
        await asyncio.to_thread(self.store.record_round, design_id, response.version, summary)
        next_step = await self._after_design(participant, config, current)
        answer = AnswerRow(
            pid, current.step_index, design_id, int(response.version), environment_id, dict(sent), received
        )
        if not await asyncio.to_thread(self.store.advance, pid, expected_step, next_step, answer, None, received):
            return self._answered(participant, proxy, expected_step)  # a concurrent request took the step
        return next_step

    async def rate(self, participant: Participant, ratings: Sequence[int], expected_step: int) -> StepRow:
        """Take the ratings of rate step ``expected_step``; returns the next (design) step."""
        received = time.time()
        pid = participant.participant_id
        config = self.config_of(participant)
        if len(ratings) != len(config.statements):
            raise ApiError(
                400, f"one rating per statement: {len(config.statements)}, got {len(ratings)}", "body.ratings"
            )
        for i, r in enumerate(ratings):
            if not RATING_MIN <= r <= RATING_MAX:
                raise ApiError(400, f"ratings are {RATING_MIN} to {RATING_MAX}, got {r}", f"body.ratings.{i}")
        current = self._current(participant)
        if current.step_index != expected_step or current.kind != "rate":
            return self._rated(participant, ratings, expected_step)
        assert current.design_id is not None and current.environment_id is not None
        next_step = StepRow(
            pid,
            current.step_index + 1,
            "design",
            current.block,
            current.round,
            current.design_id,
            current.environment_id,
            time.time(),
            None,
        )
        rating = RatingRow(pid, current.step_index, current.design_id, current.environment_id, list(ratings), received)
        if not await asyncio.to_thread(self.store.advance, pid, expected_step, next_step, None, rating, received):
            return self._rated(participant, ratings, expected_step)
        return next_step

    # ---- internals ----

    def _answered(self, participant: Participant, proxy: Mapping[str, float], expected_step: int) -> StepRow:
        """The current step when step ``expected_step`` already took this very proxy (a retry); else 409."""
        current = self._current(participant)
        taken = next((a for a in self.store.answers(participant.participant_id) if a.step_index == expected_step), None)
        if taken is not None and _same_weights(taken.proxy, proxy):
            return current
        raise _stale(current, expected_step, "design")

    def _rated(self, participant: Participant, ratings: Sequence[int], expected_step: int) -> StepRow:
        """The current step when step ``expected_step`` already took these very ratings (a retry); else 409."""
        current = self._current(participant)
        taken = next((r for r in self.store.ratings(participant.participant_id) if r.step_index == expected_step), None)
        if taken is not None and taken.ratings == list(ratings):
            return current
        raise _stale(current, expected_step, "rate")

    def _current(self, participant: Participant) -> StepRow:
        current = self.store.current_step(participant.participant_id)
        if current is None:
            raise ApiError(409, "the study has not started: POST /api/me/start first", "body.expected_step")
        return current

    async def _block_design(self, participant: Participant, block: int) -> str:
        """The design of a block, created in the service the first time (a race keeps the first)."""
        existing = self.store.block_design(participant.participant_id, block)
        if existing is not None:
            return existing
        config = self.config_of(participant)
        session = await self.service.create_session(config.session_config(participant.position, block))
        return await asyncio.to_thread(
            self.store.set_block_design, participant.participant_id, block, session.session_id
        )

    async def _after_design(self, participant: Participant, config: StudyConfig, current: StepRow) -> StepRow:
        """The step after a design step: the acquisition's proposal to rate, the next block, or done."""
        pid, index = participant.participant_id, current.step_index + 1
        if current.round < config.rounds:
            assert current.design_id is not None
            acquisition = participant.acquisitions[current.block - 1]
            environment_id = await self._propose(current.design_id, acquisition)
            return StepRow(
                pid,
                index,
                "rate",
                current.block,
                current.round + 1,
                current.design_id,
                environment_id,
                time.time(),
                None,
            )
        if current.block < len(config.acquisitions):
            design_id = await self._block_design(participant, current.block + 1)
            return StepRow(pid, index, "design", current.block + 1, 0, design_id, "env-0", time.time(), None)
        return StepRow(pid, index, "done", current.block, current.round, None, None, time.time(), None)

    async def _propose(self, design_id: str, acquisition: str) -> str:
        """The environment id the acquisition proposes next (registered in the design's session)."""
        async for event in self.service.propose(design_id, views.ACQUISITIONS[acquisition]):
            if event.WhichOneof("event") == "result":
                return str(event.result.proposals[0].environment_id)
        raise ApiError(503, "the service's proposal stream ended without a result")


def _same_weights(a: Mapping[str, float], b: Mapping[str, float]) -> bool:
    return a.keys() == b.keys() and all(math.isclose(a[k], b[k], rel_tol=1e-12, abs_tol=0.0) for k in a)


def _stale(current: StepRow, expected_step: int, kind: str) -> ApiError:
    return ApiError(
        409,
        f"step {expected_step} is not the current {kind} step: the current step is {current.step_index}"
        f" ({current.kind})",
        "body.expected_step",
    )

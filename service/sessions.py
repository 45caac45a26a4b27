"""Sessions: their compute (off the event loop), their locks, and their durability.

Each session's state is an immutable `ard_pp.design.DesignSession`. Every acknowledged update
stores a snapshot of it (`ard_pp_service.snapshots`); after a restart, or when the state was
dropped to bound memory (`max_states`), it comes back from that snapshot, or, where none can be
read, by replaying the stored updates: every random draw derives from the session seed and
version, so either way it is the session that was acknowledged, and proposes the same
environments. Updates of one session are serialised by its lock; different sessions run
concurrently. Every planning call on the compute threads is given the manager's planning executor
(`ard_pp.executors`) explicitly.

Interactive calls (GetScene, PlanTrajectories, ListWorlds) run on a small pool of their own, never
queued behind the proposals and updates of the compute threads, and read a session's state
without its lock (states are immutable values, replaced whole): a proposal that holds one
session's lock for seconds delays no plan, not even its own session's.
"""

from __future__ import annotations

import asyncio
import builtins
import contextvars
import functools
import hashlib
import json
import logging
import threading
import time
import uuid
from collections import OrderedDict
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import Executor, ThreadPoolExecutor
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass, field, replace
from typing import Any, Literal, NamedTuple, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ard_pp import design
from ard_pp.acquire import Proposal
from ard_pp.deploy import DeployObjective, DeployPlan, designer_features, log_posterior_of, plan_deployment
from ard_pp.env import World, can_draw, has_scene, installed_worlds, make_world, renders_itself, supports_difficulty
from ard_pp.env.base import plans_objectives
from ard_pp.errors import InvalidInputError
from ard_pp.evaluate import DeployReference, Evaluation, build_deploy_reference, evaluate_weights
from ard_pp.evidence import task_key
from ard_pp.executors import Executor as PlanningExecutor
from ard_pp.executors import LocalExecutor
from ard_pp.infer import Posterior
from ard_pp.plan import plan_trajectories
from ard_pp.render import render_environment_png
from ard_pp.scene import Scene
from ard_pp.validation import weights_by_name
from ard_pp_service.ard.v1 import ard_pb2 as pb
from ard_pp_service.checks import check_evaluate, check_proposal, check_render, check_update, check_weights
from ard_pp_service.compute_process import ComputeProcess
from ard_pp_service.configs import design_config
from ard_pp_service.errors import (
    Cancelled,
    InvalidArgument,
    NotFound,
    PreconditionFailed,
    RequestIdReused,
    VersionConflict,
    echo,
)
from ard_pp_service.interactive import InlineExecutor
from ard_pp_service.remote_plan import RemotePlanner
from ard_pp_service.reward_card import (
    AcquisitionRecord,
    EnvironmentRecord,
    EvidenceRecord,
    ProxyRecord,
    RewardCard,
    WorldRecord,
    build_reward_card,
    installed_world_version,
    map_draw,
)
from ard_pp_service.schemas import (
    MAX_ID_LENGTH,
    DeploymentSpec,
    EnvironmentSpec,
    EvaluateSpec,
    PlanSpec,
    ProposeSpec,
    SessionSpec,
    UpdateSpec,
    check_against_world,
    check_environments,
    planner_named,
)
from ard_pp_service.session_compute import apply_update
from ard_pp_service.snapshots import state_from_bytes, state_to_bytes
from ard_pp_service.storage import Storage, StoredProposal, StoredUpdate
from ard_pp_service.summaries import Summary
from ard_pp_service.worlds import WorldCatalog

DEFAULT_PAGE_SIZE = 50
MAX_PAGE_SIZE = 500
# Threads of the interactive calls (GetScene, PlanTrajectories, ListWorlds): a few people at once.
INTERACTIVE_THREADS = 4
log = logging.getLogger(__name__)
# A request's reference to an environment: ("id", "env-3") or ("task", [numbers]).
EnvironmentRef = tuple[Literal["id"], str] | tuple[Literal["task"], list[float]]


@dataclass(frozen=True)
class AcknowledgedUpdate:
    """One acknowledged UpdateBelief: the version it made, its proxy, the ids of the environments it
    counted for (in joint mode every earlier one too) and the feature it added ("" if none)."""

    version: int
    proxy: dict[str, float]
    environment_ids: tuple[str, ...]
    add_feature: str


def acknowledged(version: int, request: Mapping[str, Any], response: bytes) -> AcknowledgedUpdate:
    """An update as stored: its request's JSON (an `UpdateSpec`) and its reply's bytes (an
    UpdateBeliefResponse, which names the environments it counted for)."""
    spec = UpdateSpec(**request)
    reply = pb.UpdateBeliefResponse.FromString(response)
    ids = tuple(e.environment_id for e in reply.environments)
    return AcknowledgedUpdate(version, dict(spec.proxy), ids, spec.add_feature)


class WorldSummary(NamedTuple):
    """An installed world as ListWorlds describes it (the fields of a pb.WorldInfo)."""

    name: str
    features: list[str]
    extra_features: list[str]
    violation_names: list[str]
    task_dim: int
    task_fields: list[str]
    planners: list[str]
    has_true_reward: bool
    has_scene: bool
    can_render: bool
    has_difficulty: bool
    horizon: int


def world_summary(name: str, world: World) -> WorldSummary:
    """`world` (installed as `name`) for ListWorlds; its planner presets with the default first."""
    default = str(world.default_planner.name)
    return WorldSummary(
        name=name,
        features=list(world.features),
        extra_features=list(world.extra_features),
        violation_names=list(world.violation_names),
        task_dim=world.task_dim,
        task_fields=list(world.task_fields),
        planners=[default, *sorted(p for p in world.planner_presets if p != default)],
        has_true_reward=world.true_weights is not None,
        has_scene=has_scene(world),
        can_render=world.can_render if renders_itself(world) else can_draw(world),
        has_difficulty=supports_difficulty(world),
        horizon=world.horizon,
    )


class FeatureSpread(NamedTuple):
    """How far posterior draws' plans disagree on one feature (the fields of a pb.FeatureSpread)."""

    feature: str
    mean: float
    sd: float
    relative_spread: float


class PlannedSet(NamedTuple):
    """PlanTrajectories' outcome for N trajectories (the request's weights, then posterior draws).

    Attributes:
      labelled_weights: (label, weights (F,)) per trajectory.
      feature_names: the session's active features (F).
      features: feature sums (N, F); violations: name -> counts (N,).
      positions: scene positions (N, H + 1, 2), or None where the world has no scene.
      spreads: with posterior draws, one row per active feature (else empty).
      version: the session version the draws came from; compute_ms: the planning time.
    """

    labelled_weights: list[tuple[str, NDArray[np.float32]]]
    feature_names: tuple[str, ...]
    features: NDArray[np.float32]
    violations: dict[str, NDArray[np.int32]]
    positions: NDArray[np.float64] | None
    spreads: list[FeatureSpread]
    version: int
    compute_ms: float


def feature_spreads(features: tuple[str, ...], sums: NDArray[np.floating]) -> list[FeatureSpread]:
    """How far posterior draws' plans disagree, per feature: mean, sd (over the draws, ddof 0) and
    sd / (|mean| + sd) (0 where every draw's sum is 0) of feature sums (S, F)."""
    values = np.asarray(sums, np.float64)
    means, sds = values.mean(axis=0), values.std(axis=0)
    scale = np.abs(means) + sds
    relative = np.divide(sds, scale, out=np.zeros_like(sds), where=scale > 0)
    return [FeatureSpread(f, float(m), float(d), float(r)) for f, m, d, r in zip(features, means, sds, relative)]


@dataclass
class LiveSession:
    """A session in memory: its spec, environment catalogue, and (once replayed) its design state."""

    session_id: str
    owner: str
    spec: SessionSpec
    create_time: str
    environments: list[tuple[str, list[float]]]
    version: int = 0
    state: design.DesignSession | None = None
    lock: asyncio.Lock = field(default_factory=asyncio.Lock)
    updates: list[AcknowledgedUpdate] = field(default_factory=list)  # oldest first
    # The snapshot of `state` where one was written or read (the computing process takes it as is).
    snapshot: bytes | None = None

    def set_state(self, state: design.DesignSession | None, snapshot: bytes | None = None) -> None:
        """Replace the design state (and its snapshot, None where none was made)."""
        self.state, self.snapshot = state, snapshot

    def environment_id(self, task: ArrayLike) -> str | None:
        key = task_key(np.asarray(task, np.float32))
        for env_id, known in self.environments:
            if task_key(np.asarray(known, np.float32)) == key:
                return env_id
        return None

    def register(self, tasks: Iterable[Sequence[float] | NDArray[np.floating]]) -> list[tuple[str, list[float]]]:
        """Ids for `tasks`, adding unknown ones to the catalogue; returns the new (id, task) rows."""
        new: list[tuple[str, list[float]]] = []
        for task in tasks:
            if self.environment_id(task) is None:
                row = (f"env-{len(self.environments)}", [float(x) for x in task])
                self.environments.append(row)
                new.append(row)
        return new

    @property
    def features(self) -> tuple[str, ...]:
        return self.state.world.features if self.state is not None else tuple(self.spec.features)


# An update's reply from (the session, its new state, the environments the update added, and its
# posterior's summary where the computing process made it): stored, then sent.
BuildResponse = Callable[[LiveSession, design.DesignSession, list[tuple[str, list[float]]], Summary | None], bytes]


def request_hash(spec: UpdateSpec) -> str:
    """A digest of an update's content, independent of the (unspecified) order of protobuf maps."""
    canonical = json.dumps(spec.model_dump(mode="json"), sort_keys=True)
    return hashlib.sha256(canonical.encode()).hexdigest()


class SessionManager:
    """Every session of this server, backed by `storage`, computing on the threads of `executor`,
    planning through `planning_executor` (`ard_pp.executors`; a LocalExecutor when None); with a
    `compute_process`, updates and proposals of sessions on installed worlds compute there instead
    (`ard_pp_service.compute_process`), the threads only waiting for it."""

    def __init__(
        self,
        storage: Storage,
        executor: Executor,
        worlds: WorldCatalog | None = None,
        max_states: int = 64,
        planning_executor: PlanningExecutor | None = None,
        compute_process: ComputeProcess | None = None,
    ) -> None:
        self.storage = storage
        self.compute_process = compute_process
        self.executor = executor
        self.planning_executor = planning_executor if planning_executor is not None else LocalExecutor()
        self.worlds = worlds if worlds is not None else WorldCatalog()
        self.max_states = max_states
        self._recent: OrderedDict[str, LiveSession] = OrderedDict()
        # SQLite calls leave the event loop on their own thread, never queued behind planning.
        self._storage_thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix="ard-storage")
        self._live: dict[str, LiveSession] = {}
        self._references: dict[tuple[str, str, int], DeployReference] = {}  # (world, planner preset, size)
        self._references_lock = threading.Lock()
        self._interactive = ThreadPoolExecutor(max_workers=INTERACTIVE_THREADS, thread_name_prefix="ard-interactive")
        self._inline = InlineExecutor()  # interactive plans run on the interactive thread itself
        self._world_summaries: list[WorldSummary] | None = None

    async def _io[*Ts, R](self, fn: Callable[[*Ts], R], *args: *Ts) -> R:
        return await asyncio.get_running_loop().run_in_executor(self._storage_thread, fn, *args)

    async def _run[*Ts, R](self, fn: Callable[[*Ts], R], *args: *Ts) -> R:
        # The caller's context (its planning deadline) goes with the work to the compute thread.
        context = contextvars.copy_context()
        return await asyncio.get_running_loop().run_in_executor(self.executor, context.run, fn, *args)

    def _interactive_call(self) -> AbstractContextManager[None]:
        """Around a slider's call: the computing process (if any) is held meanwhile
        (`ard_pp_service.interactive_first`)."""
        return self.compute_process.interactive() if self.compute_process is not None else nullcontext()

    async def _run_interactive[*Ts, R](self, fn: Callable[[*Ts], R], *args: *Ts) -> R:
        # Interactive calls have their own threads: never queued behind proposals and updates.
        context = contextvars.copy_context()
        return await asyncio.get_running_loop().run_in_executor(self._interactive, context.run, fn, *args)

    # --- lifecycle --------------------------------------------------------------------------------

    async def create(self, owner: str, spec: SessionSpec) -> LiveSession:
        session_id = uuid.uuid4().hex[:16]
        create_time = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        self.worlds.check_allowed(spec.world)  # before anything is dialled
        try:
            world = await self._run(spec.make_world, self.worlds)
        except ValueError as error:  # the world refused its configuration
            raise InvalidArgument.at("config.world", error) from error
        if spec.is_remote:
            spec = check_against_world(spec, world)
        live = LiveSession(session_id, owner, spec, create_time, [])
        # A session that names no initial environments starts from the world's own.
        live.register(spec.initial_environments or (await self._run(world.initial_tasks)).tolist())
        # Drawing the normalisers is cheap; planning them waits for the first update.
        live.set_state(await self._run(design.start_session, design_config(spec, world), spec.seed))
        await self._io(
            self.storage.create_session, session_id, owner, spec.model_dump(mode="json"), create_time, live.environments
        )
        self._live[session_id] = live
        self._touch(live)
        return live

    async def get(self, owner: str, session_id: str) -> LiveSession:
        if not session_id or len(session_id) > MAX_ID_LENGTH:
            raise InvalidArgument(
                f"a session id has 1 to {MAX_ID_LENGTH} characters, got {len(session_id)}", "session_id"
            )
        live = self._live.get(session_id)
        if live is None:
            stored = await self._io(self.storage.session, session_id)
            if stored is None:
                raise NotFound(f"no session {echo(session_id)}")
            stored_owner, config, create_time = stored
            environments = await self._io(self.storage.environments, session_id)
            live = LiveSession(session_id, stored_owner, SessionSpec.stored(config), create_time, environments)
            live.version = await self._io(self.storage.latest_version, session_id)
            stored_updates = await self._io(self.storage.updates, session_id)
            live.updates = [acknowledged(u.version, u.request, u.response) for u in stored_updates]
            live = self._live.setdefault(session_id, live)
        if live.owner != owner:
            raise NotFound(f"no session {echo(session_id)}")  # another token's session is invisible
        return live

    async def list(self, owner: str, page_size: int = 0, page_token: str = "") -> tuple[list[LiveSession], str]:
        """One page of the owner's sessions, oldest first, and the next page's token ("" at the end).

        The token is the last session id of the page before (sessions created meanwhile come later).
        """
        if page_size < 0 or page_size > MAX_PAGE_SIZE:
            raise InvalidArgument(f"page_size must be in [0, {MAX_PAGE_SIZE}], got {page_size}", "page_size")
        page_size = page_size or DEFAULT_PAGE_SIZE
        ids = await self._io(self.storage.session_ids, owner)
        start = 0
        if len(page_token) > MAX_ID_LENGTH:
            raise InvalidArgument(
                f"a page_token has at most {MAX_ID_LENGTH} characters, got {len(page_token)}", "page_token"
            )
        if page_token:
            if page_token not in ids:
                raise InvalidArgument(
                    "page_token is not one this server gave (or its session was deleted)", "page_token"
                )
            start = ids.index(page_token) + 1
        page = ids[start : start + page_size]
        next_token = page[-1] if start + page_size < len(ids) else ""
        return [await self.get(owner, session_id) for session_id in page], next_token

    async def delete(self, owner: str, session_id: str) -> None:
        live = await self.get(owner, session_id)
        async with live.lock:
            await self._io(self.storage.delete_session, session_id)
            self._live.pop(session_id, None)
            self._recent.pop(session_id, None)

    async def materialise(self, live: LiveSession) -> design.DesignSession:
        """The session's design state after a restart (or an eviction): from its latest snapshot,
        else by replaying the stored updates. Hold live.lock."""
        state = live.state
        if state is None:
            blob = await self._io(self.storage.snapshot, live.session_id, live.version) if live.version else None
            state = await self._run(state_from_bytes, blob, self.worlds.resolve, live.version) if blob else None
            if state is not None:
                live.set_state(state, blob)
            else:
                state = await self._run(self._replay, live)
                live.set_state(state)
        self._touch(live)
        return state

    def _touch(self, live: LiveSession) -> None:
        """Mark `live` recently used; drop the design state of the least recently used sessions
        beyond `max_states` (their snapshots bring them back)."""
        self._recent.pop(live.session_id, None)
        self._recent[live.session_id] = live
        while len(self._recent) > self.max_states:
            _, oldest = self._recent.popitem(last=False)
            if oldest.lock.locked():  # in use: keep it, look again next time
                self._recent[oldest.session_id] = oldest
                break
            oldest.set_state(None)

    def _replay(self, live: LiveSession) -> design.DesignSession:
        state = design.start_session(design_config(live.spec, live.spec.make_world(self.worlds)), live.spec.seed)
        for stored in self.storage.updates(live.session_id):
            state = self._apply(state, UpdateSpec(**stored.request))
        return state

    def _apply(self, state: design.DesignSession, spec: UpdateSpec) -> design.DesignSession:
        return apply_update(state, spec, self.planning_executor)

    def _in_process(self, live: LiveSession) -> ComputeProcess | None:
        """The computing process for `live`'s updates and proposals, or None: on this server's threads
        (no such process, or a remote world, whose connection is this server's)."""
        return None if live.spec.is_remote else self.compute_process

    async def _snapshot_of(self, live: LiveSession, state: design.DesignSession) -> bytes:
        """`state`'s snapshot: the one written or read with it, else made now."""
        if live.snapshot is None or live.state is not state:
            live.set_state(state, await self._run(state_to_bytes, state))
        assert live.snapshot is not None  # set just above
        return live.snapshot

    def _state_back(self, blob: bytes, before: design.DesignSession) -> design.DesignSession:
        """The state the computing process sent back, on this server's world object where the world is
        the same (its interactive planners stay warm; a feature added makes a new one)."""

        def resolve(name: str, features: tuple[str, ...]) -> World:
            world = before.world
            if name == world.name and tuple(features) == tuple(world.features):
                return world
            return self.worlds.resolve(name, features)

        state = state_from_bytes(blob, resolve, before.version + 1)
        if state is None:
            raise RuntimeError("the computing process sent back a snapshot this server cannot read")
        return state

    # --- updates ----------------------------------------------------------------------------------

    def resolve(
        self, live: LiveSession, refs: Sequence[EnvironmentRef], paths: Sequence[str] | None = None
    ) -> tuple[tuple[float, ...], ...]:
        """Environment references ("id", "env-3") or ("task", [...]) as task tuples.

        Args:
          paths: each reference's request field (default: UpdateBelief's `environments[i]`).
        """
        if paths is None:
            paths = [f"environments[{i}]" for i in range(len(refs))]
        tasks: list[tuple[float, ...]] = []
        for ref, path in zip(refs, paths, strict=True):
            if ref[0] == "id":
                environment_id = ref[1]
                found = dict(live.environments).get(environment_id)
                if found is None:
                    raise InvalidArgument(
                        f"unknown environment id {echo(environment_id)} in this session",
                        f"{path}.environment_id",
                    )
                tasks.append(tuple(found))
            else:
                tasks.append(tuple(ref[1]))
        return tuple(tasks)

    async def update(
        self,
        owner: str,
        session_id: str,
        spec: UpdateSpec,
        request_id: str,
        expected_version: int | None,
        build_response: BuildResponse,
    ) -> tuple[bytes, float]:
        """Apply one update; returns the stored reply and the library's compute seconds (0 for a retry)."""
        if len(request_id) > MAX_ID_LENGTH:
            raise InvalidArgument(
                f"a request_id has at most {MAX_ID_LENGTH} characters, got {len(request_id)}", "request_id"
            )
        live = await self.get(owner, session_id)
        async with live.lock:
            digest = request_hash(spec)
            if request_id:
                stored = await self._io(self.storage.update_by_request, session_id, request_id)
                if stored is not None:
                    if stored.request_hash != digest:
                        raise RequestIdReused(
                            f"request_id {echo(request_id)} was already used for a different update "
                            f"(version {stored.version})"
                        )
                    return stored.response, 0.0
            if expected_version is not None and expected_version != live.version:
                raise VersionConflict(f"expected version {expected_version}, but the session is at {live.version}")
            state = await self.materialise(live)
            check_update(state.world, spec)  # before any planning
            started = time.perf_counter()
            process = self._in_process(live)
            snapshot: bytes | None = None
            summary: Summary | None = None
            if process is None:
                new_state = await self._run(self._apply, state, spec)
            else:
                blob = await self._snapshot_of(live, state)
                spec_json = spec.model_dump(mode="json")
                snapshot, summary = await self._run(process.call, "update", blob, state.version, spec_json)
                new_state = await self._run(self._state_back, snapshot, state)
            compute_seconds = time.perf_counter() - started
            environment_set = new_state.history[-1].tasks
            catalogue_before = list(live.environments)
            new_environments = live.register(environment_set)
            try:
                # Off the event loop: the reply's posterior summary (diagnostics) takes milliseconds.
                response = await self._run(build_response, live, new_state, new_environments, summary)
                record = StoredUpdate(live.version + 1, request_id, digest, spec.model_dump(mode="json"), response)
                if snapshot is None:
                    snapshot = await self._run(state_to_bytes, new_state)
                await self._io(self.storage.acknowledge_update, session_id, record, snapshot, new_environments)
            except BaseException:
                live.environments[:] = catalogue_before
                raise
            live.set_state(new_state, snapshot)
            live.version += 1
            live.updates.append(acknowledged(live.version, record.request, response))
            self._touch(live)
            return response, compute_seconds

    # --- proposals --------------------------------------------------------------------------------

    async def propose(
        self,
        owner: str,
        session_id: str,
        spec: ProposeSpec,
        on_progress: Callable[[int, int], None],
        cancel: threading.Event,
    ) -> tuple[LiveSession, design.DesignSession, Proposal]:
        live = await self.get(owner, session_id)
        async with live.lock:
            state = await self.materialise(live)
            if state.posterior is None and spec.acquisition in ("max_info", "violations"):
                raise PreconditionFailed(
                    f"acquisition {spec.acquisition!r} needs a posterior: call UpdateBelief with a proxy first"
                )
            # Off the event loop: it counts the world's candidates, which a world may make lazily.
            await self._run_interactive(check_proposal, state.world, spec)

            def progress(done: int, total: int) -> None:
                if cancel.is_set():
                    raise Cancelled("the client cancelled the proposal")
                on_progress(done, total)

            # design.propose's arguments, the same on either path.
            request: dict[str, Any] = {
                "acquisition": spec.acquisition,
                "top_k": spec.top_k,
                "num_candidates": spec.num_candidates,
                "seed": spec.seed,
            }
            process = self._in_process(live)
            if process is None:
                proposal = await self._run(
                    lambda: design.propose(state, progress=progress, executor=self.planning_executor, **request)
                )
            else:
                blob = await self._snapshot_of(live, state)
                proposal = await self._run(
                    functools.partial(
                        process.call, "propose", blob, state.version, request, on_progress=on_progress, cancel=cancel
                    )
                )
            new = live.register(proposal.tasks)
            ids = [live.environment_id(task) or "" for task in proposal.tasks]
            record = StoredProposal(live.version, proposal.acquisition, ids, [float(x) for x in proposal.scores])
            await self._io(self.storage.add_proposal, session_id, record, new)  # the reward card lists them
            return live, state, proposal

    # --- reads ------------------------------------------------------------------------------------

    async def posterior(self, owner: str, session_id: str) -> tuple[LiveSession, Posterior]:
        live = await self.get(owner, session_id)
        async with live.lock:
            state = await self.materialise(live)
        if state.posterior is None:
            raise PreconditionFailed("no posterior yet: call UpdateBelief with a proxy first")
        return live, state.posterior

    def reference(self, world_name: str, planner: str, num_tasks: int) -> DeployReference:
        """The w* plans, by planner preset `planner` ("": the world's default), on the world's fixed
        deploy sample of `num_tasks` (computed once per world, planner and size)."""
        key = (world_name, planner, num_tasks)
        with self._references_lock:
            if key not in self._references:
                world = self.worlds.resolve(world_name)
                self._references[key] = build_deploy_reference(
                    world, planner_named(planner, world), num_tasks=num_tasks, executor=self.planning_executor
                )
            return self._references[key]

    async def evaluate(
        self, owner: str, session_id: str, spec: EvaluateSpec
    ) -> tuple[builtins.list[tuple[str, Evaluation]], int]:
        live = await self.get(owner, session_id)
        async with live.lock:
            state = await self.materialise(live)

        def compute() -> tuple[list[tuple[str, Evaluation]], int]:
            world, planner, executor = state.world, state.config.planner, self.planning_executor
            vectors = [(label, weights_by_name(world, weights)) for label, weights in spec.weights]
            if spec.tasks:
                tasks = np.array(spec.tasks, np.float32)
                reference = build_deploy_reference(world, planner, tasks=tasks, executor=executor)
            else:
                reference = self.reference(world.name, live.spec.planner, spec.num_deploy_tasks)
            results = [
                (label, evaluate_weights(v[None], reference, world, planner, executor=executor)) for label, v in vectors
            ]
            if spec.num_posterior_samples:
                samples = design.posterior_weight_samples(state, spec.num_posterior_samples)
                results.append(("posterior", evaluate_weights(samples, reference, world, planner, executor=executor)))
            return results, len(reference.tasks)

        if spec.num_posterior_samples and state.posterior is None:
            raise PreconditionFailed("no posterior yet to draw samples from: call UpdateBelief first")
        if state.world.true_weights is None:
            raise PreconditionFailed(f"world {state.world.name!r} has no true reward: regret cannot be computed")
        check_evaluate(state.world, spec)  # before any planning
        return await self._run(compute)

    async def render(
        self,
        world_name: str,
        world_features: tuple[str, ...],
        task: Sequence[float],
        weights: Sequence[tuple[str, dict[str, float]]],
        title: str,
        task_field: str = "environment.environment.task",
        planner: str = "",
    ) -> bytes:
        """A PNG of `task` (from request field `task_field`) with the plans of the labelled `weights`,
        planned by preset `planner` (a session's; "": the world's default planner)."""
        self.worlds.check_allowed(world_name)
        world = await self._run(self.worlds.resolve, world_name, world_features)
        remote = world if renders_itself(world) else None  # a world that draws its own pictures
        if not (remote.can_render if remote is not None else can_draw(world)):
            raise PreconditionFailed(f"world {world.name!r} cannot draw environments")
        check_render(world, task, task_field, weights)  # before any planning
        vectors = [weights_by_name(world, w) for _, w in weights]
        settings = planner_named(planner, world)

        def compute() -> bytes:
            if remote is not None:
                labelled: list[tuple[str, Mapping[str, float]]] = [
                    (label, dict(zip(world.features, map(float, v)))) for (label, _), v in zip(weights, vectors)
                ]
                return remote.render_png(task, labelled, title)
            trajectories: dict[str, np.ndarray] = {}
            if vectors:
                plans = plan_trajectories(
                    np.array(vectors),
                    np.tile(np.asarray(task, np.float32), (len(vectors), 1)),
                    settings,
                    world,
                    executor=self.planning_executor,
                )
                trajectories = {label or f"weights {i}": plans.states[i] for i, (label, _) in enumerate(weights)}
            return render_environment_png(np.asarray(task, np.float32), trajectories, title=title or None, world=world)

        return await self._run(compute)

    # --- interactive calls (their own threads; no session lock held while they work) -----------

    async def list_worlds(self) -> builtins.list[WorldSummary]:
        """Every installed world that loads, by entry-point name (as `ard worlds` lists them)."""
        if self._world_summaries is None:
            self._world_summaries = await self._run_interactive(self._summarise_worlds)
        return self._world_summaries

    @staticmethod
    def _summarise_worlds() -> builtins.list[WorldSummary]:
        summaries = []
        for name in installed_worlds():
            try:
                summaries.append(world_summary(name, make_world(name)))
            except ValueError as error:  # a broken plug-in is not listed (`ard worlds` says why)
                log.warning("world %r cannot load, not listed: %s", name, error)
        return summaries

    async def current(self, owner: str, session_id: str) -> tuple[LiveSession, design.DesignSession, int]:
        """A session, its current design state and version, read without waiting for its lock
        (a proposal holds it for seconds; states are replaced whole, with the version, between two
        awaits). Only a state not in memory (after a restart or an eviction) waits to be loaded."""
        live = await self.get(owner, session_id)
        state, version = live.state, live.version
        if state is None:
            async with live.lock:
                state, version = await self.materialise(live), live.version
        else:
            self._touch(live)
        return live, state, version

    def _environment(self, live: LiveSession, world: World, spec: EnvironmentSpec) -> tuple[float, ...]:
        """The task of a request's environment, checked against the session's world."""
        task = self.resolve(live, [convert_ref(spec)], ["environment"])[0]
        check_environments(world, [task], [spec.path], "environment")
        return task

    async def scene(self, owner: str, session_id: str, environment: EnvironmentSpec) -> Scene:
        """The scene of an environment of the session's world (PreconditionFailed: it has none)."""
        with self._interactive_call():
            live, state, _ = await self.current(owner, session_id)
            world = state.world
            if not has_scene(world):
                raise PreconditionFailed(
                    f"world {world.name[:200]!r} has no scene: draw its environments with Render instead"
                )
            task = self._environment(live, world, environment)
            return await self._run_interactive(world.scene, np.asarray(task, np.float32))

    async def plan_trajectories(self, owner: str, session_id: str, spec: PlanSpec) -> PlannedSet:
        """Plan the spec's weights, then its posterior draws, on one environment, as the session plans."""
        with self._interactive_call():  # from its arrival: the session's lookup is part of the wait
            return await self._plan_trajectories(owner, session_id, spec)

    async def _plan_trajectories(self, owner: str, session_id: str, spec: PlanSpec) -> PlannedSet:
        live, state, version = await self.current(owner, session_id)
        world, planner = state.world, positions_planner(state.world, state.config.planner)
        task = self._environment(live, world, spec.environment)
        for i, (_, weights) in enumerate(spec.weights):
            check_weights(world, weights, f"weights[{i}].weights")
        if spec.num_posterior_samples and state.posterior is None:
            raise PreconditionFailed("no posterior yet to draw samples from: call UpdateBelief with a proxy first")

        def compute() -> PlannedSet:
            labelled = [(label, weights_by_name(world, w)) for label, w in spec.weights]
            if spec.num_posterior_samples:
                draws = posterior_draws(state, spec.num_posterior_samples, spec.seed)
                labelled += [(f"posterior {i}", w) for i, w in enumerate(draws)]
            vectors = np.stack([w for _, w in labelled]).astype(np.float32)
            tasks = np.tile(np.asarray(task, np.float32), (len(vectors), 1))
            started = time.perf_counter()
            plans = plan_trajectories(vectors, tasks, planner, world, executor=self._inline)
            positions = world.scene_positions(plans.states) if has_scene(world) else None
            compute_ms = (time.perf_counter() - started) * 1000
            features = np.asarray(plans.features, np.float32)
            drawn = features[len(spec.weights) :]
            spreads = feature_spreads(world.features, drawn) if spec.num_posterior_samples else []
            return PlannedSet(
                labelled, world.features, features, plans.violations, positions, spreads, version, compute_ms
            )

        return await self._run_interactive(compute)

    # --- deployment and the reward card (compute threads, as Evaluate) ---------------------------

    async def plan_deployment(self, owner: str, session_id: str, spec: DeploymentSpec) -> DeploymentResult:
        """The deployment plan of the spec's environment under its objective over S posterior draws
        (`ard_pp.deploy.plan_deployment`; the MAP draw by the model's log posterior)."""
        live = await self.get(owner, session_id)
        async with live.lock:
            state = await self.materialise(live)
            version = live.version
        world = state.world
        task = self._environment(live, world, spec.environment)  # before any work
        objective = spec.objective()
        if objective.stepwise and not plans_objectives(world):
            raise InvalidArgument(
                f"{objective.kind!r} needs per-step rewards; world {echo(world.name)} does not solve objectives "
                "itself, so only trajectory-wise objectives are available on it",
                "objective.kind",
            )
        if state.posterior is None:
            raise PreconditionFailed("no posterior yet to draw samples from: call UpdateBelief with a proxy first")
        planner = positions_planner(world, state.config.planner)

        def compute() -> DeploymentResult:
            started = time.perf_counter()
            samples = posterior_draws(state, spec.num_samples, spec.seed)
            log_posterior = None
            if objective.kind == "map":
                log_posterior = log_posterior_of(samples, state.evidence.data(), state.config.model)
            # The designer baseline's and scale's φ̄₀ comes from the session's own evidence (what was approved).
            approved = designer_features(state.evidence.observations) if objective.uses_designer_features else None
            try:
                plan = plan_deployment(
                    world,
                    objective,
                    samples,
                    np.asarray(task, np.float32),
                    planner,
                    log_posterior=log_posterior,
                    executor=self.planning_executor,
                    baseline_features=approved,
                )
            except InvalidInputError as error:  # a world's refusal of the objective (a kind it cannot solve)
                if error.field in OBJECTIVE_FIELDS:
                    raise InvalidArgument(str(error), f"objective.{error.field}") from error
                if error.field == "baseline_features":  # φ̄₀ is the session's, not the request's
                    raise PreconditionFailed(
                        f"the session's approved behaviour cannot serve as the designer's reference: {error}"
                    ) from error
                raise
            positions = world.scene_positions(np.asarray(plan.states)[None])[0] if has_scene(world) else None
            compute_ms = (time.perf_counter() - started) * 1000
            return DeploymentResult(plan, objective, world.features, positions, len(samples), version, compute_ms)

        return await self._run(compute)

    async def export_reward_card(self, owner: str, session_id: str) -> tuple[RewardCard, bytes]:
        """The session's reward card (`ard_pp_service.reward_card`) and the netCDF bytes of its posterior."""
        live = await self.get(owner, session_id)
        async with live.lock:
            state = await self.materialise(live)
            version, updates, catalogue = live.version, list(live.updates), dict(live.environments)
        posterior = state.posterior
        if posterior is None:
            raise PreconditionFailed("no posterior yet: call UpdateBelief with a proxy first")
        proposals = await self._io(self.storage.proposals, session_id)
        used: dict[str, None] = {}  # the evidence's environment ids in order of first use
        for update in updates:
            used.update(dict.fromkeys(update.environment_ids))
        evidence = EvidenceRecord(
            environments=[EnvironmentRecord(environment_id=i, task=list(catalogue[i])) for i in used if i in catalogue],
            proxies=[
                ProxyRecord(
                    version=u.version, proxy=u.proxy, environment_ids=list(u.environment_ids), add_feature=u.add_feature
                )
                for u in updates
            ],
        )
        acquisitions = [
            AcquisitionRecord(
                version=p.version,
                acquisition=p.acquisition,
                environment_ids=p.environment_ids,
                scores=[x if np.isfinite(x) else None for x in p.scores],
            )
            for p in proposals
        ]
        world = state.world
        world_record = WorldRecord(
            name=live.spec.world,
            version=installed_world_version(live.spec.world),
            horizon=world.horizon,
            violation_names=list(world.violation_names),
        )

        def compute() -> tuple[RewardCard, bytes]:
            from ard_pp.diagnostics import to_netcdf_bytes

            netcdf = to_netcdf_bytes(posterior)  # GetPosterior's file
            index, value = map_draw(posterior, state.evidence.data(), state.config.model)
            card = build_reward_card(
                posterior=posterior,
                map_index=index,
                map_log_posterior=value,
                session_id=session_id,
                session_version=version,
                world=world_record,
                evidence=evidence,
                acquisitions=acquisitions,
                settings=live.spec.model_dump(mode="json"),
                netcdf=netcdf,
            )
            return card, netcdf

        return await self._run(compute)


# The fields of ard_pp.deploy.DeployObjective, as PlanDeploymentRequest.objective names them.
OBJECTIVE_FIELDS = ("kind", "baseline", "temperature", "broil_lambda", "cvar_alpha", "scale")


class DeploymentResult(NamedTuple):
    """PlanDeployment's outcome: the plan, the objective (defaults filled in), the session's active
    features (the order of `plan.features`), scene positions (H + 1, 2) or None, S, the session
    version the draws came from and the computing time."""

    plan: DeployPlan
    objective: DeployObjective
    feature_names: tuple[str, ...]
    positions: NDArray[np.float64] | None
    num_samples: int
    version: int
    compute_ms: float


def convert_ref(spec: EnvironmentSpec) -> EnvironmentRef:
    """An `EnvironmentSpec` as the reference `SessionManager.resolve` takes."""
    if spec.task is not None:
        return ("task", list(spec.task))
    return ("id", spec.environment_id)


def posterior_draws(state: design.DesignSession, num_samples: int, seed: int | None) -> NDArray[np.float32]:
    """Equal-weight draws of w (num_samples, F): Evaluate's draws at this version (seed None), else
    those of `seed`."""
    if seed is None:
        return np.asarray(design.posterior_weight_samples(state, num_samples), np.float32)
    assert state.posterior is not None  # checked by the caller
    return np.asarray(np.exp(state.posterior.resample(design.seed_key(seed), num_samples)), np.float32)


def positions_planner[P](world: World, planner: P) -> P:
    """The session's planner, asked for scene positions where the world plans remotely with a scene
    (a remote world returns positions only when asked: `RemotePlanner.include_positions`)."""
    if isinstance(planner, RemotePlanner) and has_scene(world):
        return cast(P, replace(planner, include_positions=True))
    return planner

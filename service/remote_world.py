"""A world served by someone else: the `World` contract over the ard.v1 WorldService (world.proto).

`RemoteWorld` plans by calling a WorldService endpoint: batches are cut into requests of at most
`RemotePlanner.max_pairs_per_request` rows (a few requests in flight), environments the world
owns travel as indices into its sets, and cross products (P weights x C environments) are sent
once per environment, not once per pair. Every reply is validated (shapes, finite numbers,
names) before anything above it sees a number; every call (`Plan` and the unary ones) is retried
with backoff while the world is UNAVAILABLE (all WorldService calls are idempotent by contract).

A remote world's "trajectory" is what the service can know of it: the feature sums over *all* of
the world's features (active and extra). They are kept as the plan's controls (B, 1, n_all), so
that feature augmentation can re-score old proxies without replanning them.

Deadlines: a caller sets `planning_deadline(seconds)` (the service does, from its own call's
deadline); no request to the world outlives it, and none is started after it.
"""

from __future__ import annotations

import contextlib
import contextvars
import logging
import math
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from typing import Any, Protocol, TypedDict, TypeGuard, Unpack

import grpc
import numpy as np
from google.protobuf.message import Message
from numpy.typing import ArrayLike, NDArray

from ard_pp.env.base import World, check_chunk_sizes, check_feature_names
from ard_pp_service.ard.v1 import world_pb2 as wpb
from ard_pp_service.ard.v1 import world_pb2_grpc
from ard_pp_service.errors import InvalidArgument, PreconditionFailed

log = logging.getLogger("ard.ard_pp_service.remote_world")

SCHEME = "grpc://"
# Absolute time.monotonic() by which planning must be done (None: no deadline).
_DEADLINE: contextvars.ContextVar[float | None] = contextvars.ContextVar("ard_plan_deadline", default=None)
PAGE_SIZE = 2000
SETS = {
    "initial": wpb.ENVIRONMENT_SET_INITIAL,
    "candidate": wpb.ENVIRONMENT_SET_CANDIDATE,
    "deploy": wpb.ENVIRONMENT_SET_DEPLOY,
}


# A plan's outputs for B pairs: controls (B, 1, n_all), states (B, 1, 0), feature sums Φ (B, F),
# violation counts (B, V) (the world contract's ChunkOutputs, as NumPy arrays).
PlanOutputs = tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32], NDArray[np.int32]]
# One Plan request to send: (make the request for rows start:stop, (start, stop), rows it answers).
PlanJob = tuple[Callable[[int, int], wpb.PlanRequest], tuple[int, int], int]


class ConnectionOptions(TypedDict, total=False):
    """`WorldConnection`'s keyword options (`RemoteWorld.connect`)."""

    token: str | None
    root_certificates: bytes | None
    max_message_bytes: int


class SelfRenderingWorld(World, Protocol):
    """A world that draws its own pictures (a remote one), where installed worlds have `draw`."""

    @property
    def can_render(self) -> bool: ...

    def render_png(self, task: ArrayLike, weights: list[tuple[str, Mapping[str, float]]], title: str = "") -> bytes: ...


def renders_itself(world: World) -> TypeGuard[SelfRenderingWorld]:
    """Whether the world draws its own pictures (`render_png`)."""
    return callable(getattr(world, "render_png", None))


class WorldUnavailable(Exception):
    """The world endpoint cannot be reached (UNAVAILABLE); retrying later may succeed."""


class WorldReplyError(Exception):
    """The world answered something the contract does not allow (FAILED_PRECONDITION)."""


class WorldDeadlineExceeded(Exception):
    """The world did not answer in time (DEADLINE_EXCEEDED)."""


@contextlib.contextmanager
def planning_deadline(seconds: float | None) -> Iterator[None]:
    """Within the block (and in contexts copied from it), world calls end `seconds` from now."""
    token = _DEADLINE.set(None if seconds is None else time.monotonic() + seconds)
    try:
        yield
    finally:
        _DEADLINE.reset(token)


def endpoint_of(world_name: str) -> str | None:
    """ "host:port" of a "grpc://host:port" world name, or None for an installed world's name.

    Raises:
      ValueError: a grpc:// name without a host and a numeric port.
    """
    if not world_name.startswith(SCHEME):
        return None
    endpoint = world_name[len(SCHEME) :]
    host, _, port = endpoint.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536 or "/" in endpoint:
        raise InvalidArgument(f"a remote world is named grpc://HOST:PORT, got {world_name[:200]!r}")
    return endpoint


@dataclass(frozen=True)
class RemotePlanner:
    """How a remote world's planning is cut into requests (the world plans as it likes).

    Attributes:
      max_pairs_per_request: rows per Plan request (keeps messages far below gRPC's limits).
      max_in_flight: Plan requests outstanding at once.
      timeout_s: the longest one Plan request may take.
      retries: further attempts of a request while the world is UNAVAILABLE (backoff 0.2 s, doubling).
      chunk_sizes: the contract's batch buckets (one: a request).
      name: "remote".
    """

    max_pairs_per_request: int = 4096
    max_in_flight: int = 2
    timeout_s: float = 300.0
    retries: int = 4
    name: str = "remote"

    @property
    def chunk_sizes(self) -> tuple[int, ...]:
        return (self.max_pairs_per_request,)

    def __post_init__(self) -> None:
        check_chunk_sizes(self.chunk_sizes)
        if self.max_in_flight < 1 or self.retries < 0 or not self.timeout_s > 0:
            raise ValueError("max_in_flight >= 1, retries >= 0 and timeout_s > 0 are required")


@dataclass(frozen=True)
class WorldDescription:
    """A validated DescribeWorld reply."""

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

    @property
    def all_features(self) -> tuple[str, ...]:
        return self.features + self.extra_features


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
    )


def _key(row: np.ndarray) -> bytes:
    return np.ascontiguousarray(row, dtype=np.float32).tobytes()


class WorldConnection:
    """One channel to a WorldService endpoint, its description and its cached environment sets.

    Shared by every `RemoteWorld` of the endpoint (they differ only in their active features).
    Pickles as its endpoint and options (a Ray worker dials its own channel).
    """

    def __init__(
        self,
        endpoint: str,
        *,
        token: str | None = None,
        root_certificates: bytes | None = None,
        max_message_bytes: int = 64 * 1024 * 1024,
    ) -> None:
        self.endpoint = endpoint
        self._token = token
        self._root_certificates = root_certificates
        self._max_message_bytes = max_message_bytes
        options = [
            ("grpc.max_receive_message_length", max_message_bytes),
            ("grpc.max_send_message_length", max_message_bytes),
            # A world that restarts is found again within a second or two (gRPC's default waits up to 120 s).
            ("grpc.initial_reconnect_backoff_ms", 200),
            ("grpc.min_reconnect_backoff_ms", 200),
            ("grpc.max_reconnect_backoff_ms", 1000),
        ]
        if root_certificates is not None:
            credentials = grpc.ssl_channel_credentials(root_certificates=root_certificates)
            self._channel = grpc.secure_channel(endpoint, credentials, options=options)
        else:
            self._channel = grpc.insecure_channel(endpoint, options=options)
        self.stub = world_pb2_grpc.WorldServiceStub(self._channel)
        self._lock = threading.Lock()
        self._sets: dict[str, NDArray[np.float32]] = {}
        self._difficulty: NDArray[np.float64] | None = None
        self._index: dict[str, dict[bytes, int]] = {}
        self._description: WorldDescription | None = None

    def __reduce__(self) -> tuple[Callable[..., WorldConnection], tuple[str, str | None, bytes | None, int]]:
        return (
            _reconnect,
            (self.endpoint, self._token, self._root_certificates, self._max_message_bytes),
        )

    def close(self) -> None:
        self._channel.close()

    @property
    def metadata(self) -> tuple[tuple[str, str], ...]:
        return (("authorization", f"Bearer {self._token}"),) if self._token else ()

    # --- calls ------------------------------------------------------------------------------------

    def timeout(self, limit: float) -> float:
        """The timeout of the next call: at most `limit`, never past the caller's deadline."""
        deadline = _DEADLINE.get()
        if deadline is None:
            return limit
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise WorldDeadlineExceeded(f"the call's deadline passed before world endpoint {self.endpoint} answered")
        return min(limit, remaining)

    def failure(self, error: grpc.RpcError, method: str) -> Exception:
        """The library exception of a failed call to the world."""
        code, details = error.code(), (error.details() or "")[:500]
        where = f"world endpoint {self.endpoint}"
        if code == grpc.StatusCode.UNAVAILABLE:
            return WorldUnavailable(f"{where} is unavailable ({method}): {details}")
        if code == grpc.StatusCode.DEADLINE_EXCEEDED:
            return WorldDeadlineExceeded(f"{where} did not answer {method} in time")
        if code == grpc.StatusCode.INVALID_ARGUMENT:
            return InvalidArgument(f"{where} rejected the request ({method}): {details}")
        return WorldReplyError(f"{where} failed {method}: {code.name}: {details}")

    def call(self, method: str, request: Message, limit: float = 30.0, retries: int = 4) -> Any:
        """A unary call with retries on UNAVAILABLE (every WorldService call is idempotent); the reply
        of the stub's method named `method` (Any: the method is picked by name)."""
        return self.retrying(
            method,
            retries,
            lambda: getattr(self.stub, method)(request, timeout=self.timeout(limit), metadata=self.metadata),
        )

    def retrying[R](self, method: str, retries: int, attempt: Callable[[], R]) -> R:
        """`attempt()`, tried again (with `backoff`) up to `retries` times while the world answers
        UNAVAILABLE; any other failure, or the last, raised as the library exception of `method`."""
        for number in range(retries + 1):
            try:
                return attempt()
            except grpc.RpcError as error:
                if error.code() != grpc.StatusCode.UNAVAILABLE or number == retries:
                    raise self.failure(error, method) from None
                log.warning("world endpoint %s unavailable, retrying %s (%d)", self.endpoint, method, number + 1)
                backoff(number)
        raise AssertionError("unreachable")

    @property
    def description(self) -> WorldDescription:
        with self._lock:
            if self._description is None:
                self._description = describe_reply(self.call("DescribeWorld", wpb.DescribeWorldRequest()))
            return self._description

    def environments(self, name: str) -> NDArray[np.float32]:
        """One of the world's sets (N, D) float32, fetched page by page once and cached."""
        description = self.description
        with self._lock:
            if name not in self._sets:
                self._sets[name], difficulty = self._fetch(name, description)
                if name == "candidate":
                    self._difficulty = difficulty
                self._index[name] = {_key(row): i for i, row in enumerate(self._sets[name])}
            return self._sets[name]

    def _fetch(
        self, name: str, description: WorldDescription
    ) -> tuple[NDArray[np.float32], NDArray[np.float64] | None]:
        size = dict(description.set_sizes)[name]
        width = len(description.environment_fields)
        rows: list[NDArray[np.float32]] = []
        scores: list[NDArray[np.float64]] = []
        while sum(len(r) for r in rows) < size:
            offset = sum(len(r) for r in rows)
            request = wpb.GetEnvironmentsRequest(environment_set=SETS[name], offset=offset, limit=PAGE_SIZE)
            page: wpb.GetEnvironmentsResponse = self.call("GetEnvironments", request)
            if page.offset != offset or not 1 <= page.count <= size - offset or len(page.values) != page.count * width:
                raise WorldReplyError(
                    f"world endpoint {self.endpoint} sent a malformed page of its {name} set at offset {offset} "
                    f"(offset {page.offset}, count {page.count}, {len(page.values)} values for {width} fields)"
                )
            values = np.asarray(page.values, dtype=np.float64).reshape(page.count, width)
            if not np.isfinite(values).all():
                raise WorldReplyError(f"world endpoint {self.endpoint} sent non-finite {name} environments")
            rows.append(values.astype(np.float32))
            if name == "candidate" and description.has_difficulty:
                if len(page.difficulty) != page.count or not np.isfinite(page.difficulty).all():
                    raise WorldReplyError(f"world endpoint {self.endpoint} sent malformed difficulty scores")
                scores.append(np.asarray(page.difficulty, np.float64))
        return np.concatenate(rows), (np.concatenate(scores) if scores else None)

    def difficulty_of(self, tasks: np.ndarray) -> NDArray[np.float64]:
        self.environments("candidate")  # fetched (with the scores) on first use
        index = self._index["candidate"]
        missing = [i for i, row in enumerate(tasks) if _key(row) not in index]
        if missing:
            raise InvalidArgument(f"environment {missing[0]} is not one of the world's candidates: no difficulty score")
        scores = self._difficulty
        assert scores is not None  # fetched with the candidates (`difficulty` is None without them)
        return scores[[index[_key(row)] for row in tasks]]

    def environment_source(self, tasks: np.ndarray) -> wpb.PlanEnvironments:
        """Environments as indices into a set of the world's already fetched sets, else by value."""
        with self._lock:
            cached = list(self._index.items())
        keys = [_key(row) for row in tasks]
        for name, index in cached:
            if all(k in index for k in keys):
                return wpb.PlanEnvironments(
                    indices=wpb.EnvironmentIndices(environment_set=SETS[name], indices=[index[k] for k in keys])
                )
        return wpb.PlanEnvironments(values=wpb.EnvironmentValues(values=np.asarray(tasks, np.float64).ravel()))


def _reconnect(
    endpoint: str, token: str | None, root_certificates: bytes | None, max_message_bytes: int
) -> WorldConnection:
    return WorldConnection(
        endpoint, token=token, root_certificates=root_certificates, max_message_bytes=max_message_bytes
    )


def backoff(attempt: int) -> None:
    """Sleep before retry `attempt` + 1 (0.2 s, doubling, at most 2 s), never past the deadline."""
    pause = min(2.0, 0.2 * 2**attempt)
    deadline = _DEADLINE.get()
    if deadline is not None:
        pause = min(pause, max(0.0, deadline - time.monotonic()))
    time.sleep(pause)


def _plan_rows(
    connection: WorldConnection,
    planner: RemotePlanner,
    request: wpb.PlanRequest,
    num_rows: int,
    num_violations: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Send one Plan request and gather its streamed blocks: (sums (R, F), violation counts (R, V))."""
    num_features = len(request.features)

    def gather() -> tuple[np.ndarray, np.ndarray, int]:
        sums = np.empty((num_rows, num_features))
        counts = np.empty((num_rows, num_violations))
        done = 0
        stream = connection.stub.Plan(
            request, timeout=connection.timeout(planner.timeout_s), metadata=connection.metadata
        )
        for block in stream:
            check_block(connection.endpoint, block, done, num_rows, tuple(request.features), num_violations)
            rows = slice(done, done + block.num_rows)
            sums[rows] = np.asarray(block.feature_sums).reshape(block.num_rows, num_features)
            counts[rows] = np.asarray(block.violation_counts).reshape(block.num_rows, num_violations)
            done += block.num_rows
        return sums, counts, done

    # A stream cut short by UNAVAILABLE is planned again from its first row (Plan is idempotent).
    sums, counts, done = connection.retrying("Plan", planner.retries, gather)
    if done != num_rows:
        raise WorldReplyError(f"world endpoint {connection.endpoint} answered {done} of {num_rows} planned rows")
    bad = ~np.isfinite(sums)
    if bad.any() or not np.isfinite(counts).all():
        row = int(np.argwhere(bad)[0][0]) if bad.any() else 0
        raise WorldReplyError(f"world endpoint {connection.endpoint} answered non-finite numbers (row {row})")
    if (counts < 0).any():
        raise WorldReplyError(f"world endpoint {connection.endpoint} answered negative violation counts")
    return sums, counts


def check_block(
    endpoint: str, block: wpb.PlanResponse, done: int, num_rows: int, features: tuple[str, ...], num_violations: int
) -> None:
    """WorldReplyError unless a PlanResponse block continues the reply with well-formed arrays."""
    where = f"world endpoint {endpoint}"
    if tuple(block.features) != features:
        raise WorldReplyError(f"{where} answered feature(s) {list(block.features)[:20]}, asked for {list(features)}")
    if block.first_row != done or not 1 <= block.num_rows <= num_rows - done:
        raise WorldReplyError(
            f"{where} sent rows {block.first_row}..{block.first_row + block.num_rows - 1} "
            f"where rows {done}..{num_rows - 1} were due"
        )
    if len(block.feature_sums) != block.num_rows * len(features):
        raise WorldReplyError(
            f"{where} sent {len(block.feature_sums)} feature sums for {block.num_rows} rows x {len(features)} features"
        )
    if len(block.violation_counts) != block.num_rows * num_violations:
        raise WorldReplyError(
            f"{where} sent {len(block.violation_counts)} violation counts for {block.num_rows} rows x "
            f"{num_violations} violations"
        )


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
            raise InvalidArgument(f"feature {name[:64]!r} is already active")
        return replace(self, features=self.features + (name,))

    # --- environments ------------------------------------------------------------------------------

    def check_tasks(self, tasks: ArrayLike) -> None:
        """Shapes and finiteness only: what else makes an environment valid is the world's to say
        (it answers INVALID_ARGUMENT to Plan)."""
        array = np.asarray(tasks)
        if array.ndim != 2 or array.shape[1] != self.task_dim:
            raise InvalidArgument(f"environments of {self.name} have {self.task_dim} numbers, got shape {array.shape}")

    def initial_tasks(self) -> NDArray[np.float32]:
        return self.connection.environments("initial").copy()

    def devel_tasks(self) -> NDArray[np.float32]:
        return self.connection.environments("candidate")

    def deploy_tasks(self) -> NDArray[np.float32]:
        if dict(self.description.set_sizes)["deploy"] < 1:
            raise PreconditionFailed(f"world {self.name} has no deploy environments: it cannot be evaluated")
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
        blocks = [(start, min(start + size, len(tasks))) for start in range(0, len(tasks), size)]

        def request(start: int, stop: int) -> wpb.PlanRequest:
            return wpb.PlanRequest(
                features=self.description.all_features,
                weights=self._all_feature_weights(weights[start:stop]).ravel(),
                environments=self.connection.environment_source(tasks[start:stop]),
                layout=wpb.PLAN_LAYOUT_PAIRS,
            )

        jobs: list[PlanJob] = [(request, b, b[1] - b[0]) for b in blocks]
        sums, counts = self._run(planner, jobs, len(tasks), progress)
        return self._outputs(sums, counts)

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

        def request(start: int, stop: int) -> wpb.PlanRequest:
            return wpb.PlanRequest(
                features=self.description.all_features,
                weights=all_weights,
                environments=self.connection.environment_source(tasks[start:stop]),
                layout=wpb.PLAN_LAYOUT_PRODUCT,
            )

        jobs: list[PlanJob] = [(request, b, (b[1] - b[0]) * num_weights) for b in blocks]
        sums, counts = self._run(planner, jobs, len(tasks) * num_weights, progress)
        return self._outputs(sums, counts)

    def _all_feature_weights(self, weights: np.ndarray) -> NDArray[np.float64]:
        # The world is asked for every feature's sum; inactive features get weight 0 in the reward.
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
    ) -> tuple[np.ndarray, np.ndarray]:
        planner = planner or self.planner
        num_violations = len(self.violation_names)
        context = contextvars.copy_context()  # the deadline reaches the request threads
        done = 0
        lock = threading.Lock()

        def run(job: PlanJob) -> tuple[np.ndarray, np.ndarray]:
            nonlocal done
            make, (start, stop), rows = job
            result = _plan_rows(self.connection, planner, make(start, stop), rows, num_violations)
            with lock:
                done += rows
                if progress is not None:
                    progress(done, total_rows)
            return result

        with ThreadPoolExecutor(max_workers=min(planner.max_in_flight, len(jobs))) as pool:
            futures = [pool.submit(context.copy().run, run, job) for job in jobs]
            try:
                parts = [f.result() for f in futures]
            except BaseException:
                for f in futures:
                    f.cancel()  # stop asking the world: nothing queued is sent
                raise
        sums = np.concatenate([p[0] for p in parts])
        counts = np.concatenate([p[1] for p in parts])
        return sums, counts

    def _outputs(self, sums: np.ndarray, counts: np.ndarray) -> PlanOutputs:
        columns = [self.description.all_features.index(f) for f in self.features]
        features = sums[:, columns].astype(np.float32)
        controls = sums.astype(np.float32)[:, None, :]
        states = np.zeros((len(sums), 1, 0), np.float32)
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
        reply: wpb.RenderEnvironmentResponse = self.connection.call("RenderEnvironment", request, limit=60.0)
        return reply.png

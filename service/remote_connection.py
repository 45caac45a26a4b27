"""One channel to a WorldService endpoint: its calls, its description and its cached sets, and the
check that the world behind it is still the one first described.

Environments of the world's own sets travel to it as indices into those sets, so the service must
know that the sets have not changed. A world may restart (and come back different) at any time:
whenever the channel has lost its connection (gRPC connectivity left READY), or a call found the
world UNAVAILABLE, the next call first describes the world again and fetches every set it holds
again; a world whose description or sets differ (to the bit) is refused with `WorldReplyError`
(FAILED_PRECONDITION), on that call and every later one, until the original world is back.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

import grpc
import numpy as np
from google.protobuf.message import Message
from numpy.typing import NDArray

from ard_pp.errors import InvalidInputError
from ard_pp_service.ard.v1 import world_pb2 as wpb
from ard_pp_service.ard.v1 import world_pb2_grpc
from ard_pp_service.remote_calls import WorldReplyError, failure, retrying, timeout
from ard_pp_service.remote_description import SETS, EnvironmentSet, WorldDescription, describe_reply, fetch_set
from ard_pp_service.remote_settings import WorldCallPolicy

log = logging.getLogger(__name__)


def environment_key(row: NDArray[Any]) -> bytes:
    """How an environment is recognised as a member of a set: its float32 bytes."""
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
        policy: WorldCallPolicy | None = None,
    ) -> None:
        self.endpoint = endpoint
        self.policy = policy if policy is not None else WorldCallPolicy()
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
        self._lock = threading.RLock()  # description and sets; re-verification runs under it
        self._sets: dict[str, EnvironmentSet] = {}
        self._index: dict[str, dict[bytes, int]] = {}
        self._description: WorldDescription | None = None
        # Connection generations: bumped when the channel loses the connection it had (it left
        # READY), or when a call found the world UNAVAILABLE; `_verified` is the last one checked.
        self._state_lock = threading.Lock()
        self._generation = 0
        self._verified = 0
        self._ready = False
        self._channel.subscribe(self._on_connectivity, try_to_connect=False)

    def __reduce__(
        self,
    ) -> tuple[Callable[..., WorldConnection], tuple[str, str | None, bytes | None, int, WorldCallPolicy]]:
        return (
            _reconnect,
            (self.endpoint, self._token, self._root_certificates, self._max_message_bytes, self.policy),
        )

    def close(self) -> None:
        self._channel.unsubscribe(self._on_connectivity)
        self._channel.close()

    @property
    def metadata(self) -> tuple[tuple[str, str], ...]:
        return (("authorization", f"Bearer {self._token}"),) if self._token else ()

    # --- is it still the same world? ----------------------------------------------------------------

    def _on_connectivity(self, state: grpc.ChannelConnectivity) -> None:
        with self._state_lock:
            if state == grpc.ChannelConnectivity.READY:
                self._ready = True
            elif self._ready:  # the connection is gone: whatever answers next may be another process
                self._ready = False
                self._generation += 1

    @property
    def generation(self) -> int:
        """How many times the channel lost its connection (left READY) or a call found the world
        unavailable: each time, the next call checks the world again."""
        with self._state_lock:
            return self._generation

    @property
    def needs_check(self) -> bool:
        """Whether the next call first checks that the world is still the one described (the
        channel lost its connection, or a call found the world unavailable, since the last check)."""
        with self._state_lock:
            return self._generation != self._verified

    def _suspect(self) -> None:
        """The world answered UNAVAILABLE: it may be restarting, so check it before trusting it again."""
        with self._state_lock:
            self._generation += 1

    def _check_same_world(self) -> None:
        """Describe the world again and fetch the held sets again if it may have restarted.

        Raises:
          WorldReplyError: the world's description or one of its held sets changed.
        """
        with self._state_lock:
            generation = self._generation
            if generation == self._verified:
                return
        with self._lock:
            with self._state_lock:
                if self._verified >= generation:  # another thread checked meanwhile
                    return
            if self._description is None:  # nothing known yet: nothing to compare
                with self._state_lock:
                    self._verified = max(self._verified, generation)
                return
            log.info("world endpoint %s may have restarted: describing it again", self.endpoint)
            where = f"world endpoint {self.endpoint}"
            described = describe_reply(self._unchecked_call("DescribeWorld", wpb.DescribeWorldRequest()))
            if described != self._description:
                changed = [
                    name
                    for name in WorldDescription.__dataclass_fields__
                    if getattr(described, name) != getattr(self._description, name)
                ]
                raise WorldReplyError(
                    f"{where} describes a different world than before it reconnected (changed: {', '.join(changed)}); "
                    "a world's description and sets must stay the same while the service uses it"
                )
            for name, held in self._sets.items():
                again = fetch_set(self.endpoint, name, described, self._page_fetcher(checked=False))
                if again.digest != held.digest:
                    raise WorldReplyError(
                        f"{where} serves a different {name} set than before it reconnected; "
                        "a world's description and sets must stay the same while the service uses it"
                    )
            with self._state_lock:
                self._verified = max(self._verified, generation)

    # --- calls ------------------------------------------------------------------------------------

    def timeout(self, limit: float) -> float:
        """The timeout of the next call: at most `limit`, never past the caller's deadline."""
        return timeout(self.endpoint, limit)

    def retrying[R](self, method: str, attempt: Callable[[], R]) -> R:
        """`attempt()` under the policy's retries, on the world as first described: checked before
        each attempt and after the answer where the channel reconnected meanwhile."""

        def checked() -> R:
            self._check_same_world()
            result = attempt()
            self._check_same_world()  # the answer may come from a world that restarted during the call
            return result

        return retrying(self.endpoint, method, self.policy, checked, self._suspect)

    def call(self, method: str, request: Message, limit: float | None = None) -> Any:
        """A unary call with the policy's retries (every WorldService call is idempotent); the reply
        of the stub's method named `method` (Any: the method is picked by name). `limit` defaults to
        the policy's `call_timeout_s`."""
        seconds = self.policy.call_timeout_s if limit is None else limit
        return self.retrying(
            method,
            lambda: getattr(self.stub, method)(request, timeout=self.timeout(seconds), metadata=self.metadata),
        )

    def _unchecked_call(self, method: str, request: Message) -> Any:
        """One attempt of a unary call, without the same-world check (the check itself uses it): an
        UNAVAILABLE answer is raised as it is, so that the retry loop around the check retries it."""
        try:
            return getattr(self.stub, method)(
                request, timeout=self.timeout(self.policy.call_timeout_s), metadata=self.metadata
            )
        except grpc.RpcError as error:
            if error.code() == grpc.StatusCode.UNAVAILABLE:
                raise
            raise failure(self.endpoint, error, method) from None

    def _page_fetcher(self, checked: bool) -> Callable[[wpb.GetEnvironmentsRequest], wpb.GetEnvironmentsResponse]:
        def get_page(request: wpb.GetEnvironmentsRequest) -> wpb.GetEnvironmentsResponse:
            page: wpb.GetEnvironmentsResponse = (
                self.call("GetEnvironments", request) if checked else self._unchecked_call("GetEnvironments", request)
            )
            return page

        return get_page

    # --- what the world is --------------------------------------------------------------------------

    @property
    def description(self) -> WorldDescription:
        with self._lock:
            if self._description is None:
                self._description = describe_reply(self.call("DescribeWorld", wpb.DescribeWorldRequest()))
            return self._description

    def environment_set(self, name: str) -> EnvironmentSet:
        """One of the world's sets, fetched page by page on first use and cached."""
        description = self.description
        with self._lock:
            if name not in self._sets:
                held = fetch_set(self.endpoint, name, description, self._page_fetcher(checked=True))
                index: dict[bytes, int] = {}
                for i, row in enumerate(held.tasks):
                    index.setdefault(environment_key(row), i)  # equal in float32: the first one stands for all
                self._sets[name], self._index[name] = held, index
            return self._sets[name]

    def environments(self, name: str) -> NDArray[np.float32]:
        """One of the world's sets (N, D) float32, fetched page by page once and cached."""
        return self.environment_set(name).tasks

    def difficulty_of(self, tasks: NDArray[Any]) -> NDArray[np.float64]:
        """The world's difficulty score of each of `tasks` (B, D), candidates of its set.

        Raises:
          InvalidInputError: an environment that is not one of the world's candidates.
        """
        scores = self.environment_set("candidate").difficulty  # fetched (with the scores) on first use
        index = self._index["candidate"]
        missing = [i for i, row in enumerate(tasks) if environment_key(row) not in index]
        if missing:
            raise InvalidInputError(
                f"environment {missing[0]} is not one of the world's candidates: no difficulty score",
                field=f"environments[{missing[0]}]",
            )
        assert scores is not None  # fetched with the candidates of a world that has them
        return scores[[index[environment_key(row)] for row in tasks]]

    def environment_source(self, tasks: NDArray[Any]) -> wpb.PlanEnvironments:
        """Environments as indices into one of the world's already fetched sets, else by value (the
        float32 values widened to double)."""
        with self._lock:
            cached = list(self._index.items())
        keys = [environment_key(row) for row in tasks]
        for name, index in cached:
            if all(k in index for k in keys):
                return wpb.PlanEnvironments(
                    indices=wpb.EnvironmentIndices(environment_set=SETS[name], indices=[index[k] for k in keys])
                )
        values = np.asarray(tasks, np.float32).astype(np.float64).ravel()
        return wpb.PlanEnvironments(values=wpb.EnvironmentValues(values=values))


def _reconnect(
    endpoint: str, token: str | None, root_certificates: bytes | None, max_message_bytes: int, policy: WorldCallPolicy
) -> WorldConnection:
    return WorldConnection(
        endpoint, token=token, root_certificates=root_certificates, max_message_bytes=max_message_bytes, policy=policy
    )

"""Calling a world: the errors a call ends in, the caller's deadline, and the one retry loop.

The errors are the library's (`ard_pp.errors.WorldError` and `InvalidInputError`), so that the
library's world contract never raises a service exception; `handlers.status_of` maps them to
status codes: a retryable `WorldError` is UNAVAILABLE, `WorldDeadlineExceeded` DEADLINE_EXCEEDED,
any other `WorldError` FAILED_PRECONDITION, `InvalidInputError` INVALID_ARGUMENT.

Deadlines: a caller sets `planning_deadline(seconds)` (the service does, from its own call's
deadline); no request to the world outlives it, and none is started after it.
"""

from __future__ import annotations

import contextlib
import contextvars
import logging
import time
from collections.abc import Callable, Iterator

import grpc

from ard_pp.errors import InvalidInputError, WorldError
from ard_pp_service.remote_settings import WorldCallPolicy

log = logging.getLogger(__name__)

# Absolute time.monotonic() by which planning must be done (None: no deadline).
_DEADLINE: contextvars.ContextVar[float | None] = contextvars.ContextVar("ard_plan_deadline", default=None)


class WorldUnavailable(WorldError):
    """The world endpoint cannot be reached (UNAVAILABLE) after the policy's retries; later may succeed."""

    def __init__(self, message: str) -> None:
        super().__init__(message, retryable=True)


class WorldReplyError(WorldError):
    """The world answered against the contract, or refused a call for another reason than bad
    input, or is not the world it was (FAILED_PRECONDITION)."""

    def __init__(self, message: str) -> None:
        super().__init__(message, retryable=False)


class WorldDeadlineExceeded(WorldError):
    """The world did not answer within the call's deadline or the policy's timeout (DEADLINE_EXCEEDED)."""

    def __init__(self, message: str) -> None:
        super().__init__(message, retryable=True)


@contextlib.contextmanager
def planning_deadline(seconds: float | None) -> Iterator[None]:
    """Within the block (and in contexts copied from it), world calls end `seconds` from now."""
    token = _DEADLINE.set(None if seconds is None else time.monotonic() + seconds)
    try:
        yield
    finally:
        _DEADLINE.reset(token)


def timeout(endpoint: str, limit: float) -> float:
    """The timeout of the next call: at most `limit`, never past the caller's deadline.

    Raises:
      WorldDeadlineExceeded: the deadline has passed (nothing is sent).
    """
    deadline = _DEADLINE.get()
    if deadline is None:
        return limit
    remaining = deadline - time.monotonic()
    if remaining <= 0:
        raise WorldDeadlineExceeded(f"the call's deadline passed before world endpoint {endpoint} answered")
    return min(limit, remaining)


def failure(endpoint: str, error: grpc.RpcError, method: str) -> Exception:
    """The library exception of a failed call to the world (the table in docs/remote-worlds.md)."""
    code, details = error.code(), (error.details() or "")[:500]
    where = f"world endpoint {endpoint}"
    if code == grpc.StatusCode.UNAVAILABLE:
        return WorldUnavailable(f"{where} is unavailable ({method}): {details}")
    if code == grpc.StatusCode.DEADLINE_EXCEEDED:
        return WorldDeadlineExceeded(f"{where} did not answer {method} in time")
    if code == grpc.StatusCode.INVALID_ARGUMENT:
        return InvalidInputError(f"{where} rejected the request ({method}): {details}")
    return WorldReplyError(f"{where} failed {method}: {code.name}: {details}")


def pause(policy: WorldCallPolicy, attempt: int) -> None:
    """Sleep before retry `attempt` + 1 (the policy's backoff), never past the deadline."""
    seconds = policy.pause(attempt)
    deadline = _DEADLINE.get()
    if deadline is not None:
        seconds = min(seconds, max(0.0, deadline - time.monotonic()))
    time.sleep(seconds)


def retrying[R](
    endpoint: str,
    method: str,
    policy: WorldCallPolicy,
    attempt: Callable[[], R],
    on_unavailable: Callable[[], None] | None = None,
) -> R:
    """`attempt()`, tried again (with the policy's backoff) up to `policy.retries` times while the
    world answers UNAVAILABLE; any other failure, or the last, raised as the library exception of
    `method`. `on_unavailable` is told of each UNAVAILABLE answer (the world may be restarting)."""
    for number in range(policy.retries + 1):
        try:
            return attempt()
        except grpc.RpcError as error:
            if error.code() == grpc.StatusCode.UNAVAILABLE and on_unavailable is not None:
                on_unavailable()
            if error.code() != grpc.StatusCode.UNAVAILABLE or number == policy.retries:
                raise failure(endpoint, error, method) from None
            log.warning("world endpoint %s unavailable, retrying %s (%d)", endpoint, method, number + 1)
            pause(policy, number)
    raise AssertionError("unreachable")

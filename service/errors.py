"""The service's exceptions, one per status code, and how request values are echoed in messages.

Only these (and pydantic's validation errors) become client-facing codes; any other exception is a
bug of ours and comes back as INTERNAL (and is logged), so clients can tell their mistakes from ours.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

MAX_ECHO = 64  # characters of a request value repeated in a message
MAX_MESSAGE = 2000  # characters of a status message (gRPC's metadata limit is 16 KiB)


class InvalidArgument(ValueError):
    """The request is malformed or names things that do not exist (INVALID_ARGUMENT).

    Attributes:
      field: the request field at fault, as a dotted path ("config.beta"), or "" where unknown.
    """

    def __init__(self, message: str, field: str = "") -> None:
        super().__init__(message)
        self.field = field


class NotFound(Exception):
    """No such session for this caller (NOT_FOUND)."""


class PreconditionFailed(Exception):
    """The session is not in a state for this call (FAILED_PRECONDITION)."""


class VersionConflict(Exception):
    """expected_version is stale (ABORTED)."""


class RequestIdReused(Exception):
    """A request id came back with different content (ALREADY_EXISTS)."""


class Cancelled(Exception):
    """The client went away; the computation stopped early (CANCELLED)."""


def echo(value: object) -> str:
    """`value` quoted for a message, cut to MAX_ECHO characters (a 100 KiB id is not repeated whole)."""
    text = str(value)
    if len(text) > MAX_ECHO:
        return repr(text[:MAX_ECHO]) + f"... ({len(text)} characters)"
    return repr(text)


@contextlib.contextmanager
def invalid_input() -> Iterator[None]:
    """Within the block, the library's ValueErrors are about the request: InvalidArgument."""
    try:
        yield
    except InvalidArgument:
        raise
    except ValueError as error:
        raise InvalidArgument(str(error)) from error

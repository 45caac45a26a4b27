"""The service's exceptions, one per status code, how request values are echoed in messages, and
how the request fields at fault are named.

Only these, pydantic's validation errors and the library's `ValueError`s (bad input, by the library's
contract: `ard_pp.errors`) become client-facing codes; any other exception is a bug of ours and
comes back as INTERNAL (and is logged), so clients can tell their mistakes from ours.

Field paths name the offending request field in the request's own (proto) field names, as
google.rpc.BadRequest's field violations do: dots between fields, `[i]` for an element of a
repeated field, `["key"]` for a map entry (`config.prior_low`, `environments[2].environment.task`,
`weights[0].weights["speed"]`).
"""

from __future__ import annotations

import json
from collections.abc import Sequence

MAX_ECHO = 64  # characters of a request value repeated in a message (or a map key in a field path)
MAX_MESSAGE = 2000  # characters of a status message (gRPC's metadata limit is 16 KiB)
MAX_FIELD_PATH = 256  # characters of a field path in a BadRequest (map keys in it are cut to MAX_ECHO)


class InvalidArgument(ValueError):
    """The request is malformed or names things that do not exist (INVALID_ARGUMENT).

    Attributes:
      field: the request field at fault, as a dotted path ("config.beta"), or "" where unknown.
    """

    def __init__(self, message: str, field: str = "") -> None:
        super().__init__(message)
        self.field = field

    @classmethod
    def at(cls, field: str, error: ValueError) -> InvalidArgument:
        """`error` (the library's or a world's refusal of the value at request field `field`) as an
        InvalidArgument naming that field."""
        return cls(str(error), field)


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


def echo_all(values: Sequence[object], limit: int = 10) -> str:
    """The first `limit` of `values`, each echoed (`echo`), as a list for a message."""
    shown = ", ".join(echo(v) for v in values[:limit])
    more = f", ... ({len(values)} in all)" if len(values) > limit else ""
    return f"[{shown}{more}]"


def key_path(field: str, key: str) -> str:
    """The path of entry `key` of map field `field` (`proxy["lava"]`), the key cut to MAX_ECHO."""
    shown = key if len(key) <= MAX_ECHO else key[:MAX_ECHO] + "..."
    return f"{field}[{json.dumps(shown, ensure_ascii=False)}]"


def join_path(prefix: str, field: str) -> str:
    """`field` (relative, "" for the prefix itself) below `prefix`: `join_path("config", "beta")`."""
    if not prefix or not field:
        return prefix or field
    return prefix + field if field.startswith("[") else f"{prefix}.{field}"

"""The studio's refusals: an HTTP status, a message and the offending field, answered as
`{"error": {"message", "field"}}` (docs/studio-api.md)."""

from __future__ import annotations

from typing import Any


class ApiError(Exception):
    """A refused request.

    Attributes:
      status: the HTTP status.
      message: what went wrong, reason first.
      field: the offending request field as a dotted path ("body.proxy.lava", "query.environment_id"),
        or None.
    """

    def __init__(self, status: int, message: str, field: str | None = None) -> None:
        super().__init__(message)
        self.status = status
        self.message = message
        self.field = field

    def body(self) -> dict[str, Any]:
        return error_body(self.message, self.field)


def error_body(message: str, field: str | None = None) -> dict[str, Any]:
    return {"error": {"message": message, "field": field}}

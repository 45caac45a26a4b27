"""Bearer-token authentication shared by the RewardDesign service and `ard world serve`."""

from __future__ import annotations

import hashlib
import hmac

import grpc

# The details of every UNAUTHENTICATED answer, from either server.
UNAUTHENTICATED_DETAILS = "missing or invalid token (authorization: Bearer ...)"


class Authenticator:
    """Bearer tokens from the `authorization` metadata; the owner of a session is its token's hash."""

    def __init__(self, tokens: list[str]) -> None:
        self.tokens = [t for t in tokens if t]

    def owner(self, context: grpc.ServicerContext | grpc.aio.ServicerContext) -> str | None:
        """The caller's owner id (sync or asyncio server), or None when authentication fails."""
        if not self.tokens:
            return ""
        metadata = dict(context.invocation_metadata() or ())
        header = metadata.get("authorization", "")
        if not header.startswith("Bearer "):
            return None  # the scheme is required (RFC 6750)
        token = header.removeprefix("Bearer ").strip()
        if not token or not any(hmac.compare_digest(token, t) for t in self.tokens):
            return None
        return hashlib.sha256(token.encode()).hexdigest()

"""Who is calling, and what they may touch.

Bearer tokens only (`Authorization: Bearer TOKEN`), never cookies, so a page of another site cannot
make an authenticated request through the browser. The admin token is the studio's own (printed at
start or given); participant tokens are looked up in the store (their sha256 digests). Besides, every
state-changing request must be JSON and, where the browser names its Origin, come from the studio's
own origin (`check_csrf`): a second guard, should a token ever leak into a cross-site page.
"""

from __future__ import annotations

import hmac
from dataclasses import dataclass
from typing import Annotated, Literal

from fastapi import Depends, Request

from ard_pp_studio.context import StudioContext, studio_of
from ard_pp_studio.errors import ApiError

# The owner the store records for designs the admin creates (participants: their participant id).
ADMIN_OWNER = "admin"
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
UNAUTHENTICATED = "missing or invalid token (Authorization: Bearer ...)"


@dataclass(frozen=True)
class Caller:
    """An authenticated caller: the admin, or a participant (with their id and study)."""

    kind: Literal["admin", "participant"]
    participant_id: str | None = None
    study_id: str | None = None

    @property
    def is_admin(self) -> bool:
        return self.kind == "admin"

    @property
    def owner(self) -> str:
        """The owner id of the designs this caller creates."""
        return ADMIN_OWNER if self.participant_id is None else self.participant_id


def bearer_token(request: Request) -> str | None:
    header = request.headers.get("authorization", "")
    scheme, _, token = header.partition(" ")
    if scheme.lower() != "bearer" or not token.strip():
        return None
    return token.strip()


async def authenticate(request: Request, studio: Annotated[StudioContext, Depends(studio_of)]) -> Caller:
    """The caller of a request (a FastAPI dependency); 401 without a valid token. Asynchronous, as
    every dependency here: FastAPI runs a plain function's dependency on a worker thread, two thread
    hops per request (the participants' token lookup is one indexed SQLite read, as check_design's)."""
    token = bearer_token(request)
    if token is None:
        raise ApiError(401, UNAUTHENTICATED)
    if hmac.compare_digest(token.encode(), studio.settings.admin_token.encode()):
        return Caller("admin")
    participant = studio.store.participant_by_token(token)
    if participant is None:
        raise ApiError(401, UNAUTHENTICATED)
    return Caller("participant", participant.participant_id, participant.study_id)


async def require_admin(caller: Annotated[Caller, Depends(authenticate)]) -> Caller:
    """The admin (a FastAPI dependency); 403 for a participant."""
    if not caller.is_admin:
        raise ApiError(403, "only the studio's admin may do this")
    return caller


def check_design(caller: Caller, studio: StudioContext, design_id: str) -> str | None:
    """Refuse (403) a participant a design that is not theirs; returns the design's owner (None for a
    service session the studio never recorded, which only the admin may open)."""
    owner = studio.store.design_owner(design_id)
    if not caller.is_admin and owner != caller.participant_id:
        raise ApiError(403, "this design belongs to someone else", "path.design_id")
    return owner


AdminCaller = Annotated[Caller, Depends(require_admin)]
AnyCaller = Annotated[Caller, Depends(authenticate)]


def own_origin(request: Request) -> str:
    """The origin the page was served from, as the browser names it: scheme://host[:port]."""
    return f"{request.url.scheme}://{request.headers.get('host', '')}".lower()


def check_csrf(request: Request) -> ApiError | None:
    """Why a state-changing request is refused (403), or None: it must say it is JSON (a plain HTML
    form cannot), and a browser's Origin, when sent, must be the studio's own."""
    if request.method in SAFE_METHODS:
        return None
    media_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if media_type != "application/json":
        return ApiError(403, f"state-changing requests must be application/json, not {media_type or 'none'!r}")
    origin = request.headers.get("origin")
    if origin is not None and origin.lower() != own_origin(request):
        return ApiError(403, f"cross-origin request refused (Origin {origin[:64]!r})")
    return None

"""The studio's ASGI application: `create_app(settings)`.

It assembles the API routers (designs: routes; studies: study_routes), the static front end at `/`
(studio/static: index.html and ES modules), the JSON error shape of docs/studio-api.md, the CSRF
guard of state-changing requests and the security headers of every answer. The service client and
the store are opened in the lifespan, inside the server's event loop.
"""

from __future__ import annotations

import logging
import os
from collections.abc import AsyncIterator, MutableMapping, Sequence
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.responses import Response
from starlette.staticfiles import StaticFiles
from starlette.types import ASGIApp, Receive, Scope, Send

from ard_pp_studio import routes, study_routes
from ard_pp_studio.auth import SAFE_METHODS, check_csrf
from ard_pp_studio.context import StudioContext, StudioSettings
from ard_pp_studio.errors import ApiError, error_body
from ard_pp_studio.rpc import ServiceClient
from ard_pp_studio.storage import StudioStore

logger = logging.getLogger(__name__)

STATIC = Path(__file__).parent / "static"
# The largest request body taken (a design's JSON is a few kilobytes).
MAX_BODY_BYTES = 1024 * 1024
# Only the studio's own files: no inline scripts or styles, no framing, no plugins. Images may be
# data: URLs (Render's PNG fallback arrives as one).
CONTENT_SECURITY_POLICY = (
    "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data:; connect-src 'self'; "
    "font-src 'self'; object-src 'none'; base-uri 'none'; frame-ancestors 'none'; form-action 'self'"
)
SECURITY_HEADERS = [
    (b"content-security-policy", CONTENT_SECURITY_POLICY.encode()),
    (b"x-content-type-options", b"nosniff"),
    (b"referrer-policy", b"no-referrer"),
    (b"x-frame-options", b"DENY"),
    (b"cross-origin-opener-policy", b"same-origin"),
]
# The front end's files by extension (never left to the platform's mimetypes table, which differs
# between systems: a module script served as text/plain is refused by the browser).
CONTENT_TYPES = {
    ".html": "text/html; charset=utf-8",
    ".js": "text/javascript; charset=utf-8",
    ".mjs": "text/javascript; charset=utf-8",
    ".css": "text/css; charset=utf-8",
    ".json": "application/json",
    ".map": "application/json",
    ".svg": "image/svg+xml",
    ".png": "image/png",
    ".ico": "image/x-icon",
    ".txt": "text/plain; charset=utf-8",
    ".woff2": "font/woff2",
}


class FrontEnd(StaticFiles):
    """studio/static with fixed content types; every file revalidated (`no-cache` with its ETag), as
    the ES modules carry no content hash in their names and must never run stale after an upgrade."""

    def file_response(
        self, full_path: Any, stat_result: os.stat_result, scope: Scope, status_code: int = 200
    ) -> Response:
        response = super().file_response(full_path, stat_result, scope, status_code)
        content_type = CONTENT_TYPES.get(Path(str(full_path)).suffix.lower(), "application/octet-stream")
        response.headers["content-type"] = content_type
        response.headers["cache-control"] = "no-cache"
        return response


def check_size(request: Request) -> ApiError | None:
    """Why a request body is refused, or None: a state-changing request must declare its length
    (Content-Length; browsers' fetch and HTTP clients do), at most MAX_BODY_BYTES."""
    if request.method in SAFE_METHODS:
        return None
    length = request.headers.get("content-length")
    if length is None or not length.isdigit():
        return ApiError(411, "a request body needs a Content-Length (chunked bodies are not taken)")
    if int(length) > MAX_BODY_BYTES:
        return ApiError(413, f"request body of {int(length)} bytes; at most {MAX_BODY_BYTES}")
    return None


class Guard:
    """ASGI middleware: refuses cross-site state changes (auth.check_csrf) and bodies without a length
    or too large (check_size), and adds the security headers (and `no-store` on the API's answers)
    to every response, streamed ones included."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        request = Request(scope)
        refusal = check_csrf(request) or check_size(request)
        api = str(scope.get("path", "")).startswith("/api/")

        async def send_with_headers(message: MutableMapping[str, Any]) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                headers.extend(SECURITY_HEADERS)
                if api:
                    headers.append((b"cache-control", b"no-store"))
                message["headers"] = headers
            await send(message)

        if refusal is not None:
            await JSONResponse(refusal.body(), status_code=refusal.status)(scope, receive, send_with_headers)
            return
        await self.app(scope, receive, send_with_headers)


def validation_field(location: Sequence[object]) -> str:
    """A pydantic error location as a dotted path: ("body", "proxy", "lava") -> "body.proxy.lava"."""
    return ".".join(str(part) for part in location)


async def api_error(_: Request, error: Exception) -> Response:
    assert isinstance(error, ApiError)
    return JSONResponse(error.body(), status_code=error.status)


async def invalid_request(_: Request, error: Exception) -> Response:
    """A request body or query refused by its schema: 400 with the first error's message and path."""
    assert isinstance(error, RequestValidationError)
    errors = error.errors()
    first = errors[0] if errors else {"msg": "invalid request", "loc": ()}
    message = str(first["msg"])
    if len(errors) > 1:
        message += f" (and {len(errors) - 1} more)"
    return JSONResponse(error_body(message, validation_field(first["loc"]) or None), status_code=400)


async def http_error(request: Request, error: Exception) -> Response:
    """Starlette's own refusals (unknown path, wrong method) in the studio's shape."""
    assert isinstance(error, StarletteHTTPException)
    message = "not found" if error.status_code == 404 else str(error.detail)
    return JSONResponse(
        error_body(f"{message}: {request.method} {request.url.path[:128]}"),
        status_code=error.status_code,
        headers=error.headers,
    )


def create_app(settings: StudioSettings) -> FastAPI:
    """The studio as an ASGI application over `settings` (serve it with uvicorn)."""

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        store = StudioStore(settings.store_path)
        service = ServiceClient(settings.service, settings.service_token)
        app.state.studio = StudioContext(settings, service, store)
        try:
            yield
        finally:
            await service.close()
            store.close()

    app = FastAPI(title="ard studio", lifespan=lifespan, docs_url=None, redoc_url=None, openapi_url="/api/openapi.json")
    app.add_exception_handler(ApiError, api_error)
    app.add_exception_handler(RequestValidationError, invalid_request)
    app.add_exception_handler(StarletteHTTPException, http_error)
    app.include_router(routes.router)
    app.include_router(study_routes.router)

    @app.api_route("/api/{path:path}", methods=["GET", "POST", "PUT", "DELETE", "PATCH"], include_in_schema=False)
    async def unknown_api(path: str, request: Request) -> Response:
        # Before the front end's mount: an unknown API path (or a known one with another method) is
        # a JSON 404, never a static lookup.
        raise ApiError(404, f"no API call {request.method} /api/{path[:128]}")

    app.mount("/", FrontEnd(directory=STATIC, html=True, check_dir=False), name="static")
    app.add_middleware(Guard)
    return app

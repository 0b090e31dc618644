"""App factory: ``create_app(settings)`` builds everything; nothing happens at import."""

from __future__ import annotations

from contextlib import asynccontextmanager
from pathlib import Path

import logging
import sqlite3

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import FileResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException

from records.rows import NotFound

from .api import build_router
from .api.common import not_found
from .api.public import add_public_routes, consent_gate
from .authority import table as authority_table
from .http.docs import add_docs
from .http.errors import TEXT, http_error, validation_failed, value_refused
from .http.openapi import document, returns
from .http.headers import PAGE_HEADERS
from .runtime import Runtime
from .session.endpoint import ParticipantSockets
from .settings import Settings


def web_dir() -> Path:
    """The browser page's folder, ``web/`` beside ``server/`` in the repository."""
    return Path(__file__).resolve().parent.parent / "web"  # = Path(server.__file__).parent.parent


class _RevalidatedStaticFiles(StaticFiles):
    """The page's modules with ``Cache-Control: no-cache``: a participant mid-study never keeps
    an old ``main.js`` after an update (revalidation is cheap: ETag / Last-Modified)."""

    def file_response(self, *args, **kwargs):
        response = super().file_response(*args, **kwargs)
        response.headers["Cache-Control"] = "no-cache"
        return response


def create_app(settings: Settings, runtime: Runtime | None = None) -> FastAPI:
    rt = runtime or Runtime(settings)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        rt.start()
        if settings.monitor:
            import asyncio

            await asyncio.to_thread(rt.start_monitor)
        try:
            yield
        finally:
            await rt.stop()

    app = FastAPI(title="hsc experiment platform", version="0.1.0", lifespan=lifespan, docs_url=None, redoc_url=None,
                  description="Experimenter API (Bearer token) and the participant WebSocket "
                              "`/ws/participant/{token}` (docs/protocol.md).")
    app.state.runtime = rt

    app.add_exception_handler(NotFound, not_found)  # any route asking for a row that does not exist
    app.add_exception_handler(RequestValidationError, validation_failed)  # 422 with the one error body
    app.add_exception_handler(StarletteHTTPException, http_error)
    if settings.store_target.shared:  # a value PostgreSQL refuses (NUL in text) is the request's fault: 422
        import psycopg

        app.add_exception_handler(psycopg.DataError, value_refused)

    @app.exception_handler(sqlite3.OperationalError)
    async def store_failed(request: Request, exc: sqlite3.OperationalError) -> JSONResponse:
        """A REST write the store could not take (disk full, I/O): 503, and the store is degraded."""
        logging.getLogger("hsc").error("%s %s: the store failed: %s", request.method, request.url.path, exc)
        rt.health.write_failed(exc)
        return JSONResponse({"detail": f"the store could not save this ({exc}); see GET /api/health, free some "
                                       "disk space and retry"}, status_code=503, headers={"Retry-After": "5"})

    async def store_unreachable(request: Request, exc: Exception) -> JSONResponse:
        """PostgreSQL down, restarting, or no pooled connection free in time: 503, never a 500."""
        why = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        logging.getLogger("hsc").warning("%s %s: the store cannot be reached: %s", request.method, request.url.path, why)
        return JSONResponse({"detail": f"the database cannot be reached right now ({why}); retry in a few seconds "
                                       "(GET /api/health says ok once it is back)"},
                            status_code=503, headers={"Retry-After": "5"})

    for unreachable in rt.store.unreachable_errors:  # a shared store's (SQLite: none)
        app.add_exception_handler(unreachable, store_unreachable)
    if settings.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=list(settings.cors_origins),
                           allow_methods=["GET", "POST", "DELETE"], allow_headers=["Authorization", "Content-Type"])
    app.include_router(build_router())
    app.add_middleware(ParticipantSockets)  # the participant WebSocket, /ws/participant/{token}
    web = web_dir()

    @app.get("/p/{token}", tags=["participant pages"], summary="The participant's page (or their consent page first)",
             **returns(None, page_errors=(403,), content={"text/html": TEXT},
                       description="web/participant.html, or web/study.html while consent is due"))
    def participant_page(token: str):
        page = web / "participant.html"
        if not page.is_file():
            return JSONResponse({"detail": f"the participant page is not installed ({page} is missing); "
                                           "the server and its API work without it"}, status_code=503)
        return consent_gate(rt, token, web) or FileResponse(page, media_type="text/html", headers=PAGE_HEADERS)

    @app.get("/dashboard", tags=["pages"], summary="The experimenter dashboard",
             **returns(None, content={"text/html": TEXT}, description="web/dashboard.html"))
    def dashboard_page():
        """The experimenter dashboard (web/dashboard.html; it logs in with the experimenter token)."""
        page = web / "dashboard.html"
        if not page.is_file():
            return JSONResponse({"detail": f"the dashboard is not installed ({page} is missing)"}, status_code=503)
        return FileResponse(page, media_type="text/html", headers=PAGE_HEADERS)

    @app.get("/static/authority.json", tags=["pages"], include_in_schema=False)
    def authority_json() -> JSONResponse:
        """The page's authority table: every registered condition's indicator (studies.conditions)."""
        return JSONResponse(authority_table(), headers={"Cache-Control": "no-cache"})

    add_public_routes(app, web)
    add_docs(app)
    document(app)  # /openapi.json lists every status each route may answer (server.http.openapi)
    app.mount("/static", _RevalidatedStaticFiles(directory=web, check_dir=False), name="static")
    return app

"""The FastAPI application: ``create_app(settings)`` wires settings, sessions, routers and the web page."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import Response

from server import __version__, workers
from server.api import (
    access,
    analysis,
    cexport,
    compare,
    compression,
    docs_assets,
    export,
    ghosts,
    guide,
    imports,
    meta,
    preset_shares,
    recording,
    sessions,
    stream,
    systems,
    timeline,
    web_mount,
    wizard,
    wizard_trials,
)
from server.api import runs as runs_router
from server.api.allow import AllowedMethods
from server.api.limits import BodyLimit, bounded_errors, openapi_with_errors
from server.api.validation import validation_error
from server.auth import privacy
from server.auth.security import AccessGuard, is_loopback
from server.connections import ConnectionBounds, RequestHeads
from server.jobs import heavy
from server.jobs.pool import JobPool
from server.realtime.schedule import Schedule
from server.runs import restore
from server.runs.recorder import RunStore
from server.sessions.errors import SessionError
from server.sessions.manager import SessionManager
from server.settings import Settings
from server.streaming.queue import dumps
from server.streaming.stalled import TransportHandle
from sim_core.runlib.damage import DamagedLibraryError, DamagedRunError


def _json(status: int, content: object, headers: dict[str, str] | None = None) -> Response:
    """A JSON response whose non-finite floats are written as null."""
    return Response(dumps(content), status_code=status, media_type="application/json", headers=headers)


def create_app(settings: Settings | None = None, manager: SessionManager | None = None) -> FastAPI:
    """The lab's ASGI application. Refuses to bind beyond loopback without a token."""
    settings = settings or Settings()
    if not settings.token and not is_loopback(settings.host):
        raise ValueError(f"host {settings.host!r} is beyond loopback: a token is required (--token or IWIP_TOKEN)")
    runs = manager.runs if manager is not None else (RunStore(settings) if settings.runlib else None)
    manager = manager or SessionManager(settings, runs=runs)
    jobs = JobPool(settings.max_jobs, settings.job_workers)
    schedule = Schedule(manager)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        if runs is not None:  # the sessions a dead predecessor left recording (server/runs/restore.py), before
            await asyncio.to_thread(restore.restore_sessions, manager, app.state.access)  # `default` steps
        await schedule.start()
        try:
            yield
        finally:
            jobs.shutdown()
            heavy.shutdown()
            await schedule.stop(keep_runs=True)  # every run left recording, all its rows written: restorable
            if runs is not None:
                await asyncio.to_thread(runs.close)  # writes what is queued

    app = FastAPI(
        title="IWIP Lab",
        version=__version__,
        description="Real-time lab server of the inertia wheel inverted pendulum: sessions, live tuning, streaming, export. See docs/api.md.",
        lifespan=lifespan,
        docs_url=None,  # /docs and /redoc with local assets: server/api/docs_assets.py
        redoc_url=None,
    )
    app.state.settings = settings
    app.state.manager = manager
    app.state.jobs = jobs
    app.state.runs = runs
    app.state.connections = ConnectionBounds.of(settings)  # kept by uvicorn's protocols (server/main.py)
    compression.install(app)  # innermost: gzip of the answers (not WebSockets), server/api/compression.py
    workers.install(app, settings)  # several lab processes: lists and creates across them (inside the guard)
    privacy.install(app, manager)  # inside the guard: refused requests get no browser identity
    app.add_middleware(AllowedMethods, routes=app.router.routes)  # OPTIONS and 405: Allow lists the path's methods
    app.add_middleware(AccessGuard, settings=settings)
    app.add_middleware(TransportHandle)  # WebSockets' own send (BodyLimit passes it through)
    app.add_middleware(
        BodyLimit, max_bytes=settings.max_body_bytes, timeout=settings.body_timeout
    )  # before a body is read
    app.add_middleware(RequestHeads, bounds=app.state.connections)  # outermost: a head reached the app

    _install_error_handlers(app, settings)

    for router in (meta.router, systems.router, sessions.router, export.router, stream.router):
        app.include_router(router)
    app.include_router(wizard.router)
    app.include_router(wizard_trials.router)
    app.include_router(imports.router)
    app.include_router(preset_shares.router)
    app.include_router(compare.router)
    app.include_router(ghosts.router)
    app.include_router(recording.router)
    app.include_router(analysis.router)
    app.include_router(access.router)
    app.include_router(cexport.router)
    app.include_router(runs_router.router)
    app.include_router(runs_router.session_router)
    app.include_router(timeline.router)
    app.include_router(guide.router)
    web_mount.mount_web(app, manager, settings)
    docs_assets.install_docs(app, web_mount.WEB_DIR)
    app.openapi = openapi_with_errors(app.openapi)  # type: ignore[method-assign]
    return app


def _install_error_handlers(app: FastAPI, settings: Settings) -> None:
    """The lab's JSON error answers: a session's refusal, a damaged run or library (409), a body
    that does not validate (422, at most ``settings.max_errors`` errors listed)."""

    @app.exception_handler(SessionError)
    async def session_error(request: Request, exc: SessionError) -> Response:
        return _json(exc.status_code, exc.body(), getattr(exc, "headers", None))

    @app.exception_handler(DamagedRunError)
    async def damaged_run(request: Request, exc: DamagedRunError) -> Response:
        return _json(409, {"detail": exc.message, "run": exc.run_id, "delete": f"DELETE /api/runs/{exc.run_id}"})

    @app.exception_handler(DamagedLibraryError)
    async def damaged_library(request: Request, exc: DamagedLibraryError) -> Response:
        return _json(409, {"detail": exc.message})

    @app.exception_handler(RequestValidationError)
    async def invalid(request: Request, exc: RequestValidationError) -> Response:
        errors = exc.errors()
        clean = validation_error(errors[: settings.max_errors], ()).errors()
        return _json(422, {"detail": bounded_errors(clean, settings.max_errors, total=len(errors))})

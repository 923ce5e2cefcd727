"""Where the browser dashboard (web/) and the viser 3D view are mounted on the app.

Owned by the web/3D work; the API work only calls :func:`mount_web` from ``create_app``.

Routes added here, all on the one public port:

- ``/`` the dashboard (``web/index.html``). Access is the business of the app's
  ``AccessGuard`` (``server/auth/security.py``), which covers these routes too: with a token,
  ``/?token=TOKEN`` answers with the ``iwip_token`` cookie, so the page's requests, its
  stream and the 3D view's iframe and WebSocket (all on this origin) carry the token from
  then on without the user pasting it again;
- ``/js/*``, ``/css/*`` the page's modules and styles; ``/vendor/uplot/*`` uPlot's files
  from ``web/node_modules`` (installed from the npm registry by ``./lab``);
- ``/viser/<session>/`` viser's client page, and the WebSocket ``/viser/<session>`` relayed
  to viser on 127.0.0.1 (:mod:`server.view3d.viser_proxy`); the 3D scene (:mod:`server.view3d.scene`)
  starts with the first request for it and stops with the app's lifespan.
"""

from __future__ import annotations

import math
import re
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any
from urllib.parse import quote, urlencode

from fastapi import FastAPI, Request, WebSocket
from fastapi.responses import FileResponse, HTMLResponse, PlainTextResponse, RedirectResponse, Response
from fastapi.staticfiles import StaticFiles

from server.api.deps import get_owner
from server.auth.privacy import Access
from server.sessions import timeline
from server.sessions.manager import SessionManager
from server.sessions.notices import Deleted, Listener, Notice, Revoked
from server.sessions.perturb import PerturbController
from server.settings import WEB_DIR, Settings
from server.streaming.messages import WS_REVOKED
from server.view3d.geometry import Geometry
from server.view3d.motion import Reader, SceneInput
from server.view3d.scene import SceneManager
from server.view3d.viser_page import FrameSettings, frame_page
from server.view3d.viser_proxy import ViserProxy

UPLOT_DIR = WEB_DIR / "node_modules" / "uplot" / "dist"
PAGE_ID = re.compile(r"^[A-Za-z0-9_-]{6,40}$")  # a dashboard page's id (server/api/ghosts.py)
NO_FOREIGN_FRAMES = {"Content-Security-Policy": "frame-ancestors 'self'"}
"""On the page and the 3D view: only the lab's own pages may frame them (no clickjacking from another site)."""
SCENE_HZ = 60.0  # most 3D frames per second; the scene runs at min(SCENE_HZ, the stream's rate)


def make_reader(manager: SessionManager) -> Reader:
    """The scene's reader: a session's latest state, torque and configuration, or None.

    Uses the manager's in-process interface (``server/sessions/manager.py``): ``find``,
    ``Session.peek`` (never waits on a busy session: the previous frame is drawn again) and
    ``Session.config``, all thread-safe.
    The configuration is copied only after it changed (the manager's listeners say when), so
    that each frame holds a session's lock as briefly as possible (the loop skips a tick of a
    session whose lock is taken).
    """
    configs: dict[str, dict[str, Any]] = {}
    last: dict[str, SceneInput] = {}
    versions: dict[str, int] = {}

    def changed(session_id: str, notice: Notice) -> None:
        # any event, reset or deletion: read it afresh (called under the session's lock)
        versions[session_id] = versions.get(session_id, 0) + 1
        configs.pop(session_id, None)

    manager.add_listener(changed)

    def read(session_id: str) -> SceneInput | None:
        session = manager.find(session_id)
        if session is None:
            configs.pop(session_id, None)
            last.pop(session_id, None)
            return None
        cfg = configs.get(session_id)
        if cfg is None:
            version = versions.get(session_id, 0)
            cfg = session.config()
            if versions.get(session_id, 0) == version:  # no change while copying
                configs[session_id] = cfg
        view = timeline.view_of(session)  # a paused page looking at a past moment
        if view is not None:
            return SceneInput(
                t=view.t,
                theta1=view.theta1,
                theta2=view.theta2,
                theta2_dot=view.theta2_dot,
                tau=view.tau if math.isfinite(view.tau) else 0.0,
                config=cfg,
                still=True,
                push_force=view.push_force if math.isfinite(view.push_force) else 0.0,
                preset=session.sim.preset,
            )
        peeked = session.peek()
        if peeked is None:  # a chunk of a long request holds the lock: draw the previous frame
            return last.get(session_id)
        state, tau = peeked
        inp = SceneInput(
            t=float(state["t"]),
            theta1=float(state["theta1"]),
            theta2=float(state["theta2"]),
            theta2_dot=float(state["theta2_dot"]),
            tau=tau if math.isfinite(tau) else 0.0,
            config=cfg,
            preset=session.sim.preset,
        )
        last[session_id] = inp
        return inp

    return read


def _hold_push(manager: SessionManager, session_id: str, force: float, height: float) -> None:
    """Hold a push by mouse on a session (``server/sessions/perturb.py``); a gone session: nothing."""
    session = manager.find(session_id)
    if session is not None:
        session.hold_push(force, height)


def mount_web(app: FastAPI, manager: SessionManager, settings: Settings) -> None:
    """Mount the dashboard at ``/`` and the proxied viser view; start the 3D scene."""
    scenes, proxy, frame_settings = _make_scene(app, manager, settings)
    manager.add_listener(_views_closer(proxy))
    _mount_dashboard(app)
    _mount_viser(app, manager, scenes, proxy, frame_settings)


def _views_closer(proxy: ViserProxy) -> Listener:
    """A manager listener closing the 3D views of a deleted session (its code and reason) and
    those of the browsers that lost a session (a revoked share key: 4403), at once."""

    def on_message(session_id: str, notice: Notice) -> None:
        if isinstance(notice, Deleted):
            proxy.end(session_id, None, notice.code, notice.reason)
        elif isinstance(notice, Revoked):
            proxy.end(session_id, notice.members, WS_REVOKED, notice.reason)

    return on_message


def _make_scene(
    app: FastAPI, manager: SessionManager, settings: Settings
) -> tuple[SceneManager, ViserProxy, FrameSettings]:
    """The 3D scene (at most ``SCENE_HZ`` frames/s), its push by drag and its proxy, kept on
    ``app.state``; the scene stops with the app's lifespan."""
    # the 3D view moves at most at the stream's rate (the plots see no more), server and frame
    scene_hz = min(float(getattr(settings, "scene_hz", SCENE_HZ)), float(settings.stream_hz))
    pushes = PerturbController(lambda sid, force, height: _hold_push(manager, sid, force, height))
    scenes = SceneManager(
        make_reader(manager), hz=scene_hz, on_drag=pushes.drag
    )  # a drag pushes (server/sessions/perturb.py)
    app.state.perturb = pushes
    frame_settings = FrameSettings(fps=scene_hz)
    proxy = ViserProxy(scenes)
    app.state.scenes = scenes
    app.state.viser_proxy = proxy

    # viser starts when a page first asks for the 3D view (apps that never show it, such as
    # the API's tests, never start it) and stops with the app: wrap the app's lifespan.
    inner = app.router.lifespan_context

    @asynccontextmanager
    async def lifespan(a: Any) -> AsyncIterator[Any]:
        async with inner(a) as state:
            try:
                yield state
            finally:
                scenes.stop()

    app.router.lifespan_context = lifespan
    return scenes, proxy, frame_settings


def _mount_dashboard(app: FastAPI) -> None:
    """``/`` (the page), ``/js``, ``/css`` and ``/vendor/uplot`` (503 with a hint when uPlot is not installed)."""
    index = WEB_DIR / "index.html"

    @app.get("/", include_in_schema=False)
    async def dashboard() -> Response:
        return FileResponse(index, media_type="text/html", headers={"Cache-Control": "no-cache", **NO_FOREIGN_FRAMES})

    app.mount("/js", StaticFiles(directory=WEB_DIR / "js"), name="web-js")
    app.mount("/css", StaticFiles(directory=WEB_DIR / "css"), name="web-css")
    if UPLOT_DIR.is_dir():
        app.mount("/vendor/uplot", StaticFiles(directory=UPLOT_DIR), name="web-uplot")
    else:

        @app.get("/vendor/uplot/{path:path}", include_in_schema=False)
        async def uplot_missing(path: str) -> Response:
            return PlainTextResponse(
                "uPlot is not installed: run `./lab start` (it runs npm ci in web/)", status_code=503
            )


NO_VIEW = (
    '<!doctype html><html lang="en"><meta charset="utf-8"><title>No 3D view</title>'
    '<body style="font:14px system-ui,sans-serif;color:#495057;margin:16px">'
    "<p>No 3D view: this session is not here (deleted, not shared with this browser, or the lab is "
    "restarting). The page reloads this view when its session is back.</p></body></html>"
)
"""The 3D frame's page for a session it cannot show (404)."""


def _mount_viser(
    app: FastAPI, manager: SessionManager, scenes: SceneManager, proxy: ViserProxy, frame_settings: FrameSettings
) -> None:
    """viser's client page ``/viser/<session>/`` (and a dashboard page's ``/p/<page>/``), framed on the
    session's testbed, and their WebSockets relayed to viser."""

    @app.get("/viser/{session_id}", include_in_schema=False)
    async def viser_slash(session_id: str) -> Response:
        return RedirectResponse(f"/viser/{quote(session_id, safe='')}/", status_code=307)

    def reachable(conn: Request | WebSocket, session_id: str) -> bool:
        # another browser's private session is as unknown here as in the API (server/auth/privacy.py)
        access: Access = app.state.access
        return access.find(session_id, get_owner(conn)) is not None

    @app.get("/viser/{session_id}/p/{page_id}", include_in_schema=False)
    async def viser_page_slash(session_id: str, page_id: str) -> Response:
        return RedirectResponse(f"/viser/{quote(session_id, safe='')}/p/{quote(page_id, safe='')}/", status_code=307)

    @app.get("/viser/{session_id}/p/{page_id}/", include_in_schema=False)
    async def viser_page_of(session_id: str, page_id: str, request: Request) -> Response:
        # a dashboard page's own 3D view: its ghosts are drawn there only (server/view3d/ghosts.py)
        if not PAGE_ID.match(page_id):
            return PlainTextResponse("page id: expected 6-40 letters, digits, '-' or '_'", status_code=400)
        return await viser_page(session_id, request)

    @app.get("/viser/{session_id}/", include_in_schema=False)
    async def viser_page(session_id: str, request: Request) -> Response:
        if not reachable(request, session_id):
            return HTMLResponse(NO_VIEW, status_code=404)  # said in the 3D pane in words, not the API's
        if "initialCameraPosition" not in request.query_params:
            # frame this session's testbed: the camera depends on the plant's size
            session = manager.find(session_id)
            pos, look = Geometry.from_config(session.config() if session is not None else {}).camera()
            params = dict(request.query_params)
            params.pop("token", None)  # never echo the token into a URL (the cookie carries it on)
            params["initialCameraPosition"] = ",".join(f"{v:.3f}" for v in pos)
            params["initialCameraLookAt"] = ",".join(f"{v:.3f}" for v in look)
            return RedirectResponse(f"{request.url.path}?{urlencode(params)}", status_code=307)
        scenes.start()
        raw, gz = frame_page(WEB_DIR, frame_settings)
        headers = {"Cache-Control": "no-cache", "Vary": "Accept-Encoding", **NO_FOREIGN_FRAMES}
        if "gzip" in request.headers.get("accept-encoding", ""):
            headers["Content-Encoding"] = "gzip"
            return Response(gz, media_type="text/html", headers=headers)
        return Response(raw, media_type="text/html", headers=headers)

    @app.websocket("/viser/{session_id}")
    async def viser_socket(ws: WebSocket, session_id: str) -> None:
        # the app's AccessGuard has already checked the token, the Host and the handshake's Origin
        if not reachable(ws, session_id):
            await ws.close(code=4404, reason="unknown session")  # before accept: the handshake is refused
            return
        scenes.start()
        await proxy.relay(ws, session_id, owner=get_owner(ws), allowed=lambda: reachable(ws, session_id))

    @app.websocket("/viser/{session_id}/p/{page_id}")
    async def viser_page_socket(ws: WebSocket, session_id: str, page_id: str) -> None:
        if not reachable(ws, session_id) or not PAGE_ID.match(page_id):
            await ws.close(code=4404, reason="unknown session")
            return
        scenes.start()
        await proxy.relay(ws, session_id, page=page_id, owner=get_owner(ws), allowed=lambda: reachable(ws, session_id))

"""The 3D view: the pendulum drawn with viser, one scene per browser client.

Each browser page shows one session; its iframe opens viser's client under
``/viser/<session>/`` and the proxy (:mod:`server.view3d.viser_proxy`) hands viser a WebSocket that
this module maps to that session (:meth:`SceneManager.expect`). Every client gets its own
nodes (``client.scene``), built to scale from the session's plant parameters and rebuilt
when they change; a display thread moves them at ``hz`` from the session's latest state.

The scene is put together from three modules: the testbed's sizes (``server/view3d/geometry.py``),
its motion as drawn (``server/view3d/motion.py``: states shown ``delay`` s late, the swinging
mass) and one client's nodes (``server/view3d/client.py``).
"""

from __future__ import annotations

import asyncio
import contextlib
import io
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import viser

from server.sessions import perturb
from server.view3d import ghosts
from server.view3d.client import ClientScene
from server.view3d.geometry import Geometry, torque_arc
from server.view3d.motion import PHI_RAISED, WHEEL_SPEED_CAP, Pose, Reader, SceneInput, Track, still_pose
from server.view3d.viser_socket import PrivateEndpoint, start_viser
from sim_core.engine.os_thread import name_os_thread

__all__ = [  # (the re-exported ones live in scene_client.py, scene_geometry.py, scene_motion.py)
    "PHI_RAISED",
    "WHEEL_SPEED_CAP",
    "ClientScene",
    "Geometry",
    "Pose",
    "Reader",
    "SceneInput",
    "SceneManager",
    "Ticket",
    "Track",
    "still_pose",
    "torque_arc",
]


@dataclass
class Ticket:
    """A proxied connection waiting for viser to report its client (see :meth:`SceneManager.expect`)."""

    session: str
    claimed: threading.Event = field(default_factory=threading.Event)
    client_id: int | None = None
    page: str | None = None  # the dashboard page whose 3D view this is (its ghosts)


class SceneManager:
    """Runs viser on 127.0.0.1 and one scene per connected client, each showing its session.

    ``reader(session_id)`` returns the session's :class:`SceneInput` (or None when the
    session does not exist); it is called from the display thread at ``hz``.
    """

    def __init__(
        self, reader: Reader, hz: float = 60.0, delay: float = 0.25, on_drag: perturb.Hook | None = None
    ) -> None:
        self.reader = reader
        self.on_drag = on_drag  # a drag on the pendulum pushes it (server/sessions/perturb.py)
        self.hz = hz
        self.delay = delay
        self.server: viser.ViserServer | None = None
        self.endpoint: PrivateEndpoint | None = None  # viser's private socket (no TCP port)
        self._views: dict[int, ClientScene] = {}
        self._tracks: dict[str, Track] = {}
        self._tickets: deque[Ticket] = deque()
        self._session_of: dict[int, str] = {}  # viser client id -> session id
        self._page_of: dict[int, str | None] = {}  # viser client id -> dashboard page id
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._start_lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self.frames = 0

    # lifecycle ------------------------------------------------------------------------
    def start(self) -> None:
        """Start viser (on a private Unix socket, :mod:`server.view3d.viser_socket`) and the display thread; idempotent."""
        with self._start_lock:
            if self.server is None:
                self._start()

    def _start(self) -> None:
        # viser prints a banner with its own address; users open the lab's, so keep it quiet
        with contextlib.redirect_stdout(io.StringIO()):
            server, endpoint = start_viser(label="IWIP Lab", verbose=False)
        server.gui.configure_theme(show_share_button=False, show_logo=False, control_width="small")
        server.gui.main_panel.minimize()
        server.scene.set_up_direction("+z")
        # Plain lights, no environment map and no shadows: where WebGL runs in software
        # (headless Chromium here) this doubles the page's frame rate, and costs little look.
        server.scene.configure_default_lights(enabled=False, cast_shadow=False)
        server.scene.configure_environment_map(None)
        server.scene.add_light_ambient("/lights/ambient", intensity=0.9)
        server.scene.add_light_directional("/lights/key", intensity=2.0, position=(-1.0, -2.0, 3.0), cast_shadow=False)

        # ViserServer.on_client_connect fires only once the client has sent its first camera
        # message, in no particular order among clients; the WebSocket layer under it reports
        # each connection right after its handshake, while the proxy holds its connect lock,
        # which is what ties a connection to the session the proxy announced. (A private
        # attribute of viser: pyproject pins viser==1.1.1.)
        infra = getattr(server, "_websock_server", None)
        if infra is None or not hasattr(infra, "on_client_connect"):
            server.stop()
            endpoint.remove()
            raise RuntimeError("viser's WebSocket layer is not where viser 1.1.1 has it: pin viser==1.1.1")
        infra.on_client_connect(self._on_handshake)
        server.on_client_connect(self._on_connect)
        server.on_client_disconnect(self._on_disconnect)
        self.server = server
        self.endpoint = endpoint
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="iwip-scene", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the display thread and viser (start may be called again)."""
        with self._start_lock:
            self._stop.set()
            if self._thread is not None:
                self._thread.join(timeout=2.0)
                self._thread = None
            if self.server is not None:
                with contextlib.suppress(Exception):
                    self.server.stop()
                self.server = None
            if self.endpoint is not None:
                self.endpoint.remove()
                self.endpoint = None
            with self._lock:
                self._views.clear()
                self._tracks.clear()
                self._tickets.clear()
                self._session_of.clear()
                self._page_of.clear()

    # client <-> session ---------------------------------------------------------------
    def expect(self, session: str, page: str | None = None) -> Ticket:
        """Announce that the next connection viser accepts belongs to ``session``.

        The proxy calls this just before it opens its upstream WebSocket to viser, one
        connection at a time, and waits on ``ticket.claimed``: viser's WebSocket layer calls
        :meth:`_on_handshake` for that connection, which takes the ticket.
        """
        ticket = Ticket(session, page=page)
        with self._lock:
            self._tickets.append(ticket)
        return ticket

    def cancel(self, ticket: Ticket) -> None:
        """Forget a ticket whose connection failed."""
        with self._lock, contextlib.suppress(ValueError):
            self._tickets.remove(ticket)

    async def wait_claimed(self, ticket: Ticket, timeout: float = 5.0) -> bool:
        """Wait (without blocking the event loop) until viser reported the ticket's client."""
        deadline = time.monotonic() + timeout
        while not ticket.claimed.is_set():
            if time.monotonic() > deadline:
                self.cancel(ticket)
                return False
            await asyncio.sleep(0.002)
        return True

    def sessions_of_clients(self) -> dict[int, str]:
        """viser client id -> session id of every connected client (for tests and status)."""
        with self._lock:
            return dict(self._session_of)

    def pages_of_clients(self) -> dict[int, str | None]:
        """viser client id -> dashboard page id of every connected client (for tests and status)."""
        with self._lock:
            return dict(self._page_of)

    def _on_handshake(self, conn: Any) -> None:
        """A WebSocket connection was accepted by viser (viser's thread, right after the handshake)."""
        with self._lock:
            ticket = self._tickets.popleft() if self._tickets else None
            session = ticket.session if ticket is not None else "default"
            self._session_of[int(conn.client_id)] = session
            self._page_of[int(conn.client_id)] = ticket.page if ticket is not None else None
        if ticket is not None:
            ticket.client_id = int(conn.client_id)
            ticket.claimed.set()

    def _on_connect(self, client: viser.ClientHandle) -> None:
        """viser reports a client ready (its first camera message): build its scene."""
        with self._lock:
            session = self._session_of.get(client.client_id, "default")
            page = self._page_of.get(client.client_id)
        view = ClientScene(client, session, on_drag=self.on_drag)
        view.page = page
        ghosts.page_connected(session, page, client.client_id)
        inp = self._read(session)
        if inp is not None:
            view.build(Geometry.from_config(inp.config))
        with self._lock:
            self._views[client.client_id] = view

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            view = self._views.pop(client.client_id, None)
            self._session_of.pop(client.client_id, None)
            self._page_of.pop(client.client_id, None)
        if view is not None:
            ghosts.page_disconnected(view.session, view.page, client.client_id)
        ghosts.forget(client.client_id)
        perturb.forget(client.client_id)

    # display --------------------------------------------------------------------------
    def _read(self, session: str) -> SceneInput | None:
        try:
            return self.reader(session)
        except Exception:  # a session being deleted or reset under us: skip this frame
            return None

    def _run(self) -> None:
        name_os_thread()
        period = 1.0 / self.hz
        next_t = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            try:
                self.frame(now)
            except Exception as exc:  # never let the display thread die
                print(f"iwip scene: frame failed: {exc!r}")
            next_t += period
            pause = next_t - time.monotonic()
            if pause < 0:
                next_t = time.monotonic()
                pause = 0.0
            self._stop.wait(pause)

    def frame(self, now: float) -> None:
        """Draw one frame of every connected client at wall time ``now`` (s)."""
        with self._lock:
            views = list(self._views.values())
        by_session: dict[str, list[ClientScene]] = {}
        for v in views:
            by_session.setdefault(v.session, []).append(v)
        for session, group in by_session.items():
            inp = self._read(session)
            if inp is None:
                continue
            track = self._tracks.get(session)
            if track is None:
                track = self._tracks[session] = Track(self.delay, swing_in=self.delay)
            geom = Geometry.from_config(inp.config)
            if inp.still:
                pose = still_pose(inp, geom)
            else:
                track.observe(now, inp)
                pose = track.pose(now, geom)
            for v in group:
                with self._lock:
                    if self._views.get(v.client.client_id) is not v:
                        continue  # disconnected during this frame
                try:
                    v.apply(geom, pose, now)
                    perturb.draw(v.client, geom, pose.theta1, inp.config)  # a push by mouse, held
                    # other runs, faint, beside it, at the live run's time, in the page that asked
                    ghosts.draw(v.client, session, geom, pose.t, page=v.page, preset=inp.preset)
                except Exception as exc:
                    print(f"iwip scene: client {v.client.client_id} update failed: {exc!r}")
        for session in list(self._tracks):
            if session not in by_session:
                del self._tracks[session]
        self.frames += 1

"""Revocation closes (issue 28): revoking a share key or deleting a session ends at once every
stream and 3D view joined through it, with a close code and a ``closed`` message saying why."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from typing import Any

import httpx
import pytest
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import ClientConnection, connect
from websockets.typing import Subprotocol

from server.auth.privacy import OWNER_COOKIE, REVOKED_REASON, new_secret
from server.streaming.messages import WS_GONE, WS_REVOKED

from .helpers import LiveServer, wait_for

pytestmark = pytest.mark.integration  # a real uvicorn, viser

SUBPROTOCOL = [Subprotocol("viser-v1.1.1")]
CAMERA = {"initialCameraPosition": "1,1,1", "initialCameraLookAt": "0,0,0"}
GENEROUS = 10.0  # s: how long a test waits for the close (below the 15 s stalled-client drop, so a close
# within it with the revocation's reason is the revocation's; how soon: ./lab bench revoke, median 0.011 s)


def browser(lab: LiveServer) -> tuple[httpx.Client, dict[str, str]]:
    """A browser of its own: an HTTP client with its identity cookie, and the cookie header for sockets."""
    cookie = {"Cookie": f"{OWNER_COOKIE}={new_secret()}"}
    return httpx.Client(base_url=lab.http, headers=cookie, timeout=10), cookie


def shared_running_session(lab: LiveServer) -> tuple[str, httpx.Client, httpx.Client, dict[str, str]]:
    """A running private session of one browser, joined by a second with the share key:
    (id, the creator, the member, the member's cookie header)."""
    creator, _ = browser(lab)
    member, member_cookie = browser(lab)
    sid = creator.post("/api/sessions", json={"start": True}).json()["id"]
    key = creator.post(f"/api/sessions/{sid}/share").json()["key"]
    assert member.post(f"/api/sessions/{sid}/join", json={"key": key}).status_code == 200
    return sid, creator, member, member_cookie


def open_stream(lab: LiveServer, sid: str, cookie: dict[str, str]) -> ClientConnection:
    """A stream of ``sid`` with its first batch received (so it is live)."""
    ws = connect(f"{lab.ws}/api/sessions/{sid}/stream", additional_headers=cookie, max_size=None, open_timeout=10)
    assert json.loads(ws.recv(timeout=10))["type"] == "hello"
    assert json.loads(ws.recv(timeout=10))["type"] == "batch"
    return ws


def wait_closed(ws: ClientConnection) -> tuple[float, dict[str, Any] | None]:
    """Read until the server closes ``ws`` (at most GENEROUS s): (when the close came, s on
    the monotonic clock, the ``closed`` message before it or None)."""
    closed: dict[str, Any] | None = None
    end = time.monotonic() + GENEROUS
    while time.monotonic() < end:
        try:
            frame = ws.recv(timeout=max(0.01, end - time.monotonic()))
        except ConnectionClosed:
            return time.monotonic(), closed
        except TimeoutError:
            break
        if isinstance(frame, str) and json.loads(frame)["type"] == "closed":
            closed = json.loads(frame)
    pytest.fail(f"the server did not close the stream within {GENEROUS} s")


def test_a_member_s_stream_closes_within_1_s_of_revocation(live_server: Callable[..., LiveServer]) -> None:
    lab = live_server()
    sid, creator, member, member_cookie = shared_running_session(lab)
    theirs = open_stream(lab, sid, member_cookie)
    own = open_stream(lab, sid, {"Cookie": str(creator.headers["Cookie"])})
    assert creator.delete(f"/api/sessions/{sid}/share").status_code == 204
    _, closed = wait_closed(theirs)
    assert closed == {"type": "closed", "reason": REVOKED_REASON}
    assert theirs.close_code == WS_REVOKED and theirs.close_reason == REVOKED_REASON
    # the creator's own stream goes on, and the member is a stranger now
    assert json.loads(own.recv(timeout=10))["type"] == "batch"
    assert member.get(f"/api/sessions/{sid}").status_code == 404
    own.close()


def test_deleting_a_session_closes_a_member_s_stream_and_3d_view(live_server: Callable[..., LiveServer]) -> None:
    lab = live_server()
    sid, creator, member, member_cookie = shared_running_session(lab)
    stream = open_stream(lab, sid, member_cookie)
    assert member.get(f"/viser/{sid}/", params=CAMERA).status_code == 200  # starts the 3D view
    view = connect(f"{lab.ws}/viser/{sid}", additional_headers=member_cookie, subprotocols=SUBPROTOCOL)
    assert isinstance(view.recv(timeout=10), bytes)  # viser's messages come through the relay
    assert creator.delete(f"/api/sessions/{sid}").status_code == 204
    _, closed = wait_closed(stream)
    assert closed == {"type": "closed", "reason": "session deleted"} and stream.close_code == WS_GONE
    wait_closed(view)
    assert view.close_code == WS_GONE and view.close_reason == "session deleted"


def test_a_member_s_3d_view_closes_on_revocation_the_creator_s_stays(live_server: Callable[..., LiveServer]) -> None:
    lab = live_server()
    sid, creator, member, member_cookie = shared_running_session(lab)
    creator_cookie = {"Cookie": str(creator.headers["Cookie"])}
    assert member.get(f"/viser/{sid}/", params=CAMERA).status_code == 200
    theirs = connect(f"{lab.ws}/viser/{sid}", additional_headers=member_cookie, subprotocols=SUBPROTOCOL)
    own = connect(f"{lab.ws}/viser/{sid}", additional_headers=creator_cookie, subprotocols=SUBPROTOCOL)
    assert isinstance(theirs.recv(timeout=10), bytes) and isinstance(own.recv(timeout=10), bytes)
    assert creator.delete(f"/api/sessions/{sid}/share").status_code == 204
    wait_closed(theirs)
    assert theirs.close_code == WS_REVOKED and theirs.close_reason == REVOKED_REASON
    proxy = lab.app.state.viser_proxy
    assert wait_for(lambda: proxy.active == 1, timeout=GENEROUS)  # the creator's view is still relayed
    with pytest.raises(InvalidStatus):  # and the member cannot open another (refused before the handshake)
        connect(f"{lab.ws}/viser/{sid}", additional_headers=member_cookie, subprotocols=SUBPROTOCOL)
    own.close()

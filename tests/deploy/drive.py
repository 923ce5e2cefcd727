"""Drive a lab of several processes through its one public address (nginx), as a browser and a tool would.

Sessions made on every worker, each reached by its id for the API, the stream and the 3D
view (viser's WebSocket through nginx), ``default`` shared, private sessions invisible to
another browser, and the token enforced at the public address.
"""

from __future__ import annotations

import json
import struct
import time
from typing import Any

import httpx
import websockets.exceptions
import websockets.sync.client

from server.streaming.view import MAGIC

SUBPROTOCOL = "viser-v1.1.1"


def wait_health(base: str, timeout: float = 90.0, token: str | None = None) -> None:
    """Wait until ``base``/api/health answers 200."""
    end = time.monotonic() + timeout
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    while True:
        try:
            if httpx.get(f"{base}/api/health", headers=headers, timeout=5).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        if time.monotonic() > end:
            raise AssertionError(f"{base} did not answer within {timeout:g} s")
        time.sleep(0.2)


def _ws(url: str, cookies: httpx.Cookies, token: str | None, **kw: Any) -> websockets.sync.client.ClientConnection:
    cookie = "; ".join(f"{k}={v}" for k, v in cookies.items())
    headers = {"Cookie": cookie} if cookie else {}
    if token:
        headers["Authorization"] = f"Bearer {token}"
    return websockets.sync.client.connect(
        url, additional_headers=headers, max_size=None, compression=None, open_timeout=20, **kw
    )


def stream_two_batches(host: str, sid: str, cookies: httpx.Cookies, token: str | None) -> tuple[dict[str, Any], int]:
    """(hello, first_step + steps of the second batch) from the session's binary stream."""
    with _ws(f"ws://{host}/api/sessions/{sid}/stream?format=binary&columns=t,theta1", cookies, token) as ws:
        hello = json.loads(ws.recv(timeout=20))
        assert hello["type"] == "hello" and hello["session"] == sid, hello
        end = None
        for _ in range(2):
            frame = ws.recv(timeout=20)
            while not isinstance(frame, bytes):  # a status-only text frame could come first: skip
                frame = ws.recv(timeout=20)
            assert frame[:4] == MAGIC
            first_step, steps = struct.unpack_from("<QQ", frame, 16)
            assert end is None or first_step == end  # consecutive rows, none lost
            end = first_step + steps
        assert end is not None
        return hello, end


def viser_frames(host: str, sid: str, cookies: httpx.Cookies, token: str | None) -> int:
    """Open the 3D view's WebSocket of ``sid`` at ``host``; the bytes of its first messages."""
    with _ws(f"ws://{host}/viser/{sid}", cookies, token, subprotocols=[websockets.Subprotocol(SUBPROTOCOL)]) as ws:
        assert ws.subprotocol == SUBPROTOCOL
        got = 0
        while got == 0:
            msg = ws.recv(timeout=20)
            got += len(msg)
        return got


def drive(host: str, token: str | None = None, compare: bool = False) -> dict[str, Any]:
    """Exercise the lab at ``host`` (``127.0.0.1:PORT``) and return what each step found
    (``compare``: also a compare run on a session of another worker than the home one, and
    its result shown as ghosts there)."""
    base = f"http://{host}"
    auth = {"Authorization": f"Bearer {token}"} if token else {}
    if token:
        assert httpx.get(f"{base}/api/sessions", timeout=10).status_code == 401  # the public address is guarded
    alice = httpx.Client(base_url=base, headers=auth, timeout=30)
    bob = httpx.Client(base_url=base, headers=auth, timeout=30)
    alice.get("/")  # the page sets the browser's identity cookie
    bob.get("/")
    made = []
    for _ in range(4):  # new sessions go to the workers in turn
        r = alice.post("/api/sessions", json={"start": True})
        assert r.status_code == 201, r.text
        made.append(r.json()["id"])
    chosen = alice.post("/api/sessions", json={"id": "w1-chosen", "start": True})  # lives on w1 wherever it lands
    assert chosen.status_code == 201, chosen.text
    made.append("w1-chosen")
    listed = [s["id"] for s in alice.get("/api/sessions").json()]
    assert listed[0] == "default" and sorted(listed[1:]) == sorted(made), listed
    assert [s["id"] for s in bob.get("/api/sessions").json()] == ["default"]  # private to alice
    for sid in made:
        assert bob.get(f"/api/sessions/{sid}").status_code == 404
        assert alice.patch(f"/api/sessions/{sid}/params", json={"controller.astw.mu": 0.02}).status_code == 200
        info = alice.get(f"/api/sessions/{sid}").json()
        assert info["id"] == sid and info["config"]["controller.astw.mu"] == 0.02
    hello, _ = stream_two_batches(host, "default", bob.cookies, token)  # default: shared with everybody
    ends = {sid: stream_two_batches(host, sid, alice.cookies, token)[1] for sid in made}
    with _ws(f"ws://{host}/api/sessions/{made[0]}/stream", bob.cookies, token) as ws:
        assert json.loads(ws.recv(timeout=20))["type"] == "error"  # another browser's session: unknown
    page = alice.get(f"/viser/{made[1]}/", follow_redirects=True)
    assert page.status_code == 200 and "<html" in page.text.lower()
    assert bob.get(f"/viser/{made[1]}/", follow_redirects=True).status_code == 404
    views = {sid: viser_frames(host, sid, alice.cookies, token) for sid in (made[0], made[1], "default")}
    try:
        viser_frames(host, made[0], bob.cookies, token)
        refused = False
    except (websockets.exceptions.InvalidStatus, websockets.exceptions.ConnectionClosed):
        refused = True
    if compare:
        away = next(sid for sid in made if sid.startswith("w1-"))
        r = alice.post("/api/compare", json={"session": away, "controllers": ["astw"], "duration": 0.2})
        assert r.status_code == 200, r.text
        shown = alice.post(f"/api/sessions/{away}/ghosts", json={"result": r.json()["id"]})
        assert shown.status_code == 200, shown.text
    csv = alice.get(f"/api/sessions/{made[2]}/export.csv")
    assert csv.status_code == 200 and csv.text.startswith("t [s],"), csv.text[:80]
    for sid in made:
        assert alice.delete(f"/api/sessions/{sid}").status_code == 204
    assert [s["id"] for s in alice.get("/api/sessions").json()] == ["default"]
    return {"made": made, "ends": ends, "views": views, "refused_3d": refused, "default_hello": hello}

"""Several lab processes as one lab: which process holds a session, and the lists that span them.

Beyond one process, a lab is N ordinary lab processes behind nginx (``deploy/nginx/iwip-lab.conf``,
started by ``deploy/systemd/iwip-lab@.service`` or any supervisor; docs/deployment.md). Each
is the ordinary FastAPI app with these settings:

- ``IWIP_WORKER_ID`` (``w0``, ``w1``...): the process's tag, which prefixes every session id it
  makes (:mod:`server.ids`), so nginx routes ``/api/sessions/{id}/...`` and ``/viser/{id}/...``
  on the id alone.
- ``IWIP_HOME_WORKER``: the worker that holds ``default`` and every id that carries no
  worker's tag (a client's own ``id``); only it has ``IWIP_DEFAULT_SESSION=true``.
- ``IWIP_PEERS`` (JSON: tag -> base URL): the other workers. ``GET /api/sessions`` asked of
  any worker lists the sessions of all of them that the browser may reach (each peer is
  asked with the browser's cookies for its own list; a peer that refuses the connection, one
  being restarted, is left out and named in ``X-IWIP-Missing-Workers``); ``POST /api/sessions`` with an ``id``
  whose home is another worker is passed on to it, so a client's chosen id lands where
  the routing will look for it; so is ``POST /api/compare`` whose ``session`` lives there
  (its result is then kept where that session's ghosts are asked for). A request to a peer carries ``X-IWIP-Local: 1`` (answer
  for yourself only) and the lab's token.
"""

from __future__ import annotations

import asyncio
import json
import urllib.error
import urllib.request
from typing import Any

from starlette.datastructures import Headers
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from server.ids import route
from server.settings import Settings

LOCAL_HEADER = "x-iwip-local"
PEER_TIMEOUT = 10.0  # s a peer may take to give its session list
FORWARD_TIMEOUT = 600.0  # s a passed-on request may take (a compare runs headless first)
BODY_ROUTED = {"/api/sessions": "id", "/api/compare": "session"}
"""Session-less paths whose POST body names the session (field) it concerns."""
DOWN = 0
"""The status :func:`_peer_request` gives when nothing listens at the peer (it is down, e.g. restarting)."""
MISSING_HEADER = "x-iwip-missing-workers"


def holds(settings: Settings, session_id: str | None) -> bool:
    """Does this process hold ``session_id`` by :func:`route` (``default``, untagged ids and
    runs of no session: the home worker)? Always True for a lab of one process."""
    me = settings.worker_id or ""
    home = settings.home_worker or me
    tags = {*settings.peers, me}
    return route(session_id or "", tags, home) == me


def _peer_request(
    url: str, method: str, headers: dict[str, str], body: bytes | None = None, timeout: float = PEER_TIMEOUT
) -> tuple[int, list[tuple[str, str]], bytes]:
    """(status, headers, body) of one request to a peer (HTTP errors are answers too; a peer
    that refuses the connection: :data:`DOWN`, one that cannot be reached otherwise: 502, one
    that does not answer in ``timeout`` s: 504)."""
    req = urllib.request.Request(url, data=body, method=method, headers=headers)
    try:
        with urllib.request.urlopen(req, timeout=timeout) as resp:
            return resp.status, list(resp.headers.items()), resp.read()
    except urllib.error.HTTPError as exc:
        return exc.code, list(exc.headers.items()), exc.read()
    except TimeoutError:
        return 504, [("content-type", "application/json")], json.dumps({"detail": f"{url}: no answer"}).encode()
    except (urllib.error.URLError, OSError) as exc:
        if isinstance(getattr(exc, "reason", exc), ConnectionRefusedError):  # nothing listens: the peer is down
            return DOWN, [("content-type", "application/json")], json.dumps({"detail": f"{url}: down"}).encode()
        detail = json.dumps({"detail": f"{url}: not reachable ({exc})"}).encode()
        return 502, [("content-type", "application/json")], detail


class PeerLists:
    """ASGI middleware of a worker with peers: the session list of every worker, and creates
    with an id routed to its home (see the module docstring). Runs inside the AccessGuard."""

    def __init__(self, app: ASGIApp, settings: Settings) -> None:
        self.app = app
        self.settings = settings
        self.me = settings.worker_id or ""
        self.home = settings.home_worker or self.me
        self.peers = dict(settings.peers)
        self.tags = {self.me, *self.peers}

    def _peer_headers(self, headers: Headers) -> dict[str, str]:
        out = {LOCAL_HEADER: "1", "content-type": "application/json"}
        if headers.get("cookie"):
            out["cookie"] = headers["cookie"]
        if self.settings.token:
            out["authorization"] = f"Bearer {self.settings.token}"
        return out

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        path = scope["path"].rstrip("/") if scope["type"] == "http" else ""
        if path not in BODY_ROUTED or not self.peers:
            await self.app(scope, receive, send)
            return
        headers = Headers(scope=scope)
        if headers.get(LOCAL_HEADER) == "1":
            await self.app(scope, receive, send)
            return
        if scope["method"] == "GET" and path == "/api/sessions":
            await self._list(scope, receive, send, headers)
        elif scope["method"] == "POST":
            await self._by_body(scope, receive, send, headers, path)
        else:
            await self.app(scope, receive, send)

    async def _list(self, scope: Scope, receive: Receive, send: Send, headers: Headers) -> None:
        """This worker's list, then each peer's, in one answer (``default`` first, then oldest first)."""
        start: Message = {}
        chunks: list[bytes] = []

        async def capture(message: Message) -> None:
            nonlocal start
            if message["type"] == "http.response.start":
                start = message
            elif message["type"] == "http.response.body":
                chunks.append(message.get("body", b""))

        plain = dict(scope)  # this worker's own list as plain JSON (the page's gzip comes outside)
        plain["headers"] = [(k, v) for k, v in scope["headers"] if k.lower() != b"accept-encoding"]
        await self.app(plain, receive, capture)
        if start.get("status") != 200:
            await self._replay(send, start, b"".join(chunks))
            return
        query = scope.get("query_string", b"").decode("latin-1")
        ask = self._peer_headers(headers)
        answers = await asyncio.gather(
            *(
                asyncio.to_thread(_peer_request, f"{base.rstrip('/')}/api/sessions?{query}", "GET", ask)
                for base in self.peers.values()
            )
        )
        merged: list[Any] = json.loads(b"".join(chunks))
        missing = []
        for tag, (status, _, body) in zip(self.peers, answers, strict=True):
            if status == DOWN:  # a worker being restarted: its sessions are gone, the others are listed
                missing.append(tag)
                continue
            if status != 200:
                await self._error(send, 502, f"worker {tag} answered {status} to the session list")
                return
            merged += json.loads(body)
        merged.sort(key=lambda s: (s.get("id") != "default", s.get("created", 0.0)))
        body = json.dumps(merged, separators=(",", ":")).encode()
        if missing:
            start = {
                **start,
                "headers": [*start.get("headers", []), (MISSING_HEADER.encode(), ",".join(missing).encode())],
            }
        await self._replay(send, start, body)

    async def _by_body(self, scope: Scope, receive: Receive, send: Send, headers: Headers, path: str) -> None:
        """A POST whose body names a session (``BODY_ROUTED``) held by another worker goes there;
        anything else is answered here."""
        body = b""
        more = True
        while more:
            message = await receive()
            if message["type"] != "http.request":
                return  # the client went away
            body += message.get("body", b"")
            more = message.get("more_body", False)
        target = None
        owner = self.me
        try:
            doc = json.loads(body) if body else None
        except ValueError:
            doc = None  # the app answers 422
        field = BODY_ROUTED[path]
        if isinstance(doc, dict) and isinstance(doc.get(field), str):
            owner = route(doc[field], self.tags, self.home)
            target = None if owner == self.me else self.peers.get(owner)
        if target is None:
            sent = False

            async def replay() -> Message:
                nonlocal sent
                if not sent:
                    sent = True
                    return {"type": "http.request", "body": body, "more_body": False}
                return await receive()

            await self.app(scope, replay, send)
            return
        status, answer_headers, answer = await asyncio.to_thread(
            _peer_request, f"{target.rstrip('/')}{path}", "POST", self._peer_headers(headers), body, FORWARD_TIMEOUT
        )
        if status == DOWN:
            await self._error(send, 503, f"worker {owner} is restarting; retry shortly")
            return
        keep = [
            (k.lower().encode("latin-1"), v.encode("latin-1"))
            for k, v in answer_headers
            if k.lower() in ("content-type", "set-cookie", "retry-after")
        ]
        await self._replay(send, {"type": "http.response.start", "status": status, "headers": keep}, answer)

    @staticmethod
    async def _replay(send: Send, start: Message, body: bytes) -> None:
        headers = [(k, v) for k, v in start.get("headers", []) if k.lower() != b"content-length"]
        headers.append((b"content-length", str(len(body)).encode()))
        await send({"type": "http.response.start", "status": start.get("status", 500), "headers": headers})
        await send({"type": "http.response.body", "body": body})

    async def _error(self, send: Send, status: int, detail: str) -> None:
        start: Message = {"status": status, "headers": [(b"content-type", b"application/json")]}
        await self._replay(send, start, json.dumps({"detail": detail}).encode())


def install(app: Any, settings: Settings) -> None:
    """Add :class:`PeerLists` when this worker has peers (call before the AccessGuard is added)."""
    if settings.peers:
        app.add_middleware(PeerLists, settings=settings)

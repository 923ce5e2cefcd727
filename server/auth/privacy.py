"""Private sessions: a browser identity cookie, who may reach which session, and share links.

- **Browser identity.** Every HTTP response to a request without a valid ``iwip_owner``
  cookie sets one: 128 random bits (:func:`secrets.token_urlsafe`), ``HttpOnly;
  SameSite=Strict; Path=/`` (plus ``Secure`` over https). Pages, their fetches, streams,
  downloads and the 3D view's iframe all carry it; tools keep it in a cookie jar. Not on a
  cross-site request (``Sec-Fetch-Site: cross-site``, e.g. a share link clicked on another
  site): the browser withholds a Strict cookie there, and a new one would replace the
  identity it has; the page's own requests that follow carry it.
- **Who may reach a session.** ``default`` is shared with everybody who passes the
  :class:`~server.auth.security.AccessGuard`. Any other session is private: only the browser
  that created it, and browsers that joined it with its share key, may list, read, drive,
  export, stream, view in 3D or delete it. To anybody else it does not exist (404, the
  same answer as for an id nobody uses). A session created in-process (not through the
  API) has no members.
- **Sharing.** A member asks for the session's share key (128 bits); the link
  ``/?session=ID#share=KEY`` carries it in the fragment (never sent to the server, never in
  a log or a Referer); the page posts it to ``/join``, which makes that browser a member.
  The creator can revoke the key, which also removes every member but the creator and
  closes at once the streams and 3D views they have open (code 4403 and a ``closed``
  message saying why).
- **Across restarts.** The session's runs keep its members and its current share key in the
  run library (``server/runs/recorder.py``; the file is owner-only, 0600), so a restarted lab gives
  both back (``server/runs/restore.py``, :meth:`Access.restore_key`): links handed out before
  still join, and a revoked key stays revoked.
"""

from __future__ import annotations

import hmac
import re
import secrets
import threading
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from starlette.datastructures import Headers
from starlette.types import ASGIApp, Receive, Scope, Send

from server.auth.security import with_set_cookie
from server.sessions.errors import UnknownSessionError
from server.sessions.manager import DEFAULT_ID, SessionManager
from server.sessions.notices import Deleted, Notice
from server.sessions.session import Session
from server.view3d import ghosts

OWNER_COOKIE = "iwip_owner"
SCOPE_KEY = "iwip.owner"  # where the middleware puts the browser's identity in the ASGI scope
SECRET_BYTES = 16  # 128 bits: browser identities, share keys and generated session ids
COOKIE_MAX_AGE = 30 * 24 * 3600  # s
REVOKED_REASON = "the session's creator stopped sharing it: this browser is no longer a member"
_SECRET = re.compile(r"^[A-Za-z0-9_-]{22}$")  # what token_urlsafe(16) makes


def new_secret() -> str:
    """128 random bits from :mod:`secrets`, URL-safe (22 characters)."""
    return secrets.token_urlsafe(SECRET_BYTES)


def well_formed(identity: object) -> bool:
    """Is ``identity`` a browser identity as :func:`new_secret` makes them?"""
    return isinstance(identity, str) and _SECRET.match(identity) is not None


def owner_of_headers(headers: Headers) -> str | None:
    """The browser identity an ``iwip_owner`` cookie carries, if well formed.

    Parsed by hand rather than with :class:`http.cookies.SimpleCookie`, which stops at the
    first cookie it finds malformed: cookies ignore ports, so other apps on localhost may
    well have set such cookies, and they must not cost this browser its identity."""
    for part in headers.get("cookie", "").split(";"):
        name, _, value = part.strip().partition("=")
        if name == OWNER_COOKIE and _SECRET.match(value.strip('"')):
            return value.strip('"')
    return None


class OwnerCookie:
    """ASGI middleware: put the browser identity in ``scope["iwip.owner"]``, set the cookie when new."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        headers = Headers(scope=scope)
        owner = owner_of_headers(headers)
        if owner is None:
            owner = new_secret()  # this request's identity; kept only if the cookie is set
            if scope["type"] == "http" and headers.get("sec-fetch-site") != "cross-site":
                send = self._with_cookie(send, owner, secure=scope.get("scheme") == "https")
        scope[SCOPE_KEY] = owner
        await self.app(scope, receive, send)

    @staticmethod
    def _with_cookie(send: Send, owner: str, secure: bool) -> Send:
        attrs = f"; Path=/; Max-Age={COOKIE_MAX_AGE}; HttpOnly; SameSite=Strict" + ("; Secure" if secure else "")
        return with_set_cookie(send, f"{OWNER_COOKIE}={owner}{attrs}")


@dataclass
class Grant:
    """Who may reach one private session: its creator and the browsers that joined it."""

    owner: str
    members: set[str] = field(default_factory=set)
    share_key: str | None = None


class Access:
    """The private sessions' grants (thread-safe); forgets a session when it is deleted."""

    def __init__(self, manager: SessionManager) -> None:
        self.manager = manager
        self._grants: dict[str, Grant] = {}
        self._lock = threading.Lock()
        manager.add_listener(self._on_message)

    def _on_message(self, session_id: str, notice: Notice) -> None:
        if isinstance(notice, Deleted):
            with self._lock:
                self._grants.pop(session_id, None)
            ghosts.clear_ghosts(session_id)  # an id reused later must not show these traces

    # grants ---------------------------------------------------------------------------
    def claim(self, session_id: str, owner: str) -> None:
        """Make ``owner`` the creator (and only member) of the new session ``session_id``."""
        with self._lock:
            self._grants[session_id] = Grant(owner, {owner})
        session = self.manager.find(session_id)
        if session is not None:
            session.owner = owner  # its runs in the library are this browser's (server/runs/recorder.py)
            session.members = frozenset()

    def admit(self, session_id: str, members: Iterable[str]) -> None:
        """Make ``members`` members of the claimed session ``session_id``, as if they had joined
        with its share key (a restored session's: ``server/runs/restore.py``); the key stays unmade."""
        with self._lock:
            grant = self._grants[session_id]
            grant.members |= set(members)
        self._members_changed(session_id, grant)

    def restore_key(self, session_id: str, key: str) -> None:
        """Give the claimed session ``session_id`` back its share key ``key`` (a restored
        session's, kept in the run library: ``server/runs/restore.py``), so links handed out before
        the restart join again. ``ValueError`` if ``key`` is not a secret :func:`new_secret` makes."""
        if not well_formed(key):
            raise ValueError("a share key is 22 URL-safe characters (128 random bits)")
        with self._lock:
            grant = self._grants[session_id]
            grant.share_key = key
        self._members_changed(session_id, grant)

    def _members_changed(self, session_id: str, grant: Grant) -> None:
        """Tell the session who joined it and its share key, and have its run's record keep
        them now (``SessionRecorder.save_access``), for a restart."""
        session = self.manager.find(session_id)
        if session is None:
            return
        with self._lock:
            session.members = frozenset(grant.members - {grant.owner})
            session.share_key = grant.share_key
        with session.lock:  # (not under self._lock: a session emits "deleted" to _on_message under its lock)
            if session.recorder is not None:
                session.recorder.save_access()

    def allowed(self, session_id: str, owner: str) -> bool:
        """May ``owner`` reach ``session_id``? (``default``: everybody.)"""
        if session_id == DEFAULT_ID:
            return True
        with self._lock:
            grant = self._grants.get(session_id)
            return grant is not None and owner in grant.members

    def is_creator(self, session_id: str, owner: str) -> bool:
        """Did ``owner`` create ``session_id``?"""
        with self._lock:
            grant = self._grants.get(session_id)
            return grant is not None and grant.owner == owner

    def share_key(self, session_id: str) -> str:
        """The session's share key (made on first use, the same afterwards until revoked)."""
        with self._lock:
            grant = self._grants[session_id]
            made = grant.share_key is None
            key = grant.share_key = new_secret() if grant.share_key is None else grant.share_key
        if made:  # its run's record keeps it (server/runs/recorder.py), for a restart
            self._members_changed(session_id, grant)
        return key

    def revoke(self, session_id: str) -> int:
        """Forget the share key and every member but the creator, and close at once the
        streams and 3D views the others have open (:meth:`Session.close_others`, code 4403,
        a ``closed`` message with :data:`REVOKED_REASON`); returns the streams closed."""
        with self._lock:
            grant = self._grants[session_id]
            grant.share_key = None
            grant.members = {grant.owner}
            creator = grant.owner
        self._members_changed(session_id, grant)
        session = self.manager.find(session_id)
        return session.close_others(frozenset({creator}), REVOKED_REASON) if session is not None else 0

    def join(self, session_id: str, owner: str, key: str) -> bool:
        """Make ``owner`` a member if ``key`` is the session's share key (constant-time check)."""
        with self._lock:
            grant = self._grants.get(session_id)
            if grant is None or grant.share_key is None:
                return False
            if not hmac.compare_digest(grant.share_key.encode(), key.encode("utf-8", "replace")):
                return False
            grant.members.add(owner)
        self._members_changed(session_id, grant)
        return True

    # sessions as one browser sees them -------------------------------------------------
    def find(self, session_id: str, owner: str) -> Session | None:
        """The session if it exists and ``owner`` may reach it, else None."""
        session = self.manager.find(session_id)
        return session if session is not None and self.allowed(session_id, owner) else None

    def get(self, session_id: str, owner: str) -> Session:
        """The session, or :class:`UnknownSessionError` (404) whether it is absent or private."""
        session = self.find(session_id, owner)
        if session is None:
            raise UnknownSessionError(session_id)
        return session

    def visible(self, owner: str) -> list[Session]:
        """The sessions ``owner`` may reach (``default`` first), oldest first."""
        return [s for s in self.manager.sessions() if self.allowed(s.id, owner)]

    def scoped(self, owner: str) -> ScopedSessions:
        """A manager-like view (``get``, ``find``) restricted to what ``owner`` may reach."""
        return ScopedSessions(self, owner)


@dataclass
class ScopedSessions:
    """``get``/``find`` of the sessions one browser may reach (for code written against the manager)."""

    access: Access
    owner: str

    def get(self, session_id: str) -> Session:
        """As :meth:`SessionManager.get`, private sessions of others being unknown."""
        return self.access.get(session_id, self.owner)

    def find(self, session_id: str) -> Session | None:
        """As :meth:`SessionManager.find`, private sessions of others being None."""
        return self.access.find(session_id, self.owner)


def install(app: Any, manager: SessionManager) -> Access:
    """Add the cookie middleware and the grants to ``app`` (call before the AccessGuard is added,
    so that the guard runs first and refused requests get no identity)."""
    access = Access(manager)
    app.state.access = access
    app.add_middleware(OwnerCookie)
    return access

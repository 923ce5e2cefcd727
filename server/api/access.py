"""Sharing a private session by link: the share key, joining with it, revoking it (``server/auth/privacy.py``)."""

from __future__ import annotations

from typing import Any
from urllib.parse import quote

from fastapi import APIRouter, Response, status
from pydantic import BaseModel, ConfigDict, Field

from server.api.deps import AccessDep, OwnerDep, SessionDep
from server.api.models import SessionInfo, ShareAnswer
from server.sessions.errors import SessionError, UnknownSessionError
from server.sessions.manager import DEFAULT_ID

router = APIRouter(prefix="/api/sessions", tags=["sessions"])


class JoinRequest(BaseModel):
    """``POST /api/sessions/{id}/join``: the share key from a share link's fragment."""

    model_config = ConfigDict(extra="forbid", strict=True)
    key: str = Field(..., min_length=1, max_length=64, description="the session's share key")


def _not_for_default(session_id: str) -> None:
    if session_id == DEFAULT_ID:
        raise SessionError("the default session is shared with everybody already: it has no share key")


@router.post("/{session_id}/share", response_model=ShareAnswer, response_model_exclude_unset=True)
def share(session: SessionDep, access: AccessDep) -> dict[str, Any]:
    """This private session's share key and link (members only; the same key until revoked).

    The link carries the key in its fragment (``#share=KEY``), which browsers never send
    to the server; the page posts it to ``/join``."""
    _not_for_default(session.id)
    key = access.share_key(session.id)
    return {"session": session.id, "key": key, "link": f"/?session={quote(session.id, safe='')}#share={key}"}


@router.delete("/{session_id}/share", status_code=status.HTTP_204_NO_CONTENT)
def unshare(session: SessionDep, access: AccessDep, owner: OwnerDep) -> Response:
    """Revoke the share key: the link stops working and every member but the creator loses
    the session (creator only: 409 for the others)."""
    _not_for_default(session.id)
    if not access.is_creator(session.id, owner):
        raise SessionError("only the browser that created this session can stop sharing it")
    access.revoke(session.id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.post("/{session_id}/join", response_model=SessionInfo, response_model_exclude_unset=True)
def join(session_id: str, req: JoinRequest, access: AccessDep, owner: OwnerDep) -> dict[str, Any]:
    """Become a member of a shared private session with its share key; its SessionInfo.

    A wrong key, a revoked one and an unknown session all answer the same 404 (a browser that
    is a member already, e.g. the creator opening an old link, just gets the SessionInfo)."""
    if not access.allowed(session_id, owner) and not access.join(session_id, owner, req.key):
        raise UnknownSessionError(session_id)
    session = access.get(session_id, owner)
    session.touch()
    return session.info()

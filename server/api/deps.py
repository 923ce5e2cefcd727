"""FastAPI dependencies (override them in tests with ``app.dependency_overrides``)."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends
from starlette.requests import HTTPConnection

from server.auth.privacy import SCOPE_KEY, Access
from server.jobs.pool import JobPool
from server.sessions.manager import SessionManager
from server.sessions.session import Session
from server.settings import Settings


def get_settings(conn: HTTPConnection) -> Settings:
    """The application's settings."""
    settings: Settings = conn.app.state.settings
    return settings


def get_manager(conn: HTTPConnection) -> SessionManager:
    """The application's session manager."""
    manager: SessionManager = conn.app.state.manager
    return manager


def get_jobs(conn: HTTPConnection) -> JobPool:
    """The application's pool of headless jobs (compare, tuner)."""
    jobs: JobPool = conn.app.state.jobs
    return jobs


def get_access(conn: HTTPConnection) -> Access:
    """Who may reach which session (``server/auth/privacy.py``)."""
    access: Access = conn.app.state.access
    return access


def get_owner(conn: HTTPConnection) -> str:
    """The browser identity of the request (its ``iwip_owner`` cookie; "" outside the middleware)."""
    return str(conn.scope.get(SCOPE_KEY, ""))


ManagerDep = Annotated[SessionManager, Depends(get_manager)]
JobsDep = Annotated[JobPool, Depends(get_jobs)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
AccessDep = Annotated[Access, Depends(get_access)]
OwnerDep = Annotated[str, Depends(get_owner)]


def get_session(session_id: str, access: AccessDep, owner: OwnerDep) -> Session:
    """The session named in the path (404 if unknown or another browser's private one); counts as activity."""
    session = access.get(session_id, owner)
    session.touch()
    return session


SessionDep = Annotated[Session, Depends(get_session)]

"""FastAPI dependencies (override them in tests with ``app.dependency_overrides``)."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends
from starlette.requests import HTTPConnection

from .jobs import JobPool
from .manager import SessionManager
from .session import Session
from .settings import Settings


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


ManagerDep = Annotated[SessionManager, Depends(get_manager)]
JobsDep = Annotated[JobPool, Depends(get_jobs)]
SettingsDep = Annotated[Settings, Depends(get_settings)]


def get_session(session_id: str, manager: ManagerDep) -> Session:
    """The session named in the path (404 if unknown); counts as activity."""
    session = manager.get(session_id)
    session.touch()
    return session


SessionDep = Annotated[Session, Depends(get_session)]

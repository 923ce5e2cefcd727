"""Fixtures of the server tests: an app under TestClient and a real uvicorn on loopback."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings

from .helpers import Clock, LiveServer, isolated_settings, lab_settings


@pytest.fixture(autouse=True)
def _clean_env(monkeypatch: pytest.MonkeyPatch) -> None:
    """Settings come from the tests alone, not from IWIP_* variables of the machine."""
    for name in Settings.model_fields:
        monkeypatch.delenv(f"IWIP_{name.upper()}", raising=False)


@pytest.fixture
def make_client() -> Iterator[Callable[..., TestClient]]:
    """``make_client(**settings)``: a started app under TestClient (stopped after the test)."""
    clients: list[TestClient] = []

    def make(**overrides: Any) -> TestClient:
        client = TestClient(create_app(lab_settings(**overrides)))
        client.__enter__()
        clients.append(client)
        return client

    yield make
    for client in clients:
        client.__exit__(None, None, None)


@pytest.fixture
def client(make_client: Callable[..., TestClient]) -> TestClient:
    """A started app with the default test settings."""
    return make_client()


@pytest.fixture(scope="module")
def module_client() -> Iterator[TestClient]:
    """A started app with the default test settings, shared by the tests of one module that
    change nothing in it (requests it refuses): one app's start instead of one per case."""
    with TestClient(create_app(isolated_settings())) as client:
        yield client


@pytest.fixture
def clock() -> Iterator[Clock]:
    """The 3D ghosts on a fake clock; their registry emptied after (tests/server/test_ghosts.py)."""
    from server.view3d import ghosts

    c = Clock()
    ghosts.set_clock(c)
    yield c
    ghosts.set_clock(time.monotonic)
    for session in ("s1", "s2"):
        ghosts.clear_ghosts(session)
    ghosts._pages.clear()  # the fake 3D views of this test are gone
    ghosts._page_seen.clear()
    ghosts._drawn.clear()


@pytest.fixture
def live_server() -> Iterator[Callable[..., LiveServer]]:
    """``live_server(**settings)``: a started uvicorn on 127.0.0.1 (stopped after the test)."""
    servers: list[LiveServer] = []

    def make(**overrides: Any) -> LiveServer:
        server = LiveServer(lab_settings(**overrides)).start()
        servers.append(server)
        return server

    yield make
    for server in servers:
        server.stop()


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Every server test gets a 120 s timeout (pytest-timeout) unless it sets its own."""
    for item in items:
        if "tests/server/" in str(item.fspath).replace("\\", "/") and item.get_closest_marker("timeout") is None:
            item.add_marker(pytest.mark.timeout(120))

"""Quotas per browser (issue 28): the sessions one browser may hold at once
(``IWIP_MAX_SESSIONS_PER_OWNER``), so that one browser cannot take every session slot."""

from __future__ import annotations

from collections.abc import Callable

from fastapi.testclient import TestClient

from .helpers import manager_of


def other_browser(client: TestClient) -> TestClient:
    """A second browser on the same running app: its own, empty cookie jar."""
    return TestClient(client.app, base_url=str(client.base_url))


def test_a_browser_holds_at_most_4_sessions_by_default_others_are_not_blocked(client: TestClient) -> None:
    mine = [client.post("/api/sessions", json={}) for _ in range(4)]
    assert [r.status_code for r in mine] == [201] * 4
    fifth = client.post("/api/sessions", json={"id": "one-too-many"})
    assert fifth.status_code == 409
    assert "IWIP_MAX_SESSIONS_PER_OWNER" in fifth.json()["detail"] and "4" in fifth.json()["detail"]
    assert manager_of(client).find("one-too-many") is None  # nothing half made
    other = other_browser(client)
    assert other.post("/api/sessions", json={}).status_code == 201  # another browser still gets one
    assert client.delete(f"/api/sessions/{mine[0].json()['id']}").status_code == 204
    assert client.post("/api/sessions", json={}).status_code == 201  # a freed slot is usable again


def test_joined_sessions_and_default_do_not_count_and_the_setting_is_read(
    make_client: Callable[..., TestClient],
) -> None:
    lab = make_client(max_sessions_per_owner=1)
    other = other_browser(lab)
    theirs = other.post("/api/sessions", json={}).json()["id"]
    key = other.post(f"/api/sessions/{theirs}/share").json()["key"]
    assert lab.post(f"/api/sessions/{theirs}/join", json={"key": key}).status_code == 200
    assert lab.post("/api/sessions/default/control", json={"action": "step", "steps": 5}).status_code == 200
    assert lab.post("/api/sessions", json={}).status_code == 201  # its one: joined ones are not its own
    r = lab.post("/api/sessions", json={})
    assert r.status_code == 409 and "IWIP_MAX_SESSIONS_PER_OWNER" in r.json()["detail"]

"""Quotas per browser and owned imports (issue 28): the sessions one browser may hold at once
(``IWIP_MAX_SESSIONS_PER_OWNER``), so that one browser cannot take every session slot; imported
presets private to their browser (never overwriting another's, never listed to another),
shared by their stored name, bounded in number (409) and bytes (413) per browser."""

from __future__ import annotations

from collections.abc import Callable

from fastapi.testclient import TestClient
from httpx import Response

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


# ---------------------------------------------------------------------- imported presets
PRESET_TEXT = (
    'title = "mine"\nextends = "_sim-astw"\n[set]\n"controller.astw.omega1" = {omega1}\n'
    '[source]\n"controller.astw.omega1" = "assumption: a try"\n'
)


def import_preset(client: TestClient, sid: str, name: str, omega1: float = 90.0, **extra: object) -> Response:
    """POST a preset import of ``name`` into the session ``sid`` (not started)."""
    body = {"preset": {"name": name, "toml": PRESET_TEXT.format(omega1=omega1), **extra}, "start": False}
    return client.post(f"/api/sessions/{sid}/import", json=body)


def preset_names(client: TestClient) -> set[str]:
    return {p["name"] for p in client.get("/api/presets").json()}


def test_an_imported_preset_is_its_browser_s_never_overwritten_nor_listed_by_another(client: TestClient) -> None:
    other = other_browser(client)
    mine_sid = client.post("/api/sessions", json={}).json()["id"]
    theirs_sid = other.post("/api/sessions", json={}).json()["id"]
    shipped = preset_names(client)
    mine = import_preset(client, mine_sid, "same-label", omega1=90.0)
    theirs = import_preset(other, theirs_sid, "same-label", omega1=70.0)  # the same label: no conflict
    assert mine.status_code == 200 and theirs.status_code == 200, (mine.text, theirs.text)
    mine_name, theirs_name = mine.json()["imported"]["name"], theirs.json()["imported"]["name"]
    assert mine_name != theirs_name and mine.json()["config"]["controller.astw.omega1"] == 90.0
    assert theirs.json()["config"]["controller.astw.omega1"] == 70.0
    assert preset_names(client) == shipped | {mine_name}  # its own and the shipped ones
    assert preset_names(other) == shipped | {theirs_name}
    # the first import runs as it was: the other browser's did not replace it
    r = client.post(f"/api/sessions/{mine_sid}/control", json={"action": "reset", "preset": mine_name})
    assert r.status_code == 200 and r.json()["config"]["controller.astw.omega1"] == 90.0
    # overwrite replaces one's own import in place, under the same stored name
    again = import_preset(client, mine_sid, "same-label", omega1=95.0)
    assert again.status_code == 422 and "overwrite" in again.json()["detail"][0]["msg"]
    replaced = import_preset(client, mine_sid, "same-label", omega1=95.0, overwrite=True)
    assert replaced.status_code == 200 and replaced.json()["imported"]["name"] == mine_name
    assert replaced.json()["config"]["controller.astw.omega1"] == 95.0
    assert preset_names(other) == shipped | {theirs_name}


def test_an_imported_preset_is_shared_by_its_stored_name(client: TestClient) -> None:
    sid = client.post("/api/sessions", json={}).json()["id"]
    name = import_preset(client, sid, "to-share", omega1=88.0).json()["imported"]["name"]
    other = other_browser(client)
    assert name not in preset_names(other)
    r = other.post("/api/sessions", json={"preset": name})  # given the name, it runs it
    assert r.status_code == 201 and r.json()["config"]["controller.astw.omega1"] == 88.0


def test_imported_presets_per_browser_are_bounded_in_number_and_bytes(
    make_client: Callable[..., TestClient],
) -> None:
    lab = make_client(max_imports_per_owner=2, max_import_bytes_per_owner=2_000)
    sid = lab.post("/api/sessions", json={}).json()["id"]
    assert import_preset(lab, sid, "one").status_code == 200
    assert import_preset(lab, sid, "two").status_code == 200
    third = import_preset(lab, sid, "three")
    assert third.status_code == 409 and "IWIP_MAX_IMPORTS_PER_OWNER" in third.json()["detail"]
    assert import_preset(lab, sid, "two", omega1=91.0, overwrite=True).status_code == 200  # a replacement fits
    padded = {"name": "two", "toml": PRESET_TEXT.format(omega1=92.0) + "#" * 1_800 + "\n", "overwrite": True}
    big = lab.post(f"/api/sessions/{sid}/import", json={"preset": padded, "start": False})
    assert big.status_code == 413 and "IWIP_MAX_IMPORT_BYTES_PER_OWNER" in big.json()["detail"]
    listed = preset_names(lab)
    assert sum(1 for n in listed if n.startswith(("one.", "two.", "three."))) == 2  # nothing written beyond
    other = other_browser(lab)  # another browser has its own allowance
    other_sid = other.post("/api/sessions", json={}).json()["id"]
    assert import_preset(other, other_sid, "three").status_code == 200


def test_an_owner_revokes_an_imported_preset_s_share_and_a_member_loses_it(client: TestClient) -> None:
    sid = client.post("/api/sessions", json={}).json()["id"]
    name = import_preset(client, sid, "to-revoke", omega1=86.0).json()["imported"]["name"]
    member = other_browser(client)
    assert member.post("/api/sessions", json={"preset": name}).status_code == 201  # given the link, it runs it
    assert member.delete(f"/api/presets/{name}/share").status_code == 404  # only its owner revokes it
    assert member.post("/api/sessions", json={"preset": name}).status_code == 201  # (nothing changed)
    r = client.delete(f"/api/presets/{name}/share")
    assert r.status_code == 200, r.text
    renamed = r.json()["name"]
    assert r.json()["revoked"] == name and r.json()["label"] == "to-revoke" and renamed != name
    assert renamed.startswith("to-revoke.") and len(renamed) == len(name)  # a fresh key of the same size
    lost = member.post("/api/sessions", json={"preset": name})
    assert lost.status_code == 422 and "unknown preset" in lost.text, lost.text  # the member lost it
    assert name not in preset_names(client) and renamed in preset_names(client)  # the owner keeps the import
    r = client.post(f"/api/sessions/{sid}/control", json={"action": "reset", "preset": renamed})
    assert r.status_code == 200 and r.json()["config"]["controller.astw.omega1"] == 86.0  # the same contents
    assert client.delete(f"/api/presets/{name}/share").status_code == 404  # the old name is nobody's now
    again = member.post("/api/sessions", json={"preset": renamed})  # a new link, given again: runs it
    assert again.status_code == 201 and again.json()["config"]["controller.astw.omega1"] == 86.0

"""Every kind of bad input gets a 4xx naming the field, and the running simulation goes on untouched."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from .helpers import headless, manager_of, same, wait_for

JSON = {"content-type": "application/json"}

# (method, path, json body or raw bytes, status, loc of the first error or a word of the detail)
CASES: list[tuple[str, str, Any, int, Any]] = [
    ("PATCH", "params", {"controller.astw.muu": 1.0}, 422, ["body", "controller.astw.muu"]),
    ("PATCH", "params", {"controller.astw.mu": "abc"}, 422, ["body", "controller.astw.mu"]),
    ("PATCH", "params", {"controller.astw.mu": "0.01"}, 422, ["body", "controller.astw.mu"]),
    ("PATCH", "params", {"controller.astw.projection": 3}, 422, ["body", "controller.astw.projection"]),
    ("PATCH", "params", {"sim.seed": 1.5}, 422, ["body", "sim.seed"]),
    ("PATCH", "params", b'{"controller.astw.mu": NaN}', 422, ["body", "controller.astw.mu"]),
    ("PATCH", "params", b'{"plant.m": Infinity}', 422, ["body", "plant.m"]),
    ("PATCH", "params", {"controller.astw.mu": -1.0}, 422, ["body", "controller.astw.mu"]),
    ("PATCH", "params", {"sensors.mode": "perfect"}, 422, ["body", "sensors.mode"]),
    ("PATCH", "params", {"controller.name": "pid"}, 422, ["body", "controller.name"]),
    ("PATCH", "params", {"controller.astw.mu": 0.01, "plant.m": -5.0}, 422, ["body", "plant.m"]),
    ("PATCH", "params", {"plant.wheel_r_inner": 0.5}, 422, ["body", "plant.wheel_r_inner"]),
    ("PATCH", "params", {}, 422, ["body"]),
    ("PATCH", "params", [1, 2], 422, ["body"]),
    ("PATCH", "params", b"{not json", 422, ["body"]),
    ("POST", "control", {"action": "jump"}, 422, ["body", "action"]),
    ("POST", "control", {}, 422, ["body", "action"]),
    ("POST", "control", {"action": "start", "preset": "nope"}, 422, ["body", "preset"]),
    ("POST", "control", {"action": "start", "preset": "../../etc/passwd"}, 422, ["body", "preset"]),
    ("POST", "control", {"action": "start", "controller": "pid"}, 422, ["body", "controller"]),
    ("POST", "control", {"action": "start", "speed": 0.0}, 422, ["body", "speed"]),
    ("POST", "control", {"action": "start", "speed": 11}, 422, ["body", "speed"]),
    ("POST", "control", {"action": "start", "speed": "fast"}, 422, ["body", "speed"]),
    ("POST", "control", b'{"action": "start", "speed": NaN}', 422, ["body", "speed"]),
    ("POST", "control", {"action": "step", "steps": 0}, 422, ["body", "steps"]),
    ("POST", "control", {"action": "start", "steps": 5}, 422, ["body", "steps"]),
    ("POST", "control", {"action": "start", "turbo": True}, 422, ["body", "turbo"]),
    ("POST", "disturbance", {"force": "hard"}, 422, ["body", "force"]),
    ("POST", "disturbance", b'{"force": NaN}', 422, ["body", "force"]),
    ("POST", "disturbance", {"force": 1e9}, 422, ["body", "force"]),
    ("POST", "disturbance", {"duration": 0.0}, 422, ["body", "duration"]),
    ("POST", "disturbance", {"where": "top"}, 422, ["body", "where"]),
    ("GET", "export.csv?t0=-1", None, 422, ["query", "t0"]),
    ("GET", "export.csv?t0=nan", None, 422, ["query", "t0"]),
    ("GET", "export.csv?t0=2&t1=1", None, 422, ["query", "t1"]),
    ("GET", "export.csv?t1=soon", None, 422, ["query", "t1"]),
]

SESSION_CASES: list[tuple[Any, Any]] = [
    ({"preset": "nope"}, ["body", "preset"]),
    ({"controller": "pid"}, ["body", "controller"]),
    ({"params": {"plant.m": -1}}, ["body", "params", "plant.m"]),
    ({"params": {"no.such.key": 1}}, ["body", "params", "no.such.key"]),
    ({"params": {"plant.wheel_r_inner": 0.5}}, ["body", "params", "plant.wheel_r_inner"]),
    ({"id": "a/b"}, ["body", "id"]),
    ({"speed": 20}, ["body", "speed"]),
    ({"colour": "red"}, ["body", "colour"]),
]


def send(client: TestClient, method: str, url: str, body: Any) -> Any:
    if isinstance(body, bytes):
        return client.request(method, url, content=body, headers=JSON)
    if body is None:
        return client.request(method, url)
    return client.request(method, url, json=body)


def test_every_bad_input_is_refused_naming_the_field_while_the_run_goes_on(client: TestClient) -> None:
    client.post("/api/sessions/default/control", json={"action": "start", "speed": 10.0})
    session = manager_of(client).get("default")
    config_before = dict(session.sim.config)
    for method, path, body, status, loc in CASES:
        r = send(client, method, f"/api/sessions/default/{path}", body)
        assert r.status_code == status, (method, path, body, r.text)
        detail = r.json()["detail"]
        assert isinstance(detail, list) and detail[0]["loc"][: len(loc)] == loc, (path, body, detail)
        assert detail[0]["msg"], detail
    for body, loc in SESSION_CASES:
        r = client.post("/api/sessions", json=body)
        assert r.status_code == 422, (body, r.text)
        assert r.json()["detail"][0]["loc"] == loc, (body, r.json())
    r = client.get("/api/sessions/nobody")
    assert r.status_code == 404 and "nobody" in r.json()["detail"]
    assert client.post("/api/sessions/nobody/control", json={"action": "start"}).status_code == 404
    assert wait_for(lambda: session.sim.k > 0)
    end = client.post("/api/sessions/default/control", json={"action": "pause"}).json()

    assert end["state"] == "paused" and end["step"] > 0  # the run went on meanwhile
    assert manager_of(client).ids() == ["default"]
    assert session.sim.config == config_before and session.sim.pending == {} and session.sim.events == []
    twin = headless()
    twin.step(end["step"])
    assert same(session.sim.log, twin.log)  # every row as if no bad request had come


@pytest.mark.parametrize(
    ("body", "key"), [({"controller.astw.mu": 0.02, "controller.astw.eps": -1.0}, "controller.astw.eps")]
)
def test_a_half_valid_patch_changes_nothing(client: TestClient, body: dict[str, float], key: str) -> None:
    client.post("/api/sessions/default/control", json={"action": "step", "steps": 10})
    r = client.patch("/api/sessions/default/params", json=body)
    assert r.status_code == 422 and [e["loc"] for e in r.json()["detail"]] == [["body", key]]
    cfg = client.get("/api/sessions/default").json()["config"]
    assert cfg["controller.astw.mu"] == headless().config["controller.astw.mu"]


def test_diverged_session_refuses_start_step_and_push_until_reset(client: TestClient) -> None:
    client.patch("/api/sessions/default/params", json={"controller.name": "none", "sim.theta1_limit": 2.0})
    info = client.post("/api/sessions/default/control", json={"action": "step", "steps": 5000}).json()
    assert info["state"] == "diverged"
    log_before = manager_of(client).get("default").sim.log.copy()
    for method, path, body in (
        ("POST", "control", {"action": "start"}),
        ("POST", "control", {"action": "step"}),
        ("POST", "disturbance", {}),
    ):
        r = send(client, method, f"/api/sessions/default/{path}", body)
        assert r.status_code == 409 and "diverged" in r.json()["detail"], r.text
    assert np.array_equal(manager_of(client).get("default").sim.log, log_before, equal_nan=True)


def test_messages_say_what_is_wrong(client: TestClient) -> None:
    detail = client.patch("/api/sessions/default/params", json={"mu": 1.0}).json()["detail"][0]
    assert detail["loc"] == ["body", "mu"] and "controller.astw.mu" in detail["msg"]  # did you mean ...
    detail = client.patch("/api/sessions/default/params", json={"controller.astw.mu": -1.0}).json()["detail"][0]
    assert "minimum" in detail["msg"]
    detail = client.post("/api/sessions/default/control", json={"action": "start", "turbo": 1}).json()["detail"][0]
    assert detail["loc"] == ["body", "turbo"] and "configuration" not in detail["msg"]
    detail = client.post("/api/sessions/default/control", json={"action": "start", "preset": "nope"}).json()["detail"][
        0
    ]
    assert "unknown preset 'nope'" in detail["msg"]

"""The OpenAPI document is as strict as the server's validation: each body the server refuses
with 422 is invalid by the document's schema (checked with jsonschema_rs, schemathesis' own
validator), and bodies it accepts are valid there."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import jsonschema_rs
from fastapi.testclient import TestClient

from bench.fuzz import BEYOND_SCHEMA, documented
from bench.heavy import stored_run

from .helpers import headless

# (request model in components.schemas, method, path, body)
REFUSED: list[tuple[str, str, str, Any]] = [
    ("CompareRequest", "POST", "/api/compare", {"preset": "exp2-astw", "controllers": [""]}),
    ("CompareRequest", "POST", "/api/compare", {"preset": "exp2-astw", "controllers": ["astw", "astw"]}),
    ("CompareRequest", "POST", "/api/compare", {"controllers": ["astw"]}),  # neither preset nor session
    (
        "CompareRequest",
        "POST",
        "/api/compare",
        {"session": "default", "reading": "lab-choices", "controllers": ["stw"]},
    ),
    ("CompareRequest", "POST", "/api/compare", {"preset": "nope", "controllers": ["stw"]}),
    ("DisturbanceRequest", "POST", "/api/sessions/default/disturbance", {"duration": 0}),
    ("DisturbanceRequest", "POST", "/api/sessions/default/disturbance", {"force": 1e5}),
    ("ForkRequest", "POST", "/api/sessions/default/fork", {}),
    ("ForkRequest", "POST", "/api/sessions/default/fork", {"t": 0.0, "step": 0}),
    ("ForkRequest", "POST", "/api/sessions/default/fork", {"t": -1.0}),
    ("GhostsRequest", "POST", "/api/sessions/default/ghosts", {}),
    ("ImportRequest", "POST", "/api/sessions/default/import", {"replay": None, "preset": None}),
    ("ImportRequest", "POST", "/api/sessions/default/import", {"preset": {"name": "a b", "toml": ""}}),
    ("CreateSessionRequest", "POST", "/api/sessions", {"id": "a b"}),
    ("CreateSessionRequest", "POST", "/api/sessions", {"params": {}}),
    ("CreateSessionRequest", "POST", "/api/sessions", {"params": {"plant.m": -1.0}}),
    ("CreateSessionRequest", "POST", "/api/sessions", {"params": {"no.such.key": 1}}),
    ("CreateSessionRequest", "POST", "/api/sessions", {"controller": "pid"}),
    ("CreateSessionRequest", "POST", "/api/sessions", {"preset": "nope"}),
    ("CreateSessionRequest", "POST", "/api/sessions", {"reading": "nope"}),
    ("ControlRequest", "POST", "/api/sessions/default/control", {"action": "reset", "steps": 5}),
    ("ControlRequest", "POST", "/api/sessions/default/control", {"action": "start", "controller": ""}),
]
ACCEPTED: list[tuple[str, Any]] = [
    ("CompareRequest", {"preset": "exp2-astw", "controllers": ["astw", "stw"]}),
    ("CompareRequest", {"session": "default", "controllers": ["lqr"]}),
    ("DisturbanceRequest", {"duration": 0.01, "force": 5.0}),
    ("ForkRequest", {"t": 0.0}),
    ("ForkRequest", {"step": 3, "t": None}),
    ("GhostsRequest", {"run": "r1", "result": None}),
    ("CreateSessionRequest", {"id": "lab-1", "preset": "exp2-astw", "params": {"plant.m": 0.2}}),
    ("ControlRequest", {"action": "step", "steps": 5}),
]


def _validator(doc: dict[str, Any], model: str) -> Any:
    return jsonschema_rs.validator_for({"$ref": f"#/components/schemas/{model}", "components": doc["components"]})


def test_what_the_server_refuses_the_schema_refuses(client: TestClient) -> None:
    doc = client.get("/openapi.json").json()
    for model, method, path, body in REFUSED:
        r = client.request(method, path, json=body)
        assert r.status_code == 422, (path, body, r.text)
        assert not _validator(doc, model).is_valid(body), (model, body, "valid by the schema, refused by the server")
    for model, body in ACCEPTED:
        assert _validator(doc, model).is_valid(body), (model, body)


def test_the_params_body_needs_a_key_and_the_query_columns_are_named(client: TestClient) -> None:
    doc = client.get("/openapi.json").json()
    op = doc["paths"]["/api/sessions/{session_id}/params"]["patch"]
    schema = op["requestBody"]["content"]["application/json"]["schema"]
    validator = jsonschema_rs.validator_for({**schema, "components": doc["components"]})
    assert not validator.is_valid({}) and validator.is_valid({"plant.m": 0.2})
    assert client.patch("/api/sessions/default/params", json={}).status_code == 422
    rows = doc["paths"]["/api/sessions/{session_id}/rows"]["get"]["parameters"]
    columns = next(p for p in rows if p["name"] == "columns")["schema"]
    check = jsonschema_rs.validator_for(columns)
    assert check.is_valid("t,theta1") and not check.is_valid("t,nope") and not check.is_valid("t,")
    assert client.get("/api/sessions/default/rows", params={"columns": "t,nope"}).status_code == 422


def test_a_replay_document_s_fields_are_in_the_schema_and_its_rules_beyond_it_in_the_descriptions(
    client: TestClient,
) -> None:
    doc = client.get("/openapi.json").json()
    check = _validator(doc, "ImportRequest")
    replay = client.get("/api/sessions/default/config").json()  # what the lab exports is valid
    assert check.is_valid({"replay": replay}), replay
    refused = [
        {**replay, "version": 2},  # a format the lab does not read
        {k: v for k, v in replay.items() if k != "config"},
        {**replay, "config": {"plant.m": -1.0}},
        {**replay, "events": [{"step": 0, "kind": "jump", "changes": {}}]},
        {**replay, "steps": -1},
    ]
    for bad in refused:
        r = client.post("/api/sessions/default/import", json={"replay": bad, "start": False})
        assert r.status_code == 422, (bad, r.text)
        assert not check.is_valid({"replay": bad}), (bad, "valid by the schema, refused by the server")
    text = str(doc["components"]["schemas"])
    for rule in ("plant.wheel_r_inner must be smaller than plant.wheel_r_outer", "Riccati", "16.0", "in order"):
        assert rule in text, rule  # the rules JSON Schema cannot state, said where they apply


UNSOLVABLE_LQR = {"controller.lqr.q_theta1": 0.0, "controller.lqr.q_theta1_dot": 0.0, "controller.lqr.q_wheel": 0.0}
"""LQR weights valid one by one (each >= 0) whose Riccati equation has no stabilising solution."""


def _refused_by_a_documented_rule(doc: dict[str, Any], method: str, path: str, answer: Any) -> None:
    """``answer`` is a 422 by one of bench/fuzz.py's rules beyond JSON Schema, and operation
    ``method path`` documents that rule (what the fuzz run's positive-data check admits)."""
    assert answer.status_code == 422, (method, path, answer.text)
    rule = next((r for r in BEYOND_SCHEMA if r in answer.text), None)
    assert rule is not None, (method, path, answer.text, "refused by a rule the fuzz run does not know")
    assert BEYOND_SCHEMA[rule] in documented(doc, method, path), (method, path, rule, "not in its schema")


def test_a_time_window_ending_before_it_starts_is_refused_by_a_rule_every_windowed_read_documents(
    make_client: Callable[..., TestClient], tmp_path: Path
) -> None:
    sim = headless()
    sim.step(100)
    run = stored_run(tmp_path / "runs.sqlite", sim)  # a stored run of everybody's
    client = make_client(runlib_path=str(tmp_path / "runs.sqlite"))
    doc = client.get("/openapi.json").json()
    windowed = [
        (method, path, op)
        for path, ops in doc["paths"].items()
        for method, op in ops.items()
        if {"t0", "t1"} <= {p["name"] for p in op.get("parameters", [])}
    ]
    assert {path for _m, path, _op in windowed} >= {
        "/api/sessions/{session_id}/rows",
        "/api/sessions/{session_id}/export.csv",
        "/api/sessions/{session_id}/recording.html",
        "/api/runs/{run_id}/rows",
    }
    window = {"t0": 2.0, "t1": 1.0}
    for method, path, op in windowed:
        for p in op["parameters"]:
            if p["name"] in window:  # each bound valid by its own schema
                assert jsonschema_rs.validator_for(p["schema"]).is_valid(window[p["name"]]), (path, p)
        url = path.replace("{session_id}", "default").replace("{run_id}", run)
        _refused_by_a_documented_rule(doc, method, path, client.request(method.upper(), url, params=window))


def test_lqr_weights_without_a_riccati_solution_are_refused_by_a_rule_the_schema_states(client: TestClient) -> None:
    doc = client.get("/openapi.json").json()
    body = {"controller": "lqr", "params": UNSOLVABLE_LQR}
    assert _validator(doc, "CreateSessionRequest").is_valid(body)
    _refused_by_a_documented_rule(doc, "post", "/api/sessions", client.post("/api/sessions", json=body))
    created = client.post("/api/sessions", json={"controller": "lqr"})
    assert created.status_code == 201, created.text
    path = "/api/sessions/{session_id}/params"
    answer = client.patch(f"/api/sessions/{created.json()['id']}/params", json=UNSOLVABLE_LQR)
    _refused_by_a_documented_rule(doc, "patch", path, answer)

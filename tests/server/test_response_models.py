"""The routes' response models (``server/api/models.py``, ``server/api/tool_models.py``):
/openapi.json names a model for every JSON answer, and typing the answers changed none of them."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from fastapi.testclient import TestClient

from server.api.models import ReplayDocument, Rows

from .helpers import manager_of, wait_for


def _json_answers(doc: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """``"METHOD path" -> schema`` of every operation's 2xx JSON answer."""
    out = {}
    for path, item in doc["paths"].items():
        for method, op in item.items():
            for code, answer in op["responses"].items():
                schema = answer.get("content", {}).get("application/json", {}).get("schema")
                if code.startswith("2") and schema is not None:
                    out[f"{method.upper()} {path}"] = schema
    return out


def test_every_json_answer_of_the_openapi_names_its_model(client: TestClient) -> None:
    doc = client.get("/openapi.json").json()
    answers = _json_answers(doc)
    assert len(answers) >= 40
    models = doc["components"]["schemas"]
    for op, schema in answers.items():
        # a model, a list of one, or one of several models (the analysis: the IWIP's or another system's)
        refs = [schema.get("$ref") or schema.get("items", {}).get("$ref")]
        refs = [s.get("$ref") for s in schema["anyOf"]] if "anyOf" in schema else refs
        assert None not in refs, f"{op} answers JSON without a model: {json.dumps(schema)[:120]}"
        for ref in refs:
            assert models[ref.split("/")[-1]].get("properties"), (op, ref)  # named fields, not an open object
    assert answers["GET /api/sessions/{session_id}"] == {"$ref": "#/components/schemas/SessionInfo"}
    assert answers["GET /api/runs/{run_id}/rows"] == {"$ref": "#/components/schemas/Rows"}


def test_session_info_is_the_sessions_own_dict_unchanged(client: TestClient) -> None:
    client.post("/api/sessions/default/control", json={"action": "step", "steps": 50})
    client.patch("/api/sessions/default/params", json={"sim.seed": 7})  # an integer key, pending
    expected = manager_of(client).get("default").info()  # paused: nothing changes between the two
    answer = client.get("/api/sessions/default").json()
    assert answer == json.loads(json.dumps(expected))
    assert list(answer) == list(expected)  # the same keys in the same order, none added
    assert list(answer["metrics"]) == list(expected["metrics"])
    assert type(answer["step"]) is int and type(answer["metrics"]["samples"]) is int  # no int -> float
    assert answer["pending"] == {"sim.seed": 7} and type(answer["pending"]["sim.seed"]) is int


def test_answers_with_optional_fields_get_no_keys_the_handler_did_not_write(client: TestClient) -> None:
    assert client.get("/api/sessions/default/tune").json() == {
        "state": "idle",
        "progress": None,
        "result": None,
        "error": None,
    }
    wizard = client.get("/api/sessions/default/wizard").json()
    assert list(wizard) == ["active", "session", "steps"] and wizard["active"] is False
    assert len(wizard["steps"]) == 8


def test_answers_written_as_responses_read_as_their_documented_model(
    make_client: Callable[..., TestClient], tmp_path: Path
) -> None:
    # rows and replay.json write their own bytes: the model documents them, not checked by FastAPI
    client = make_client(runlib_path=str(tmp_path / "runs.sqlite"))
    client.post("/api/sessions/default/control", json={"action": "step", "steps": 30})
    rows = client.get("/api/sessions/default/rows", params={"max_points": 5}).json()
    assert Rows.model_validate(rows).model_dump(mode="json", exclude_unset=True) == rows
    assert rows["n_rows"] == len(rows["rows"]) > 0
    client.post("/api/sessions/default/control", json={"action": "reset"})  # archives the run (its writer thread)
    assert wait_for(lambda: bool(client.get("/api/runs").json()))
    run = client.get("/api/runs").json()[0]
    replay = client.get(f"/api/runs/{run['id']}/replay.json").json()
    assert ReplayDocument.model_validate(replay).model_dump(mode="json", exclude_unset=True) == replay
    assert replay["steps"] == 30

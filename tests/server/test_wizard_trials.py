"""The wizard runs each try itself (server/api/wizard_trials.py): from the step's own start,
labelled with the values it was run with, the same run as a headless one of that
configuration; step 4's search raises Theta until the pendulum moves, as the paper's step says."""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from sim_core import Simulation
from sim_core.config.values import resolve
from sim_core.tuning import steps as T

from .helpers import manager_of
from .test_wizard_api import session, walk_to_4, wiz

THETA = T.K_THETA


@pytest.fixture(autouse=True)
def _data(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("IWIP_DATA_DIR", str(tmp_path / "data"))


def _headless(config: dict[str, Any]) -> Simulation:
    sim = Simulation(config)
    sim.run()
    return sim


def _step_start(view: dict[str, Any], reading: str | None, **values: Any) -> dict[str, Any]:
    """The preset's scenario with the values kept at steps 1-3 and ``values`` on top."""
    base = T.WizardState.for_preset(view["preset"], reading=reading).base
    return resolve(base, *(view["chosen"][str(n)] for n in (1, 2, 3)), values)


def test_a_trial_runs_from_the_step_s_start_and_carries_the_values_it_was_run_with(client: TestClient) -> None:
    sid = session(client, start=True)  # the live run goes on meanwhile: a trial does not judge it
    view = walk_to_4(client, sid)
    client.patch(f"/api/sessions/{sid}/params", json={THETA: 0.02})  # typed, but not the trial's value
    tried = 0.05
    view = wiz(client, sid, "trial", values={THETA: tried})
    live = manager_of(client).get(sid)
    assert view["trial"]["values"][THETA] == tried and view["tries"][-1]["values"][THETA] == tried
    assert view["trial"]["label"] == f"Theta = {tried:.4g}" and view["readout"] == view["tries"][-1]["readout"]
    assert f"Theta = {tried:.6g}" in view["readout"]["explanation"]
    assert live.sim.config[THETA] == tried and live.state == "paused"
    assert live.sim.k == round(float(live.sim.config["sim.duration"]) / live.sim.dt)  # the whole scenario
    twin = _headless(_step_start(view, live.sim.reading, **{THETA: tried}))  # headless, from the step's start
    assert np.array(live.sim.log).tobytes() == twin.log.tobytes()
    expected = T.run_metrics(twin.log, twin.dt, twin.config, twin.diverged)
    assert view["tries"][-1]["metrics"]["moved"] == expected["moved"]
    assert view["tries"][-1]["metrics"]["ise"] == pytest.approx(expected["ise"], rel=1e-12)
    again = wiz(client, sid, method="GET")  # the poll: still that trial's verdict, not a live one
    assert again["trial"] == view["trial"] and again["readout"] == view["readout"]
    client.patch(f"/api/sessions/{sid}/params", json={THETA: 0.3})  # a slider moved: the live readout
    assert wiz(client, sid, method="GET")["trial"] is None


def test_a_locked_key_and_a_trial_at_steps_1_to_3_are_refused_naming_the_field(client: TestClient) -> None:
    sid = session(client)
    wiz(client, sid, method="PUT")
    r = client.post(f"/api/sessions/{sid}/wizard/trial", json={})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == "step"
    walk_to_4(client, sid)
    r = client.post(f"/api/sessions/{sid}/wizard/trial", json={"values": {T.K_OMEGA1: 2.0}})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == T.K_OMEGA1


def test_step_4_s_search_raises_theta_from_step_1_s_until_the_pendulum_moves(client: TestClient) -> None:
    sid = session(client)
    view = walk_to_4(client, sid)
    theta_1 = view["chosen"]["1"][THETA]
    view = wiz(client, sid, "search")
    thetas = [t["values"][THETA] for t in view["tries"]]
    assert thetas[0] == pytest.approx(theta_1, rel=1e-3)
    assert all(b == pytest.approx(2 * a, rel=1e-3) for a, b in itertools.pairwise(thetas))
    moved = [t["metrics"]["moved"] for t in view["tries"]]
    assert moved[-1] and not any(moved[:-1])  # increased until it moves, and no further
    assert view["readout"]["met"] and view["trial"]["values"][THETA] == thetas[-1]
    cfg = manager_of(client).get(sid).sim.config
    assert _headless(dict(cfg)).log.tobytes() == np.array(manager_of(client).get(sid).sim.log).tobytes()
    after = wiz(client, sid, "next")
    assert after["current"] == 5 and after["chosen"]["4"][THETA] == thetas[-1]
    assert after["verdicts"]["4"]["met"]


def test_the_live_readout_says_when_its_run_cannot_speak_for_the_values_shown(client: TestClient) -> None:
    """Theta typed during a run: the readout says the run began with another value (run a trial);
    a run that fell says so; a trial from the step's start speaks for itself."""
    sid = session(client)
    view = walk_to_4(client, sid)
    theta_1 = view["chosen"]["1"][THETA]
    assert client.post(f"/api/sessions/{sid}/control", json={"action": "reset"}).status_code == 200
    client.post(f"/api/sessions/{sid}/control", json={"action": "step", "steps": 200})
    client.patch(f"/api/sessions/{sid}/params", json={THETA: 0.3})
    client.post(f"/api/sessions/{sid}/control", json={"action": "step", "steps": 200})
    live = wiz(client, sid, method="GET")
    assert live["trial"] is None
    assert live["readout"]["explanation"].startswith(f"This run began with Theta = {theta_1}")
    r = client.post(f"/api/sessions/{sid}/wizard/evaluate", json={})  # recording it would mislabel it
    assert r.status_code == 409 and f"began with Theta = {theta_1}" in r.json()["detail"], r.text
    sim = manager_of(client).get(sid)
    client.patch(f"/api/sessions/{sid}/params", json={THETA: theta_1})  # Lemma 1's small Theta: it falls
    assert client.post(f"/api/sessions/{sid}/control", json={"action": "reset"}).status_code == 200
    client.post(f"/api/sessions/{sid}/control", json={"action": "step", "steps": 20_000})
    assert sim is manager_of(client).get(sid) and manager_of(client).get(sid).fallen.fallen  # (the plant's fall)
    fell = wiz(client, sid, method="GET")["readout"]["explanation"]
    assert fell.startswith("The pendulum fell at t = ") and "Run a trial" in fell
    tried = wiz(client, sid, "trial", values={THETA: 0.3})
    assert not tried["readout"]["explanation"].startswith(("The pendulum fell", "This run began"))

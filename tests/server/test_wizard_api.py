"""The wizard's and the tuner's endpoints (issue 5, sections 1-3): state per session that
survives re-reading, locks, readouts judged on real runs, saving and exporting presets,
and "tune for me" in the background while the live run goes on."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from sim_core.config.presets import load_preset, presets_dir
from sim_core.config.readings import DEFAULT_READING
from sim_core.tuning import steps as T

from .helpers import wait_for

PRESET = "exp2-astw"
A = "controller.astw."


@pytest.fixture(autouse=True)
def _presets(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The user's data folder in ``tmp_path``: the wizard saves there (returned: its presets folder)."""
    monkeypatch.setenv("IWIP_DATA_DIR", str(tmp_path / "data"))
    return tmp_path / "data" / "presets"


def session(client: TestClient, **body: Any) -> str:
    r = client.post("/api/sessions", json={"preset": PRESET, **body})
    assert r.status_code == 201, r.text
    return str(r.json()["id"])


def wiz(client: TestClient, sid: str, action: str = "", method: str = "POST", **body: Any) -> dict[str, Any]:
    path = f"/api/sessions/{sid}/wizard" + (f"/{action}" if action else "")
    r = client.request(method, path, json=body if body or method == "PUT" else None)
    assert r.status_code == 200, r.text
    return dict(r.json())


def run(client: TestClient, sid: str, steps: int) -> None:
    """Restart the session's run (pending values applied) and advance it ``steps`` control steps."""
    for body in ({"action": "reset"}, {"action": "step", "steps": steps}):
        r = client.post(f"/api/sessions/{sid}/control", json=body)
        assert r.status_code == 200, r.text


def walk_to_4(client: TestClient, sid: str) -> dict[str, Any]:
    """Steps 1-3 with the paper's prescribed values, then step 4."""
    wiz(client, sid, method="PUT")
    for _ in range(3):
        wiz(client, sid, "choose", prescribed=True)
        view = wiz(client, sid, "next")
    return view


def test_steps_in_the_papers_order_and_state_survives_rereading(client: TestClient) -> None:
    sid = session(client)
    before = wiz(client, sid, method="GET")
    assert before["active"] is False
    assert [s["number"] for s in before["steps"]] == list(range(1, 9))
    assert before["steps"][0]["instruction"].startswith("Compute the expressions of Θ and Υ")
    view = wiz(client, sid, method="PUT")
    assert view["current"] == 1 and view["unlocked"] == [A + "Theta", A + "Upsilon"]
    assert A + "km" in view["locked"] and A + "Theta" not in view["locked"]
    assert view["readout"]["met"] is False  # exp2-astw's Theta = 0.795 is not Lemma 1's
    view = wiz(client, sid, "choose", prescribed=True)
    assert view["readout"]["met"] is True
    assert view["readout"]["values"]["Theta"] == pytest.approx(view["values"][A + "Theta"])
    wiz(client, sid, "next")
    again = wiz(client, sid, method="GET")  # a page reload reads the same state
    assert again["current"] == 2 and again["unlocked"] == [A + "k1_0", A + "km"]
    lemma1 = T.lemma1_values(T.WizardState.for_preset(PRESET, reading=DEFAULT_READING).config())  # the session's
    assert again["chosen"]["1"][A + "Theta"] == pytest.approx(lemma1["Theta"])
    assert wiz(client, sid, "back")["current"] == 1
    assert wiz(client, sid, method="GET")["chosen"]["1"] == again["chosen"]["1"]


def test_two_sessions_tune_independently(client: TestClient) -> None:
    a, b = session(client), session(client)
    wiz(client, a, method="PUT")
    wiz(client, b, method="PUT")
    wiz(client, a, "choose", prescribed=True)
    wiz(client, a, "next")
    wiz(client, a, "next")
    va, vb = wiz(client, a, method="GET"), wiz(client, b, method="GET")
    assert (va["current"], vb["current"]) == (3, 1)
    assert "1" in va["chosen"] and vb["chosen"] == {}
    assert vb["values"][A + "Theta"] == 0.795  # b's run still has its preset's Theta


def test_locked_keys_are_refused_naming_the_key(client: TestClient) -> None:
    sid = session(client)
    wiz(client, sid, method="PUT")
    r = client.post(f"/api/sessions/{sid}/wizard/choose", json={"values": {A + "km": 1.0}})
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["body", "values", A + "km"]
    assert "locked at step 1" in r.json()["detail"][0]["msg"]
    assert client.get(f"/api/sessions/{sid}").json()["config"][A + "km"] == 17.5  # nothing changed
    r = client.post(f"/api/sessions/{sid}/wizard/choose", json={"values": {A + "Theta": -1.0}})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == A + "Theta"
    r = client.post(f"/api/sessions/{sid}/wizard/choose", json={"values": {A + "Theta": 0.5}, "bogus": 1})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == "bogus"
    for _ in range(3):
        wiz(client, sid, "next")
    r = client.post(f"/api/sessions/{sid}/wizard/choose", json={"prescribed": True})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "prescribed"]


def test_step4_unmet_then_met_on_real_runs_and_tries_kept(client: TestClient) -> None:
    sid = session(client)
    view = walk_to_4(client, sid)
    assert view["current"] == 4 and view["unlocked"] == [A + "Theta"]
    assert view["values"][A + "km"] == 1.0 and view["values"][A + "omega1"] == 1.0
    run(client, sid, 3000)  # 3 s with Lemma 1's small Theta: the pendulum does not come up
    low = wiz(client, sid, "evaluate", label="Lemma 1")
    assert low["readout"]["met"] is False and "increase Theta" in low["readout"]["explanation"]
    wiz(client, sid, "choose", values={A + "Theta": 0.3})
    run(client, sid, 3000)
    live = wiz(client, sid, method="GET")["readout"]  # the live readout, before recording
    assert live["met"] is True
    high = wiz(client, sid, "evaluate", label="Theta 0.3")
    assert high["readout"]["met"] is True and high["readout"]["values"]["moved_at"] > 0
    assert [t["readout"]["met"] for t in high["tries"]] == [False, True]
    assert [row["moved"] for row in high["readout"]["values"]["trend"]] == [False, True]


def test_steps_5_to_7_keep_the_trend_of_earlier_tries(client: TestClient) -> None:
    sid = session(client)
    walk_to_4(client, sid)
    wiz(client, sid, "choose", values={A + "Theta": 0.3})
    view = wiz(client, sid, "next")
    assert view["current"] == 5 and view["unlocked"] == [A + "omega1"]
    assert A + "gamma1" in view["locked"]
    for omega in (1.0, 8.0):
        wiz(client, sid, "choose", values={A + "omega1": omega})
        run(client, sid, 4000)
        view = wiz(client, sid, "evaluate")
    trend = view["readout"]["values"]["trend"]
    assert [row["omega1"] for row in trend] == [1.0, 8.0]
    assert all(row["ise"] > 0 and row["chattering"] >= 0 for row in trend)
    assert len(view["tries"]) == 2


# the units of the figures the readouts give, from their definitions: the plant's lumped
# parameters of (22) and Lemma 1 (I, i2, Theta = i2 I/(I + i2) in kg m^2; m0 = m l + M L1 in kg m;
# Upsilon = i2 m0 g sin(theta1)/(I + i2) a torque); ISE = int theta1^2 dt, IAE = int |theta1| dt;
# chattering: the torque's total variation per second; the paper's km, k1(0) multiply sqrt(|sigma|)
# with sigma in rad/s and give an acceleration (tau = Theta u)
STEP1_UNITS = {"I": "kg m^2", "i2": "kg m^2", "m0": "kg m", "g": "m/s^2", "Theta": "kg m^2", "Upsilon": "N m"}
STEP8_CHECK_UNITS = {
    "balanced": "rad",
    "settling_time": "s",
    "ise": "rad^2 s",
    "iae": "rad s",
    "chattering": "N m/s",
    "saturated_fraction": "1",
}


def _numbers(values: dict[str, Any]) -> set[str]:
    return {k for k, v in values.items() if isinstance(v, int | float) and not isinstance(v, bool)}


def test_every_figure_of_a_readout_and_a_try_comes_with_its_unit(client: TestClient) -> None:
    """Step 1's readout and step 8's checks, values and tries name each figure's unit (issue 30:
    the wizard's criteria were shown without units)."""
    sid = session(client)
    one = wiz(client, sid, method="PUT")["readout"]
    assert STEP1_UNITS.items() <= one["units"].items()
    assert _numbers(one["values"]) <= set(one["units"]), one["units"]
    walk_to_4(client, sid)
    for _ in range(4):
        view = wiz(client, sid, "next")
    assert view["current"] == 8
    view = wiz(client, sid, "trial")
    ro = view["readout"]
    assert STEP8_CHECK_UNITS.items() <= ro["units"].items()
    assert set(ro["values"]["checks"]) - {"diverged"} <= set(ro["units"])  # a flag has none
    assert ro["units"]["km"] == "1/s^2 per sqrt(rad)"
    last = view["tries"][-1]
    assert last["units"][A + "km"] == "1/s^2 per sqrt(rad)"
    for key in ("settling_time", "ise", "iae", "chattering"):
        assert last["units"][key] == STEP8_CHECK_UNITS[key]
    assert _numbers(last["metrics"]) - {"samples", "seeds"} <= set(last["units"]), last["units"]
    assert last["readout"]["units"] == ro["units"]  # the trial's verdict is that try's


def test_evaluate_needs_a_run_and_unknown_wizard_is_409(client: TestClient) -> None:
    sid = session(client)
    assert client.post(f"/api/sessions/{sid}/wizard/next").status_code == 409
    walk_to_4(client, sid)
    r = client.post(f"/api/sessions/{sid}/wizard/evaluate", json={})
    assert r.status_code == 409 and "judges a run" in r.json()["detail"]
    assert client.delete(f"/api/sessions/{sid}/wizard").status_code == 204
    assert wiz(client, sid, method="GET")["active"] is False


def test_save_validates_the_name_and_writes_a_loadable_preset(client: TestClient, _presets: Path) -> None:
    sid = session(client)
    walk_to_4(client, sid)
    wiz(client, sid, "choose", values={A + "Theta": 0.3})
    url = f"/api/sessions/{sid}/wizard/save"
    for bad in ("Bad_Name", "-lead", "", "a" * 42, "x/../y"):
        r = client.post(url, json={"name": bad})
        assert r.status_code == 422, bad
        assert r.json()["detail"][0]["loc"] == ["body", "name"]
    r = client.post(url, json={"name": "exp1-astw"})
    assert r.status_code == 422 and "paper" in r.json()["detail"][0]["msg"]
    assert client.post(url, json={"nam": "x"}).status_code == 422
    repo_presets = sorted(p.name for p in presets_dir().iterdir())
    r = client.post(url, json={"name": "my-tuned", "title": "Mine"})
    assert r.status_code == 201, r.text
    assert (_presets / "my-tuned.toml").exists()
    assert sorted(p.name for p in presets_dir().iterdir()) == repo_presets  # nothing written into the repository
    p = load_preset("my-tuned")
    assert p.title == "Mine"
    assert p.overrides[A + "Theta"] == 0.3 and p.overrides[A + "km"] == 1.0
    assert "my-tuned" in [x["name"] for x in client.get("/api/presets").json()]
    r = client.post(url, json={"name": "my-tuned"})
    assert r.status_code == 422 and "overwrite" in r.json()["detail"][0]["msg"]
    assert client.post(url, json={"name": "my-tuned", "overwrite": True}).status_code == 201
    assert client.post(url, json={"name": "exp1-astw", "overwrite": True}).status_code == 422
    ex = client.get(f"/api/sessions/{sid}/wizard/export", params={"name": "mine"})
    assert ex.status_code == 200 and 'filename="mine.toml"' in ex.headers["content-disposition"]
    assert '"controller.astw.Theta" = 0.3' in ex.text
    assert client.get(f"/api/sessions/{sid}/wizard/export", params={"name": "Bad!"}).status_code == 422


def test_tune_for_me_runs_in_the_background_with_progress(client: TestClient) -> None:
    sid = session(client, start=True)
    assert client.get(f"/api/sessions/{sid}/tune").json()["state"] == "idle"
    assert client.post(f"/api/sessions/{sid}/tune", json={"budget": "huge"}).status_code == 422
    r = client.post(f"/api/sessions/{sid}/tune", json={"budget": "quick", "seed": 0})
    assert r.status_code == 202 and r.json()["state"] == "running"
    assert client.post(f"/api/sessions/{sid}/tune", json={}).status_code == 409  # one at a time
    seen: list[float] = []
    live_t: list[float] = []  # the live run's simulated time (s) while the tuner runs

    def finished() -> bool:
        job = client.get(f"/api/sessions/{sid}/tune").json()
        seen.append(float(job["progress"]["fraction"]))
        if job["state"] == "running":
            live_t.append(float(client.get(f"/api/sessions/{sid}").json()["t"]))
        return job["state"] != "running"

    assert wait_for(finished, timeout=90, interval=0.05)  # (the test's own limit: 120 s)
    job = client.get(f"/api/sessions/{sid}/tune").json()
    assert job["state"] == "done", job["error"]
    assert job["updates"] > 8 and any(0 < f < 1 for f in seen)
    res = job["result"]
    assert set(res["tuned"]) == set(T.TUNED_KEYS)
    assert res["satisfactory"] is True and "[set]" in res["preset_toml"]
    # the live run went on all along the tuning (in each half of it), not only before or after
    half = len(live_t) // 2
    assert half >= 2 and live_t[half] > live_t[0] and live_t[-1] > live_t[half], live_t


def test_a_new_session_of_a_deleted_one_s_id_starts_afresh(client: TestClient) -> None:
    sid = session(client, id="again")
    wiz(client, sid, method="PUT")
    wiz(client, sid, "next")
    assert client.delete(f"/api/sessions/{sid}").status_code == 204
    assert client.get(f"/api/sessions/{sid}/wizard").status_code == 404
    assert session(client, id="again") == sid
    assert wiz(client, sid, method="GET")["active"] is False


def test_tune_can_be_cancelled(client: TestClient) -> None:
    sid = session(client)
    assert client.delete(f"/api/sessions/{sid}/tune").status_code == 409  # nothing to cancel
    assert client.post(f"/api/sessions/{sid}/tune", json={"budget": "full"}).status_code == 202
    assert wait_for(lambda: client.get(f"/api/sessions/{sid}/tune").json()["updates"] > 0, timeout=20)
    assert client.delete(f"/api/sessions/{sid}/tune").status_code == 200
    assert wait_for(lambda: client.get(f"/api/sessions/{sid}/tune").json()["state"] != "running", timeout=20)
    job = client.get(f"/api/sessions/{sid}/tune").json()
    assert job["state"] == "cancelled" and job["result"] is None and "cancelled at step" in job["error"]


def test_a_run_longer_than_the_memory_window_is_judged_whole(make_client: Any, tmp_path: Path) -> None:
    """With a 0.5 s in-memory window, step 4 judges the whole 12 s run (the rows that left memory
    from the run library): the metrics of a headless run of the same configuration, the first
    angle theta1(0), not the window's; beyond the session's log budget a clear 409."""
    from sim_core import Simulation

    from .helpers import manager_of

    for budget in (None, 300_000):  # 2,000 rows x 232 B = 464 kB
        extra = {} if budget is None else {"session_log_budget": budget}
        client = make_client(
            runlib_path=str(tmp_path / f"runs{budget}.sqlite"), log_window=0.5, runlib_checkpoint=1e-6, **extra
        )
        sid = session(client)
        walk_to_4(client, sid)
        run(client, sid, 2000)  # 12 s at 6 ms
        assert manager_of(client).get(sid).sim.log_start > 0  # the window dropped the first rows
        r = client.post(f"/api/sessions/{sid}/wizard/evaluate", json={})
        if budget is not None:
            assert r.status_code == 409 and "log budget" in r.json()["detail"]
            continue
        metrics = r.json()["tries"][-1]["metrics"]
        cfg = client.get(f"/api/sessions/{sid}/config").json()["config"]
        headless = Simulation(cfg)
        headless.step(2000)
        expected = T.run_metrics(headless.log, headless.dt, headless.config)
        assert metrics["samples"] == 2000 == expected["samples"]
        assert metrics["theta1_0"] == pytest.approx(cfg["init.theta1"]) == pytest.approx(expected["theta1_0"])
        assert metrics["ise"] == pytest.approx(expected["ise"], rel=1e-12)

"""``POST /api/compare``: headless runs of several controllers on one scenario and push."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient

from server.api.compare import MAX_POINTS, decimate
from sim_core import Simulation
from sim_core import metrics as M
from sim_core.config.presets import load_preset
from sim_core.config.readings import DEFAULT_READING, reading_overrides

from .helpers import LiveServer

PRESET = "sim-s1-case1"
PUSH = {"t": 2.0, "force": 6.0, "duration": 0.03}


def _headless_metrics(
    preset: str, controller: str, duration: float, push: dict[str, float], reading: str = DEFAULT_READING
) -> dict[str, Any]:
    cfg = {
        **load_preset(preset).overrides,
        **reading_overrides(reading, preset),
        "controller.name": controller,
        "push.t": push["t"],
        "push.force": push["force"],
        "push.duration": push["duration"],
    }
    sim = Simulation(cfg, preset=preset)
    sim.run(duration)
    return M.compute(sim.log, sim.dt)


def _close(a: Any, b: Any) -> bool:
    if isinstance(b, float) and not math.isfinite(b):
        return a is None
    if isinstance(b, float):
        return isinstance(a, float) and a == pytest.approx(b, rel=1e-12, abs=1e-15)
    return bool(a == b)


def test_metrics_equal_an_independent_headless_run(client: TestClient) -> None:
    body = {"preset": PRESET, "controllers": ["smc", "astw"], "duration": 8.0, "push": PUSH}
    r = client.post("/api/compare", json=body)
    assert r.status_code == 200, r.text
    out = r.json()
    assert [run["controller"] for run in out["runs"]] == ["smc", "astw"]
    for run in out["runs"]:
        ref = _headless_metrics(PRESET, run["controller"], 8.0, PUSH)
        assert set(run["metrics"]) == set(ref)
        for key, value in ref.items():
            assert _close(run["metrics"][key], value), (run["controller"], key, run["metrics"][key], value)
        trace = run["trace"]
        assert run["samples"] > MAX_POINTS  # so it was decimated
        assert all(len(trace[k]) == len(trace["t"]) <= MAX_POINTS for k in trace)
        # min/max preserving: the peak |tau| of the trace is the metric's
        assert max(abs(v) for v in trace["tau"]) == pytest.approx(ref["peak_tau"], rel=1e-12)
        assert abs(trace["t"][-1] - ref["t1"]) <= 1.01 * run["dt"]
    # the two controllers really differ
    assert out["runs"][0]["metrics"]["ise"] != out["runs"][1]["metrics"]["ise"]


def test_decimate_keeps_extremes_and_order() -> None:
    t = np.arange(10_000) * 0.001
    y = np.sin(t * 7.0)
    y[4321] = 5.0
    y[777] = -4.0
    out = decimate(t, {"y": y}, max_points=101)
    assert len(out["t"]) <= 101 and len(out["y"]) == len(out["t"])
    assert max(out["y"]) == 5.0 and min(out["y"]) == -4.0
    assert all(a <= b for a, b in zip(out["t"], out["t"][1:], strict=False))
    small = decimate(t[:50], {"y": y[:50]}, max_points=101)
    assert small["y"] == y[:50].tolist()


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"preset": PRESET, "controllers": ["smc", "nope"]}, "controllers"),
        ({"preset": PRESET, "controllers": ["smc"] * 2}, "controllers"),
        ({"preset": PRESET, "controllers": ["smc", "stw", "rise", "astw", "lqr", "none", "smc"]}, "controllers"),
        ({"preset": PRESET, "controllers": []}, "controllers"),
        ({"preset": PRESET, "controllers": ["smc"], "duration": 121}, "duration"),
        ({"preset": PRESET, "controllers": ["smc"], "duration": -1}, "duration"),
        ({"preset": "no-such", "controllers": ["smc"]}, "preset"),
        ({"controllers": ["smc"]}, "preset"),
        ({"preset": PRESET, "controllers": ["smc"], "push": {"t": 1, "force": 1e6}}, "force"),
        ({"preset": PRESET, "controllers": ["smc"], "params": {"plant.nope": 1}}, "plant.nope"),
        ({"preset": PRESET, "controllers": ["smc"], "bogus": 1}, "bogus"),
    ],
)
def test_bad_input_is_4xx_naming_the_field(module_client: TestClient, body: dict[str, Any], field: str) -> None:
    r = module_client.post("/api/compare", json=body)
    assert 400 <= r.status_code < 500, r.text
    assert field in str(r.json()["detail"])


def test_a_reading_is_the_headless_run_under_that_reading(client: TestClient) -> None:
    body = {"preset": PRESET, "controllers": ["astw"], "duration": 4.0, "push": PUSH, "reading": "lab-choices"}
    r = client.post("/api/compare", json=body)
    assert r.status_code == 200, r.text
    got = r.json()["runs"][0]["metrics"]
    ref = _headless_metrics(PRESET, "astw", 4.0, PUSH, reading="lab-choices")
    assert all(_close(got[k], v) for k, v in ref.items())
    if DEFAULT_READING != "lab-choices":  # the reading changes the plant, so the numbers differ
        assert got["ise"] != _headless_metrics(PRESET, "astw", 4.0, PUSH)["ise"]
    bad = client.post("/api/compare", json={**body, "reading": "nope"})
    assert bad.status_code == 422 and "reading" in str(bad.json()["detail"])
    both = client.post("/api/compare", json={"session": "default", "controllers": ["smc"], "reading": "lab-choices"})
    assert both.status_code == 422 and "reading" in str(both.json()["detail"])


def test_unknown_session_is_404(client: TestClient) -> None:
    r = client.post("/api/compare", json={"session": "nobody", "controllers": ["smc"]})
    assert r.status_code == 404 and "nobody" in r.text


def test_from_a_session_uses_its_configuration(client: TestClient) -> None:
    client.patch("/api/sessions/default/params", json={"controller.smc.alpha1": 0.2}).raise_for_status()
    r = client.post("/api/compare", json={"session": "default", "controllers": ["smc"], "duration": 3.0})
    assert r.status_code == 200, r.text
    cfg = {
        **load_preset(PRESET).overrides,
        **reading_overrides(DEFAULT_READING, PRESET),
        "controller.name": "smc",
        "controller.smc.alpha1": 0.2,
    }
    sim = Simulation(cfg, preset=PRESET)
    sim.run(3.0)
    assert r.json()["runs"][0]["metrics"]["ise"] == pytest.approx(M.compute(sim.log, sim.dt)["ise"], rel=1e-12)


def test_a_live_session_keeps_running_during_a_compare(live_server: Callable[..., LiveServer]) -> None:
    srv = live_server()
    with httpx.Client(base_url=srv.http, timeout=30) as http:
        http.post("/api/sessions/default/control", json={"action": "start"}).raise_for_status()
        session = srv.manager.get("default")
        done = threading.Event()
        seen: list[float] = []  # the live session's simulated time (s), every 20 ms of the compare

        def watch() -> None:
            while not done.is_set():
                seen.append(session.sim.t)
                time.sleep(0.02)

        watcher = threading.Thread(target=watch)
        watcher.start()
        r = http.post(
            "/api/compare", json={"session": "default", "controllers": ["smc", "stw", "rise", "astw"], "duration": 30}
        )
        done.set()
        watcher.join()
        assert r.status_code == 200, r.text
        assert len(r.json()["runs"]) == 4
        # the live session advanced all along the compare (in each half of it), not only before
        # or after it (its real-time factor under load: ./lab bench loop's compare phase)
        half = len(seen) // 2
        assert half >= 2 and seen[half] > seen[0] and seen[-1] > seen[half], seen
        health = http.get("/api/health")
        assert health.status_code == 200


def test_ghosts_set_read_and_clear(client: TestClient) -> None:
    r = client.post("/api/compare", json={"preset": PRESET, "controllers": ["smc", "stw"], "duration": 2.0})
    rid = r.json()["id"]
    assert client.get("/api/sessions/default/ghosts").json()["result"] is None
    g = client.post("/api/sessions/default/ghosts", json={"result": rid})
    assert g.status_code == 200, g.text
    assert g.json()["result"] == rid and g.json()["controllers"] == ["smc", "stw"]
    assert g.json()["duration"] == 2.0
    assert client.get("/api/sessions/default/ghosts").json()["result"] == rid
    bad = client.post("/api/sessions/default/ghosts", json={"result": "c999999"})
    assert bad.status_code == 404 and "c999999" in bad.text
    assert client.post("/api/sessions/nobody/ghosts", json={"result": rid}).status_code == 404
    assert client.delete("/api/sessions/default/ghosts").json()["result"] is None
    assert client.get("/api/sessions/default/ghosts").json()["result"] is None


@pytest.mark.parametrize(
    ("preset", "system", "q1", "ise", "iae"),
    [
        ("tora-rtac", "tora", {"name": "x", "unit": "m"}, "m^2 s", "m s"),  # the issue: the cart's x in m
        ("acrobot-spong", "acrobot", {"name": "q1", "unit": "rad"}, "rad^2 s", "rad s"),
        (PRESET, "iwip", {"name": "theta1", "unit": "rad"}, "rad^2 s", "rad s"),  # the IWIP's unchanged
    ],
)
def test_the_answer_names_the_system_s_coordinates_and_metric_units(
    module_client: TestClient, preset: str, system: str, q1: dict[str, str], ise: str, iae: str
) -> None:
    """ISE = integral of q1^2 dt and IAE of |q1| dt (51)-(52): in q1's unit squared times s, q1's times s;
    the page labels the compare panel with these (web/js/compare.js)."""
    r = module_client.post("/api/compare", json={"preset": preset, "controllers": ["astw"], "duration": 1.0})
    assert r.status_code == 200, r.text
    frame = r.json()["system"]
    assert frame["name"] == system
    assert {k: frame["coordinates"][0][k] for k in ("name", "unit")} == q1
    assert frame["coordinates"][1]["unit"] == "rad"  # q2: the TORA's rotor, the Acrobot's elbow, the wheel
    units = frame["metric_units"]
    assert (units["ise"], units["iae"]) == (ise, iae)
    assert units["max_abs_theta1"] == units["final_theta1"] == q1["unit"]
    assert (units["settling_time"], units["peak_tau"], units["chattering"]) == ("s", "N m", "N m/s")
    systems = {s["name"]: s for s in module_client.get("/api/systems").json()}
    assert systems[system]["coordinates"] == frame["coordinates"]  # one source: the system's module

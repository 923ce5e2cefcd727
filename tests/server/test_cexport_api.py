"""Software in the loop and Download C through the API."""

from __future__ import annotations

import io
import zipfile

import numpy as np
from fastapi.testclient import TestClient

from server.sessions.session import Session
from sim_core import Simulation
from sim_core import metrics as M
from sim_core.codegen.export import DOUBLE_RTOL, relative_errors
from sim_core.engine import layout as Lo

from .helpers import manager_of, wait_for

PRESET = "exp2-astw"  # testbed: sensors with noise, 12 V motor saturating, push at 20 s


def make_session(client: TestClient, backend: str) -> str:
    body = {"id": f"sil-{backend}", "preset": PRESET, "params": {"controller.backend": backend}}
    r = client.post("/api/sessions", json=body)
    assert r.status_code == 201, r.text
    return str(r.json()["id"])


def test_live_c_backend_runs_the_kernels_experiment(client: TestClient) -> None:
    """Two live sessions of the same preset, one per backend, over the preset's 30 s."""
    runs = {}
    n_total = round(30.0 / 0.006)
    for backend in ("kernel", "c"):
        sid = make_session(client, backend)
        session = manager_of(client).get(sid)
        assert session.sim.config["controller.backend"] == backend
        # a stretch in the paced real-time loop, then the rest stepped
        assert client.post(f"/api/sessions/{sid}/control", json={"action": "start", "speed": 10.0}).status_code == 200

        def past_200(s: Session = session) -> bool:
            return s.sim.k > 200

        assert wait_for(past_200)
        assert client.post(f"/api/sessions/{sid}/control", json={"action": "pause"}).status_code == 200
        r = client.post(f"/api/sessions/{sid}/control", json={"action": "step", "steps": n_total - session.sim.k})
        assert r.status_code == 200, r.text
        runs[backend] = session.sim.log.copy()
        assert runs[backend].shape[0] == n_total
        # the CSV export is that run's
        assert client.get(f"/api/sessions/{sid}/export.csv").text.count("\n") == n_total + 1
    live, twin = runs["c"], runs["kernel"]
    meas = slice(Lo.L_M_TH1, Lo.L_M_TH2D + 1)
    np.testing.assert_array_equal(live[:, meas], twin[:, meas])  # the same measurements ...
    assert relative_errors(live[:, Lo.L_VOLT], twin[:, Lo.L_VOLT]).max() <= DOUBLE_RTOL  # ... the same commands
    m_live, m_twin = M.compute(live, 0.006), M.compute(twin, 0.006)
    assert set(m_live) == set(m_twin)
    for key, value in m_twin.items():
        if isinstance(value, float):
            assert abs(m_live[key] - value) <= 1e-6 * abs(value), key
        else:
            assert m_live[key] == value, key
    # and it is the experiment a headless kernel run of the session's configuration gives
    cfg = {**manager_of(client).get("sil-c").sim.config, "controller.backend": "kernel"}
    headless = Simulation(cfg)
    headless.run(30.0)
    np.testing.assert_array_equal(headless.log[:, Lo.L_VOLT], twin[:, Lo.L_VOLT])


def test_download_c_has_the_live_gains_and_is_verified(client: TestClient) -> None:
    sid = make_session(client, "kernel")
    client.post(f"/api/sessions/{sid}/control", json={"action": "step", "steps": 50})
    assert client.patch(f"/api/sessions/{sid}/params", json={"controller.astw.mu": 0.25}).status_code == 200
    r = client.get(f"/api/sessions/{sid}/export-c.zip")
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "application/zip" and r.headers["x-iwip-verified"] == "1"
    assert float(r.headers["x-iwip-max-rel-error"]) <= DOUBLE_RTOL
    zf = zipfile.ZipFile(io.BytesIO(r.content))
    names = set(zf.namelist())
    for f in ("iwip_controller.h", "iwip_controller.c", "test_vectors.csv", "iwip_example.ino", "README.md"):
        assert f"iwip_controller/{f}" in names
    source = zf.read("iwip_controller/iwip_controller.c").decode()
    assert "c->gains.mu = 0.25;" in source  # the gain as it is now, not the preset's 0.3382
    assert f"session {sid}" in zf.read("iwip_controller/iwip_controller.h").decode()


def test_download_c_bad_input(client: TestClient) -> None:
    sid = make_session(client, "kernel")
    assert client.get(f"/api/sessions/{sid}/export-c.zip?real=half").status_code == 422
    assert client.patch(f"/api/sessions/{sid}/params", json={"controller.name": "none"}).status_code == 200
    r = client.get(f"/api/sessions/{sid}/export-c.zip")
    assert r.status_code == 422 and "controller.name" in r.text
    assert client.get("/api/sessions/nope/export-c.zip").status_code == 404
    # backend c refuses a law it cannot export; the session is untouched
    r = client.patch(f"/api/sessions/{sid}/params", json={"controller.backend": "c"})
    assert r.status_code == 422 and "controller.backend" in r.text


def test_download_c_of_a_tora_and_an_acrobot_session(client: TestClient) -> None:
    """Issue 27: the TORA's and the Acrobot's controllers download verified, with their live gains."""
    for system, preset in (("tora", "tora-rtac"), ("acrobot", "acrobot-spong")):
        r = client.post("/api/sessions", json={"id": f"c-{system}", "preset": preset})
        assert r.status_code == 201, r.text
        sid = r.json()["id"]
        client.post(f"/api/sessions/{sid}/control", json={"action": "step", "steps": 50})
        assert client.patch(f"/api/sessions/{sid}/params", json={"controller.astw.mu": 0.002}).status_code == 200
        r = client.get(f"/api/sessions/{sid}/export-c.zip")
        assert r.status_code == 200, r.text
        assert r.headers["x-iwip-verified"] == "1" and float(r.headers["x-iwip-max-rel-error"]) <= DOUBLE_RTOL
        assert f'filename="iwip-{system}-astw-double.zip"' in r.headers["content-disposition"]
        zf = zipfile.ZipFile(io.BytesIO(r.content))
        source = zf.read("iwip_controller/iwip_controller.c").decode()
        assert f"iwip_{system}_sigma_of" in source and "c->gains.mu = 0.002;" in source
        header = zf.read("iwip_controller/test_vectors.csv").decode().splitlines()[0]
        assert header == "t,q1,q1_dot,q2,q2_dot,command"

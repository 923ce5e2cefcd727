"""A diverging session pauses itself with the reason and time; the others run on untouched."""

from __future__ import annotations

from fastapi.testclient import TestClient

from .helpers import headless, manager_of, same, wait_for


def test_divergence_pauses_one_session_and_not_another_and_reset_recovers(client: TestClient) -> None:
    client.post("/api/sessions", json={"id": "falls", "start": True, "speed": 4.0})
    client.post("/api/sessions", json={"id": "stands", "start": True, "speed": 4.0})
    manager = manager_of(client)
    r = client.patch("/api/sessions/falls/params", json={"controller.name": "none", "sim.theta1_limit": 2.0})
    assert r.status_code == 200
    assert wait_for(lambda: manager.get("falls").state == "diverged", timeout=10)

    info = client.get("/api/sessions/falls").json()
    assert info["state"] == "diverged"
    assert "theta1" in info["reason"] and info["diverged_t"] is not None and info["diverged_t"] > 0
    assert f"{info['diverged_t']:.4f}" in info["reason"]
    assert info["t"] == info["diverged_t"]
    step_then = info["step"]
    t_stands = client.get("/api/sessions/stands").json()["t"]
    assert wait_for(lambda: manager.get("stands").sim.t > t_stands + 0.2)  # many ticks later ...
    assert client.get("/api/sessions/falls").json()["step"] == step_then  # ... still where it stopped
    stands = client.get("/api/sessions/stands").json()
    assert stands["state"] == "running" and stands["t"] > t_stands and stands["reason"] is None

    # The diverged run is the headless run of the same change, up to the diverging step.
    falls = manager.get("falls")
    change_step = falls.sim.events[0].step
    twin = headless()
    twin.step(change_step)
    twin.set({"controller.name": "none", "sim.theta1_limit": 2.0})
    twin.step(100_000)
    assert twin.diverged and twin.k == falls.sim.k and same(falls.sim.log, twin.log)

    # The other session's log is its own undisturbed run.
    client.post("/api/sessions/stands/control", json={"action": "pause"})
    stands_sim = manager.get("stands").sim
    twin2 = headless()
    twin2.step(stands_sim.k)
    assert same(stands_sim.log, twin2.log) and not stands_sim.diverged

    r = client.post("/api/sessions/falls/control", json={"action": "reset"})
    info = r.json()
    assert info["state"] == "paused" and info["t"] == 0.0 and info["reason"] is None and info["diverged_t"] is None
    assert client.post("/api/sessions/falls/control", json={"action": "step", "steps": 10}).json()["step"] == 10


def test_deleting_a_session_leaves_the_others_running(client: TestClient) -> None:
    client.post("/api/sessions", json={"id": "a", "start": True})
    client.post("/api/sessions", json={"id": "b", "start": True})
    manager = manager_of(client)
    assert wait_for(lambda: manager.get("b").sim.k > 0)
    assert client.delete("/api/sessions/a").status_code == 204
    k = manager.get("b").sim.k
    assert wait_for(lambda: manager.get("b").sim.k > k)
    assert manager.get("b").state == "running"

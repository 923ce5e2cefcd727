"""Push by mouse on the server: a drag on the 3D body becomes held-push events of the session
(force proportional to the drag, at the grabbed point), in order, ending at release; and the
button's push takes its height and duration."""

from __future__ import annotations

import asyncio
import math
from types import SimpleNamespace
from typing import Any

import pytest
from fastapi.testclient import TestClient

from server.sessions import perturb
from server.view3d.client import ClientScene
from server.view3d.geometry import Geometry
from server.view3d.motion import SceneInput
from server.view3d.scene import SceneManager
from sim_core import resolve
from sim_core.config.presets import load_preset

from .helpers import PRESET, manager_of
from .test_ghosts import FakeClient

CFG = resolve(load_preset(PRESET).overrides)


def drag(cb: Any, phase: str, start: tuple[float, float, float], end: tuple[float, float, float]) -> None:
    asyncio.run(cb(SimpleNamespace(phase=phase, start_position=start, end_position=end)))


def test_a_drag_on_the_body_holds_a_force_proportional_to_it_at_the_grabbed_point(client: TestClient) -> None:
    session = manager_of(client).get("default")

    def hold(sid: str, f: float, h: float) -> None:
        manager_of(client).get(sid).hold_push(f, h)

    controller = perturb.PerturbController(hold)
    scenes = SceneManager(lambda sid: SceneInput(0.0, 0.0, 0.0, 0.0, 0.0, CFG), on_drag=controller.drag)
    fake = FakeClient(5)
    view = ClientScene(fake, "default", on_drag=scenes.on_drag)  # type: ignore[arg-type]
    geom = Geometry.from_config(CFG)
    view.build(geom)
    body = fake.scene.nodes["/iwip/pendulum/body"]
    assert body.drag_callbacks, "the body is not draggable"
    cb = body.drag_callbacks[0]
    theta1 = 0.2  # drawn tilted: the grab height is measured along the body
    view.last = SimpleNamespace(theta1=theta1)  # type: ignore[assignment]
    r = 0.15
    grab = (r * math.sin(theta1), 0.0, geom.pivot_height + r * math.cos(theta1))
    drag(cb, "start", grab, grab)
    for dx in (0.01, 0.04):
        drag(cb, "update", grab, (grab[0] + dx, grab[1], grab[2] + 0.3))  # vertical motion: no force
        assert controller.flush()
    drag(cb, "end", grab, (grab[0] + 0.04, grab[1], grab[2]))
    assert controller.flush()
    held = [e for e in session.sim.events if "perturb.force" in e.changes]
    k = perturb.drag_gain(geom)
    assert k == pytest.approx(perturb.DRAG_TORQUES * abs(geom.torque_scale) / (geom.L1 * geom.reach))
    forces = [e.changes["perturb.force"] for e in held]
    assert forces == [pytest.approx(round(k * 0.01, 2)), pytest.approx(round(k * 0.04, 2)), 0.0]
    assert all(e.changes["perturb.height"] == pytest.approx(r, abs=1e-3) for e in held)
    assert all(e.kind == "push" for e in held)
    assert session.sim.config["perturb.force"] == 0.0  # released


def test_the_held_force_is_drawn_as_an_arrow_with_its_value_in_newtons() -> None:
    fake = FakeClient(6)
    geom = Geometry.from_config(CFG)
    perturb.draw(fake, geom, 0.0, {"perturb.force": 3.456, "perturb.height": 0.2})
    label = fake.scene.nodes["/perturb/label"]
    assert label.text == "+3.5 N" and label.visible
    start, end = fake.scene.nodes["/perturb/arrow"].points[0]
    assert start[2] == pytest.approx(geom.pivot_height + 0.2)  # at the grabbed point
    assert end[0] - start[0] == pytest.approx(3.456 / perturb.drag_gain(geom), rel=1e-6)  # as long as the drag
    perturb.draw(fake, geom, 0.0, {"perturb.force": 0.0, "perturb.height": 0.2})
    assert not label.visible
    perturb.forget(6)


def test_the_button_push_takes_height_and_duration(client: TestClient) -> None:
    r = client.post("/api/sessions/default/disturbance", json={"force": 4.0, "height": 0.12, "duration": 0.05})
    assert r.status_code == 200, r.text
    assert r.json()["changes"] == {"push.t": 0.0, "push.force": 4.0, "push.duration": 0.05, "push.height": 0.12}
    bad = client.post("/api/sessions/default/disturbance", json={"height": -1.0})
    assert bad.status_code == 422 and "height" in bad.text
    assert manager_of(client).get("default").sim.config["push.height"] == 0.12


def _spec_gain(preset: str) -> float:
    """The stated scale (server/sessions/perturb.py), N/m, from the preset's own numbers."""
    p = {
        k.split(".", 1)[1]: float(v)
        for k, v in load_preset(preset).overrides.items()
        if k.count(".") == 1 and k.split(".")[0] in ("tora", "acrobot")
    }
    if preset == "tora-rtac":  # the held force moves the cart's rest point F/k by half the drag
        return 0.5 * p["k"]
    gravity = (p["m1"] * p["lc1"] + p["m2"] * (p["l1"] + p["lc2"])) * p["g"]  # lying flat, N m
    return 0.5 * gravity / (p["l1"] * (p["l1"] + p["l2"]))  # a drag of l1 + l2 at the elbow: half of it


@pytest.mark.parametrize(
    ("preset", "node"), [("tora-rtac", "/tora/cart/body"), ("acrobot-spong", "/acrobot/link1/bar")]
)
def test_a_drag_on_the_tora_or_the_acrobot_pushes_at_its_own_scale(client: TestClient, preset: str, node: str) -> None:
    made = client.post("/api/sessions", json={"preset": preset})
    assert made.status_code == 201, made.text
    sid = made.json()["id"]
    session = manager_of(client).get(sid)

    def hold(s: str, f: float, h: float) -> None:
        manager_of(client).get(s).hold_push(f, h)

    controller = perturb.PerturbController(hold)
    cfg = resolve(load_preset(preset).overrides)
    scenes = SceneManager(lambda s: SceneInput(0.0, 0.0, 0.0, 0.0, 0.0, cfg), on_drag=controller.drag)
    fake = FakeClient(7)
    view = ClientScene(fake, sid, on_drag=scenes.on_drag)  # type: ignore[arg-type]
    view.build(Geometry.from_config(cfg))
    cb = fake.scene.nodes[node].drag_callbacks[0]
    grab = (0.0, 0.0, 1.0)
    drag(cb, "start", grab, grab)
    drag(cb, "update", grab, (0.05, 0.0, 1.0))  # 5 cm to the right
    assert controller.flush()
    held = [e.changes["perturb.force"] for e in session.sim.events if "perturb.force" in e.changes]
    assert held == [pytest.approx(round(_spec_gain(preset) * 0.05, 2))]

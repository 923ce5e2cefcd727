"""The 3D scene's logic without a browser: geometry, the swinging mass, the wheel, the
torque arrow, and the proxy that ties each viser client to its session."""

from __future__ import annotations

import itertools
import math
import time
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings
from server.view3d.geometry import Geometry, torque_arc
from server.view3d.motion import PHI_RAISED, WHEEL_SPEED_CAP, SceneInput, Track
from sim_core import resolve
from sim_core.config.presets import load_preset

HZ = 60.0


def config(**overrides: Any) -> dict[str, Any]:
    return resolve(load_preset("sim-s1-case1").overrides, overrides)


def test_geometry_is_the_plant_s() -> None:
    """Sizes come from the plant's parameters; the pendulum clears the floor hanging down."""
    for cfg in (config(), resolve(load_preset("exp1-astw").overrides)):
        g = Geometry.from_config(cfg)
        assert g.L1 == cfg["plant.L1"] and g.r_outer == cfg["plant.wheel_r_outer"]
        assert g.r_inner == cfg["plant.wheel_r_inner"] and g.wheel_width == cfg["plant.wheel_width"]
        assert g.push_height == cfg["push.height"]
        assert g.pivot_height > g.L1 + g.r_outer and g.pivot_height > -g.body_bottom
        pos, look = g.camera()
        assert pos[1] < 0 < look[2] < g.hammer_z  # in front of the wheel's face, looking at the testbed
    big, small = Geometry.from_config(config()), Geometry.from_config(resolve(load_preset("exp1-astw").overrides))
    assert big.r_outer > small.r_outer and big.reach > small.reach


def run_track(track: Track, cfg_of_t: Any, t_end: float, theta1: float = 0.0) -> list[tuple[float, Any]]:
    """Feed a track states at 60 Hz of wall time (simulation at 1x) and collect its poses."""
    geom = Geometry.from_config(config())
    poses = []
    for k in range(int(t_end * HZ) + 1):
        now = k / HZ
        track.observe(now, SceneInput(now, theta1, 0.0, 0.0, 0.0, cfg_of_t(now)))
        poses.append((now, track.pose(now, geom)))
    return poses


def test_the_mass_swings_in_hits_at_the_push_and_swings_back() -> None:
    """Drawn ``delay`` s late, the mass leaves its raised position as the push is requested,
    touches the body at the push's start (with the force arrow), then goes back up."""
    delay = 0.25
    t_push = 1.0
    base, pushed = config(), config(**{"push.t": t_push, "push.force": 8.0})
    track = Track(delay, swing_in=delay)
    poses = run_track(track, lambda now: pushed if now >= t_push else base, 4.0)
    geom = Geometry.from_config(base)
    contact = Track.contact_angle(geom, 0.0, -1.0)
    raised = -PHI_RAISED  # a positive push comes from -x
    assert contact == pytest.approx(0.0, abs=1e-9)  # upright body: the rod hangs straight
    by_time = dict(poses)

    def at(now: float) -> Any:
        return by_time[min(by_time, key=lambda w: abs(w - now))]

    assert at(0.9).hammer_phi == pytest.approx(raised) and at(0.9).push_force == 0.0
    swing = [p.hammer_phi for w, p in poses if t_push < w < t_push + delay - 1e-9]
    assert len(swing) >= 0.9 * delay * HZ, "the swing-in is drawn over the delay"
    assert all(raised < a < contact for a in swing[1:]), "the mass moves between raised and contact"
    assert all(b >= a for a, b in itertools.pairwise(swing)), "it swings in one way"
    hit = at(t_push + delay + 0.02)  # displayed time just after the push began
    assert hit.hammer_phi == pytest.approx(contact) and hit.push_force == 8.0
    assert at(t_push + delay + 0.12 + 1.2 + 0.1).hammer_phi == pytest.approx(raised)
    assert at(3.9).push_force == 0.0


def test_a_negative_push_comes_from_the_other_side() -> None:
    pushed = config(**{"push.t": 0.5, "push.force": -5.0})
    poses = run_track(Track(0.25, swing_in=0.25), lambda now: pushed if now >= 0.5 else config(), 1.0)
    assert poses[-1][1].hammer_side == 1.0
    assert poses[-1][1].hammer_phi <= PHI_RAISED


def test_reset_forgets_the_pushes() -> None:
    track = Track(0.25, swing_in=0.25)
    pushed = config(**{"push.t": 0.2, "push.force": 8.0})
    run_track(track, lambda now: pushed if now >= 0.2 else config(), 1.0)
    assert track.pushes
    track.observe(1.1, SceneInput(0.0, 0.0, 0.0, 0.0, 0.0, config()))  # t went back: reset
    assert track.pushes == [] and len(track.samples) == 1


def test_fast_wheel_turns_the_right_way_at_a_visible_rate() -> None:
    """At 500 rad/s the marks would strobe at 60 Hz: they turn forward at the cap instead."""
    geom = Geometry.from_config(config())
    track = Track(0.0)
    shown = []
    for k in range(60):
        now = k / HZ
        track.observe(now, SceneInput(now, 0.0, 500.0 * now, 500.0, 0.0, config()))
        shown.append(track.pose(now, geom).wheel)
    steps = np.diff(shown)
    assert np.all(steps > 0) and np.all(steps <= WHEEL_SPEED_CAP + 1e-12)
    track2 = Track(0.0)  # slow wheels are drawn as they are
    for k in range(10):
        now = k / HZ
        track2.observe(now, SceneInput(now, 0.0, 2.0 * now, 2.0, 0.0, config()))
        pose = track2.pose(now, geom)
    assert pose.wheel == pytest.approx(2.0 * 9 / HZ)


def test_torque_arc_turns_with_the_torque_and_grows_with_it() -> None:
    geom = Geometry.from_config(config())
    assert torque_arc(0.0, geom).shape == (1, 2, 3)  # nothing drawn
    pos, neg = torque_arc(0.3, geom), torque_arc(-0.3, geom)
    assert pos[-3, 1, 0] > 0 > neg[-3, 1, 0]  # the arc's end: towards +x for a positive torque
    extents = []
    for tau in (0.05, 0.3, 3.0, 300.0):
        end = torque_arc(tau, geom)[-3, 1]
        extents.append(math.atan2(end[0], end[2]) % (2 * math.pi))
    assert extents == sorted(extents) and extents[-1] < 2 * math.pi


@pytest.mark.integration  # viser servers behind the proxy
def test_each_proxied_viewer_is_tied_to_its_session() -> None:
    """Two WebSockets through /viser/<id> become two viser clients showing their sessions."""
    settings = Settings(default_autostart=False, allowed_hosts=["testserver"], default_preset="sim-s1-case1")
    with TestClient(create_app(settings)) as client:
        ids = [client.post("/api/sessions", json={}).json()["id"] for _ in range(2)]
        page = client.get(f"/viser/{ids[0]}/", follow_redirects=False)
        assert page.status_code == 307 and "initialCameraPosition=" in page.headers["location"]
        html = client.get(page.headers["location"])
        assert html.status_code == 200 and "<html" in html.text.lower()
        scenes = client.app.state.scenes  # type: ignore[attr-defined]
        with (
            client.websocket_connect(f"/viser/{ids[0]}", subprotocols=["viser-v1.1.1"]) as ws0,
            client.websocket_connect(f"/viser/{ids[1]}", subprotocols=["viser-v1.1.1"]) as ws1,
        ):
            ws0.receive_bytes()  # viser's first messages come through the relay
            ws1.receive_bytes()
            deadline = time.monotonic() + 5
            while len(scenes.sessions_of_clients()) < 2 and time.monotonic() < deadline:
                time.sleep(0.01)
            assert sorted(scenes.sessions_of_clients().values()) == sorted(ids)


def test_the_scene_reads_a_session_s_state_and_sees_its_changes() -> None:
    """The reader follows the session: its state, and its configuration after a live change
    or a preset change (the geometry the clients are rebuilt with)."""
    from server.api.web_mount import make_reader

    settings = Settings(default_autostart=False, allowed_hosts=["testserver"], default_preset="sim-s1-case1")
    with TestClient(create_app(settings)) as client:
        manager = client.app.state.manager  # type: ignore[attr-defined]
        read = make_reader(manager)
        first = read("default")
        assert first is not None and first.t == 0.0 and first.theta1 == pytest.approx(math.pi / 2)
        assert first.config["push.height"] == 0.25
        assert client.patch("/api/sessions/default/params", json={"push.height": 0.1}).status_code == 200
        assert read("default").config["push.height"] == 0.1  # type: ignore[union-attr]
        client.post("/api/sessions/default/control", json={"action": "step", "steps": 50})
        moved = read("default")
        assert moved is not None and moved.t == pytest.approx(0.05) and moved.theta1 != first.theta1
        body = {"action": "reset", "preset": "exp1-astw", "reading": "lab-choices"}  # the testbed's own plant
        client.post("/api/sessions/default/control", json=body)
        testbed = read("default")
        assert testbed is not None and testbed.config["plant.L1"] == 0.18 and testbed.t == 0.0
        assert read("no-such-session") is None

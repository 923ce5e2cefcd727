"""Ghost lifetime and time (issue 11 item 6, issue 10 item 3): ghosts belong to the page that
asked for them, follow the live run's time (not the wall clock), end with their page and with
a preset change, and any page can turn them off.

The 3D side runs the scene manager's real frame code on fake viser clients (a recording
stand-in for viser's handles), with an injected clock; the API side runs under TestClient.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from server.view3d import ghosts
from server.view3d.client import ClientScene
from server.view3d.geometry import Geometry
from server.view3d.motion import SceneInput
from server.view3d.scene import SceneManager
from sim_core import resolve
from sim_core.config.presets import load_preset

from .helpers import PRESET, Clock

PAGE_A, PAGE_B = "pageAAAA01", "pageBBBB02"


# ------------------------------------------------------------------------------ fakes
class FakeHandle:
    """Any viser node handle: remembers what is set on it."""

    # set by the code under test on the nodes it uses (unset until then)
    text: str
    visible: bool
    points: Any
    position: tuple[float, float, float]

    def __init__(self, name: str) -> None:
        self.name = name
        self.removed = False
        self.wxyz = (1.0, 0.0, 0.0, 0.0)
        self.drag_callbacks: list[Any] = []
        self.kw: dict[str, Any] = {}

    def remove(self) -> None:
        self.removed = True

    def on_drag(self, fn: Any) -> Any:
        self.drag_callbacks.append(fn)
        return fn


class FakeScene:
    def __init__(self) -> None:
        self.nodes: dict[str, FakeHandle] = {}

    def __getattr__(self, kind: str) -> Any:
        if not kind.startswith("add_"):
            raise AttributeError(kind)

        def add(name: str, *args: Any, **kw: Any) -> FakeHandle:
            h = FakeHandle(name)
            h.position = kw.get("position", (0.0, 0.0, 0.0))
            h.kw = kw  # what it was made with (colour, opacity)
            self.nodes[name] = h
            return h

        return add

    def live(self, prefix: str) -> dict[str, FakeHandle]:
        return {n: h for n, h in self.nodes.items() if n.startswith(prefix) and not h.removed}


class FakeCamera:
    """A viser client's camera: its view as the browser reports it, where the server points it."""

    def __init__(self) -> None:
        self.fov = math.radians(75.0)  # viser's default vertical field of view
        self.aspect = 1.25  # width / height of the 3D pane
        self.position: tuple[float, float, float] | None = None
        self.look_at: tuple[float, float, float] | None = None


class FakeClient:
    def __init__(self, client_id: int) -> None:
        self.client_id = client_id
        self.scene = FakeScene()
        self.camera = FakeCamera()

    @contextmanager
    def atomic(self) -> Iterator[None]:
        yield


CFG = resolve(load_preset(PRESET).overrides)


class Live:
    """A session as the scene reads it: time t (s) and theta1, its preset."""

    def __init__(self) -> None:
        self.t = 0.0
        self.preset: str | None = PRESET

    def read(self, session: str) -> SceneInput | None:
        if session != "s1":
            return None
        return SceneInput(self.t, 0.0, 0.0, 0.0, 0.0, CFG, preset=self.preset)


def connect(scenes: SceneManager, client_id: int, session: str, page: str | None) -> FakeClient:
    """What the proxy and viser do for a new 3D view: the handshake, then the client."""
    scenes.expect(session, page)
    scenes._on_handshake(type("Conn", (), {"client_id": client_id})())
    client = FakeClient(client_id)
    scenes._on_connect(client)  # type: ignore[arg-type]
    return client


def ghost_angle(client: FakeClient) -> float | None:
    """theta1 (rad) of the first ghost drawn in ``client`` (None: no ghost)."""
    frames = [h for n, h in client.scene.live("/ghosts/").items() if n.count("/") == 3]
    if not frames:
        return None
    w, _, y, _ = frames[0].wxyz
    return 2 * math.atan2(y, w)


def reference(session: str = "s1", page: str | None = PAGE_A, preset: str | None = PRESET) -> ghosts.GhostSet:
    # a stored run whose theta1 = 0.1 t (rad) for 10 s
    tr = ghosts.trace("run-7", [0.0, 10.0], [0.0, 1.0], [0.0, 0.0])
    return ghosts.set_ghosts(session, [tr], kind="reference", source="r7", duration=10.0, page=page, preset=preset)


# ------------------------------------------------------------------------------ 3D side
def test_a_page_s_ghost_follows_the_live_run_s_time_and_pauses_with_it(clock: Clock) -> None:
    live = Live()
    scenes = SceneManager(live.read, delay=0.0)
    mine = connect(scenes, 1, "s1", PAGE_A)
    theirs = connect(scenes, 2, "s1", PAGE_B)
    reference()
    for t in (2.0, 5.0):
        live.t = t
        for _ in range(3):  # wall time passes, frames are drawn
            clock.now += 0.5
            scenes.frame(clock.now)
        assert ghost_angle(mine) == pytest.approx(0.1 * t, abs=1e-9)  # at the live time, not the wall clock's
    assert ghost_angle(theirs) is None  # another page's view does not draw it
    live.t = 5.0  # paused: the ghost does not move however long we wait
    before = ghost_angle(mine)
    clock.now += 30.0
    scenes.frame(clock.now)
    assert ghost_angle(mine) == before
    live.t = 50.0  # after the reference's end: its last pose
    scenes.frame(clock.now)
    assert ghost_angle(mine) == pytest.approx(1.0)
    st = ghosts.status("s1", PRESET)
    assert st["ghosts"][0]["page"] == PAGE_A and st["ghosts"][0]["t"] == 10.0 and st["ghosts"][0]["frames"] > 0


def test_compare_ghosts_loop_on_the_live_time(clock: Clock) -> None:
    result = {
        "id": "cx",
        "duration": 2.0,
        "runs": [
            {"controller": "smc", "trace": {"t": [0.0, 1.0, 2.0], "theta1": [0.0, 1.0, 0.0], "theta2": [0, 2, 4]}}
        ],
    }
    gs = ghosts.set_compare("s2", result, page=None, preset=PRESET)
    try:
        t, states = gs.at(2.5)  # live t = 2.5 s: 0.5 s into the second loop
        assert t == pytest.approx(0.5) and states == [(pytest.approx(0.5), pytest.approx(1.0))]
        assert gs.at(2.5) == gs.at(2.5)  # nothing but the live time moves it
    finally:
        assert ghosts.clear_ghosts("s2") == 1


def test_ghosts_end_with_their_page_but_survive_a_reload_gap(clock: Clock) -> None:
    live = Live()
    scenes = SceneManager(live.read, delay=0.0)
    mine = connect(scenes, 1, "s1", PAGE_A)
    reference()
    scenes.frame(clock.now)
    assert ghost_angle(mine) is not None
    scenes._on_disconnect(mine)  # type: ignore[arg-type]
    clock.now += ghosts.ORPHAN_GRACE / 2  # the 3D view is back within the grace (a hidden/reloaded view)
    again = connect(scenes, 3, "s1", PAGE_A)
    scenes.frame(clock.now)
    assert ghost_angle(again) is not None
    scenes._on_disconnect(again)  # type: ignore[arg-type]
    clock.now += ghosts.ORPHAN_GRACE + 1  # the page is gone
    assert ghosts.status("s1", PRESET)["ghosts"] == []
    # a page that never opens a 3D view: its ghosts end after the grace too
    reference(page=PAGE_B)
    clock.now += ghosts.ORPHAN_GRACE + 1
    assert ghosts.status("s1", PRESET)["ghosts"] == []


def test_ghosts_end_with_a_preset_change(clock: Clock) -> None:
    live = Live()
    scenes = SceneManager(live.read, delay=0.0)
    mine = connect(scenes, 1, "s1", PAGE_A)
    reference()
    scenes.frame(clock.now)
    assert ghost_angle(mine) is not None
    live.preset = "exp1-astw"
    scenes.frame(clock.now)
    assert ghost_angle(mine) is None and ghosts.sets_of("s1") == []


def test_page_less_ghosts_show_in_every_view_and_any_page_turns_all_off(clock: Clock) -> None:
    live = Live()
    scenes = SceneManager(live.read, delay=0.0)
    a, b = connect(scenes, 1, "s1", PAGE_A), connect(scenes, 2, "s1", PAGE_B)
    reference(page=None)
    reference(page=PAGE_A)
    scenes.frame(clock.now)
    assert len(a.scene.live("/ghosts/label")) == 2 and len(b.scene.live("/ghosts/label")) == 1
    assert ghosts.clear_ghosts("s1", page=PAGE_B, every_page=False) == 0  # B's own: none
    assert ghosts.clear_ghosts("s1") == 2  # "off" from any page: all of them
    scenes.frame(clock.now)
    assert a.scene.live("/ghosts/") == {} and b.scene.live("/ghosts/") == {}


def test_client_scene_keeps_its_page() -> None:
    view = ClientScene(FakeClient(9), "s1")  # type: ignore[arg-type]
    assert view.page is None


# ------------------------------------------------------------------------------ API side
def _compare(client: TestClient) -> str:
    r = client.post("/api/compare", json={"preset": PRESET, "controllers": ["smc"], "duration": 1.0})
    assert r.status_code == 200, r.text
    return str(r.json()["id"])


def test_api_pages_own_their_ghosts_and_delete_without_page_clears_all(client: TestClient) -> None:
    rid = _compare(client)
    base = "/api/sessions/default/ghosts"
    for page in (PAGE_A, PAGE_B):
        assert client.post(base, json={"result": rid, "page": page}).status_code == 200
    listed = client.get(base).json()
    assert sorted(g["page"] for g in listed["ghosts"]) == [PAGE_A, PAGE_B]
    assert listed["result"] == rid and listed["controllers"] == ["smc"]
    left = client.delete(f"{base}?page={PAGE_A}").json()
    assert [g["page"] for g in left["ghosts"]] == [PAGE_B]
    assert client.delete(base).json()["ghosts"] == []  # from any page: every ghost of the session


def test_api_ghosts_end_with_a_preset_change_but_not_with_a_reset(client: TestClient) -> None:
    rid = _compare(client)
    base = "/api/sessions/default/ghosts"
    assert client.post(base, json={"result": rid}).status_code == 200
    client.post("/api/sessions/default/control", json={"action": "reset"})
    assert len(client.get(base).json()["ghosts"]) == 1  # same scenario, time back to 0: they stay
    r = client.post("/api/sessions/default/control", json={"action": "reset", "preset": "exp1-astw"})
    assert r.status_code == 200, r.text
    assert client.get(base).json()["ghosts"] == []


def test_api_refuses_bad_ghost_requests(client: TestClient) -> None:
    base = "/api/sessions/default/ghosts"
    both = client.post(base, json={"result": "c1", "run": "r1"})
    assert both.status_code == 422 and "exactly one" in both.text
    assert client.post(base, json={}).status_code == 422
    assert client.post(base, json={"result": "c1", "page": "bad page!"}).status_code == 422
    assert client.delete(f"{base}?page=x").status_code == 422
    unknown = client.post(base, json={"run": "no-such-run", "page": PAGE_A})
    assert unknown.status_code in (404, 409) and unknown.json()["detail"]
    assert client.get(base).json()["ghosts"] == []


def test_the_proxy_ties_a_page_s_3d_view_to_its_page() -> None:
    from server.app import create_app

    from .helpers import lab_settings

    with TestClient(create_app(lab_settings())) as client:
        page = client.get(f"/viser/default/p/{PAGE_A}/", follow_redirects=False)
        assert page.status_code == 307 and page.headers["location"].startswith(f"/viser/default/p/{PAGE_A}/?")
        assert client.get("/viser/default/p/bad!/").status_code in (400, 404)
        scenes = client.app.state.scenes  # type: ignore[attr-defined]
        with client.websocket_connect(f"/viser/default/p/{PAGE_A}", subprotocols=["viser-v1.1.1"]) as ws:
            ws.receive_bytes()
            assert PAGE_A in scenes.pages_of_clients().values()


def test_a_stored_run_kept_as_reference_is_a_ghost_at_the_live_time(make_client: Any, tmp_path: Any) -> None:
    """The reference ghost shows the stored run's own theta1 at the live run's time."""
    from .helpers import headless, runs_of

    lab = make_client(runlib_path=str(tmp_path / "runs.sqlite"))
    assert lab.post("/api/sessions", json={"id": "ref"}).status_code == 201
    assert lab.post("/api/sessions/ref/control", json={"action": "step", "steps": 1500}).status_code == 200
    assert lab.post("/api/sessions/ref/control", json={"action": "reset"}).status_code == 200  # archives the run
    runs_of(lab).flush()
    run = next(r for r in lab.get("/api/runs").json() if r["session"] == "ref")
    r = lab.post("/api/sessions/ref/ghosts", json={"run": run["id"], "page": PAGE_A})
    assert r.status_code == 200, r.text
    (listed,) = r.json()["ghosts"]
    assert (listed["kind"], listed["source"], listed["page"]) == ("reference", run["id"], PAGE_A)
    twin = headless()
    twin.step(1500)
    (gs,) = ghosts.sets_of("ref")
    for k in (0, 400, 1499):
        t = k * twin.dt
        _, [(theta1, _)] = gs.at(t)
        assert theta1 == pytest.approx(twin.log[k, 1], abs=1e-12)  # the stored row at that time
    assert gs.at(99.0)[1] == gs.at(1499 * twin.dt)[1]  # past its end: its last pose
    assert lab.delete("/api/sessions/ref/ghosts").json()["ghosts"] == []


def test_a_session_keeps_at_most_max_sets_ghost_sets(clock: Clock) -> None:
    for i in range(ghosts.MAX_SETS + 5):
        reference(page=f"page{i:06d}")
    pages = [g.page for g in ghosts.sets_of("s1")]
    assert len(pages) == ghosts.MAX_SETS and pages[-1] == f"page{ghosts.MAX_SETS + 4:06d}"  # the newest kept


def _in_view(camera: FakeCamera, points: np.ndarray) -> np.ndarray:
    """Each point's screen coordinates in [-1, 1]^2 when in view (a pinhole camera at the
    camera's position looking at its look-at point, z up): rows (x, y, depth)."""
    eye, look = np.asarray(camera.position), np.asarray(camera.look_at)
    f = (look - eye) / np.linalg.norm(look - eye)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    d = points - eye
    depth = d @ f
    tan_v = math.tan(camera.fov / 2)
    return np.stack([(d @ r) / (depth * tan_v * camera.aspect), (d @ u) / (depth * tan_v), depth], axis=1)


def test_compare_ghosts_are_framed_by_the_camera_not_clipped_at_the_view_s_edge(clock: Clock) -> None:
    """Issue 30 point 10: four compare ghosts beside the live pendulum (two each side, the -x ones
    nearer the camera) all inside the view, upright or lying flat; gone, the camera frames the testbed."""
    geom = Geometry.from_config(CFG)
    runs = [ghosts.trace(name, [0.0, 1.0], [0.0, 0.0], None) for name in ("stw", "smc", "rise", "lqr")]
    ghosts.set_ghosts("s1", runs, kind="compare", source="c1", duration=1.0, page=PAGE_A, preset=PRESET)
    client = FakeClient(7)
    ghosts.draw(client, "s1", geom, 0.0, page=PAGE_A, preset=PRESET)
    pivots = [h.position for n, h in client.scene.nodes.items() if n.count("/") == 3 and n.startswith("/ghosts/")]
    assert len(pivots) == 4
    corners = []  # each ghost upright and lying either way: its reach around its pivot, both faces
    for x, _, z in pivots:
        for dx, dz in ((0.0, geom.reach), (-geom.reach, 0.0), (geom.reach, 0.0)):
            corners += [(x + dx, y, z + dz) for y in (geom.wheel_y - geom.wheel_width / 2, geom.body_d / 2)]
    seen = _in_view(client.camera, np.asarray(corners))
    assert np.all(seen[:, 2] > 0) and np.all(np.abs(seen[:, :2]) <= 1.0), seen
    default = FakeCamera()
    default.position, default.look_at = geom.camera()
    assert np.any(np.abs(_in_view(default, np.asarray(corners))[:, :2]) > 1.0)  # the testbed's framing clips them
    ghosts.clear_ghosts("s1")
    ghosts.draw(client, "s1", geom, 0.0, page=PAGE_A, preset=PRESET)
    assert (client.camera.position, client.camera.look_at) == geom.camera()

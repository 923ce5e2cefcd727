"""The 3D view's cost and frame without a browser: the frame page the lab serves (viser's
client with the lab's style and script first), the scene's rate, the camera re-framed on a
size change, and gzip on the HTTP answers (not on the streams)."""

from __future__ import annotations

import gzip
import re
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from server.api.web_mount import WEB_DIR
from server.app import create_app
from server.settings import Settings
from server.view3d.client import ClientScene
from server.view3d.geometry import Geometry
from server.view3d.motion import Pose
from server.view3d.viser_page import FrameSettings, inject
from server.view3d.viser_proxy import client_page
from sim_core import resolve
from sim_core.config.presets import load_preset


def settings(**kw: Any) -> Settings:
    return Settings(default_autostart=False, allowed_hosts=["testserver"], default_preset="sim-s1-case1", **kw)


def test_the_frame_page_carries_the_lab_s_style_and_script_first() -> None:
    """/viser/<id>/ is viser's page with the frame style and script inlined before viser's
    own scripts, set to render at the stream's rate; the scene moves at that rate too."""
    stream_hz = 45.0
    with TestClient(create_app(settings(stream_hz=stream_hz, tick_hz=60.0))) as client:
        first = client.get("/viser/default/", follow_redirects=False)
        page = client.get(first.headers["location"], headers={"Accept-Encoding": "gzip"})
        assert page.status_code == 200 and page.headers["content-encoding"] == "gzip"
        html = page.text
        assert client.app.state.scenes.hz == stream_hz  # type: ignore[attr-defined]
    config = re.search(r"window\.IWIP_VIEW3D = (\{[^}]*\})", html)
    assert config is not None and f'"fps": {stream_hz}' in config.group(1)
    css = (WEB_DIR / "css" / "view3d_frame.css").read_text()
    js = (WEB_DIR / "js" / "view3d_frame.js").read_text()
    assert css in html and js in html
    # before every script of viser's: it patches requestAnimationFrame before viser's bundle runs
    assert html.index(js) < html.index("<script", html.index(js) + len(js))
    assert html.count("<script") == client_page()[0].decode().count("<script") + 1
    assert page.num_bytes_downloaded < 0.9 * len(html.encode())  # sent compressed (viser's bundle is packed already)


def test_inject_refuses_a_page_it_cannot_place_the_script_in() -> None:
    with pytest.raises(ValueError, match="<head>"):
        inject(b"<html><body></body></html>", "", "", FrameSettings())
    with pytest.raises(ValueError, match="</"):
        inject(b"<html><head></head></html>", "", "x = '</script>'", FrameSettings())


# ----------------------------------------------------------------------------- camera
class FakeHandle:
    """A scene node: takes any property (each assignment counted, as viser sends each), can be removed."""

    name: str
    sent: list[str]  # the properties assigned, in order
    text: str  # a label's (set by the view)

    def __init__(self, name: str) -> None:
        object.__setattr__(self, "name", name)
        object.__setattr__(self, "sent", [])

    def __setattr__(self, prop: str, value: Any) -> None:
        self.sent.append(prop)
        object.__setattr__(self, prop, value)

    def remove(self) -> None:
        pass


class FakeScene:
    """``client.scene``: every ``add_*`` gives a node."""

    def __init__(self) -> None:
        self.nodes: dict[str, FakeHandle] = {}

    def __getattr__(self, name: str) -> Any:
        assert name.startswith("add_"), name

        def add(path: str, *a: Any, **kw: Any) -> FakeHandle:
            self.nodes[path] = FakeHandle(path)
            return self.nodes[path]

        return add


class FakeCamera:
    """``client.camera``: records what the server asks for (as viser's, setting the position
    moves the look-at point along)."""

    def __init__(self) -> None:
        self.sets: list[tuple[str, tuple[float, ...]]] = []
        self._pos: tuple[float, ...] = (0.0, 0.0, 0.0)
        self._look: tuple[float, ...] = (0.0, 0.0, 0.0)

    @property
    def position(self) -> tuple[float, ...]:
        return self._pos

    @position.setter
    def position(self, v: tuple[float, ...]) -> None:
        offset = [a - b for a, b in zip(v, self._pos, strict=True)]
        self._pos = tuple(v)
        self._look = tuple(a + d for a, d in zip(self._look, offset, strict=True))
        self.sets.append(("position", tuple(v)))

    @property
    def look_at(self) -> tuple[float, ...]:
        return self._look

    @look_at.setter
    def look_at(self, v: tuple[float, ...]) -> None:
        self._look = tuple(v)
        self.sets.append(("look_at", tuple(v)))


class FakeClient:
    def __init__(self) -> None:
        self.scene = FakeScene()
        self.camera = FakeCamera()
        self.client_id = 1

    def atomic(self) -> Any:
        import contextlib

        return contextlib.nullcontext()


def test_the_camera_is_re_framed_when_the_testbed_s_size_changes() -> None:
    """The first build keeps the camera of the frame's URL; the same size again keeps the
    user's view; another size (the testbed's preset after a simulation's) frames the new one."""
    sim = Geometry.from_config(resolve(load_preset("sim-s1-case1").overrides))
    testbed = Geometry.from_config(resolve(load_preset("exp1-astw").overrides))
    assert sim.camera() != testbed.camera()
    client = FakeClient()
    view = ClientScene(client, "s")  # type: ignore[arg-type]
    view.build(sim)
    view.build(Geometry.from_config(resolve(load_preset("sim-s1-case2").overrides)))  # same plant
    assert client.camera.sets == [] and view.reframed == 0
    view.build(testbed)
    pos, look = testbed.camera()
    assert client.camera.position == pytest.approx(pos) and client.camera.look_at == pytest.approx(look)
    assert view.reframed == 1


@pytest.mark.integration  # a long export
# ----------------------------------------------------------------------------- gzip
def test_answers_are_gzipped_and_csv_exports_still_stream() -> None:
    """Modules and JSON come compressed to a client that accepts gzip; a CSV export is the
    same text compressed (streamed: no Content-Length) as uncompressed; small answers and
    clients without gzip get them as they are; the WebSocket stream is untouched."""
    with TestClient(create_app(settings())) as client:
        main_js = client.get("/js/main.js", headers={"Accept-Encoding": "gzip"})
        assert main_js.headers["content-encoding"] == "gzip"
        assert main_js.content == (Path(WEB_DIR) / "js" / "main.js").read_bytes()
        assert main_js.num_bytes_downloaded < len(main_js.content) / 2
        plain = client.get("/js/main.js", headers={"Accept-Encoding": "identity"})
        assert "content-encoding" not in plain.headers and plain.content == main_js.content
        params = client.get("/api/params", headers={"Accept-Encoding": "gzip"})
        assert params.headers["content-encoding"] == "gzip" and params.json()
        health = client.get("/api/health", headers={"Accept-Encoding": "gzip"})
        assert "content-encoding" not in health.headers  # below the minimum size

        client.post("/api/sessions/default/control", json={"action": "step", "steps": 3000})
        with client.stream("GET", "/api/sessions/default/export.csv", headers={"Accept-Encoding": "gzip"}) as r:
            assert r.headers["content-encoding"] == "gzip" and "content-length" not in r.headers
            assert r.headers["content-disposition"].startswith("attachment")
            raw = b"".join(r.iter_raw())
        identity = client.get("/api/sessions/default/export.csv", headers={"Accept-Encoding": "identity"})
        assert gzip.decompress(raw) == identity.content and len(raw) < len(identity.content) / 3
        lines = identity.text.splitlines()
        ts = [float(line.split(",")[0]) for line in (lines[1], lines[-1])]
        assert len(lines) == 1 + 3000 and ts == pytest.approx([0.0, 2.999])  # header, then a row a step of 1 ms

        with client.websocket_connect("/api/sessions/default/stream") as ws:
            assert ws.receive_json()["type"] == "hello"


def test_only_visible_changes_are_sent() -> None:
    """A pendulum that moves less than a visible amount sends nothing (each update keeps
    viser's client drawing); a visible move is sent at once, with the label's numbers."""
    geom = Geometry.from_config(resolve(load_preset("sim-s1-case1").overrides))
    client = FakeClient()
    view = ClientScene(client, "s")  # type: ignore[arg-type]
    view.build(geom)
    nodes = client.scene.nodes
    body, label = nodes["/iwip/pendulum"], nodes["/iwip/label"]

    def pose(t: float, theta1: float, tau: float = 0.01) -> Pose:
        return Pose(t, theta1, 0.0, 0.0, tau, -1.0, -0.75, 0.0)

    view.apply(geom, pose(0.0, 0.01), now=0.0)
    assert body.sent == ["wxyz"] and label.sent == ["text"] and label.text.startswith("θ1 = +0.6°")
    first = sum(len(n.sent) for n in nodes.values())
    for k in range(1, 300):  # 10 s at 30 Hz of a balanced pendulum: 1e-4 rad and 1e-3 N m wobbles
        view.apply(geom, pose(k / 30, 0.01 + 1e-4 * (-1) ** k, 0.01 + 1e-3 * (-1) ** k), now=k / 30)
    assert sum(len(n.sent) for n in nodes.values()) == first and view.updates == 1
    view.apply(geom, pose(10.0, 0.01 + 0.01), now=10.0)  # 0.01 rad: seen
    assert body.sent == ["wxyz", "wxyz"] and view.updates == 2 and label.text.startswith("θ1 = +1.1°")
    view.apply(geom, pose(10.05, 0.02, tau=0.5), now=10.05)  # the torque arc grows: seen, in the label too
    assert view.updates == 3 and label.text.endswith("τ = +0.50 N m")

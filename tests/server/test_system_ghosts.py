"""Ghosts of compared runs on the TORA and the Acrobot (issue 27): drawn as the system (the cart,
spring and rotor; the two links), faded in the ghosts' colour, posed at the run's q1, q2."""

from __future__ import annotations

import math

import pytest

from server.view3d import ghosts, systems3d
from server.view3d.motion import SceneInput
from server.view3d.scene import SceneManager
from sim_core import resolve
from sim_core.config.presets import load_preset

from .test_ghosts import PAGE_A, FakeClient, connect

pytestmark = pytest.mark.usefixtures("clock")  # a fake clock for the pages; the registry emptied after


def _angle(wxyz: tuple[float, float, float, float]) -> float:
    w, _, y, _ = wxyz
    return 2 * math.atan2(y, w)


def _show(preset: str, q1: list[float], q2: list[float]) -> tuple[FakeClient, str]:
    """A session of ``preset`` whose page shows one compare ghost, q1 and q2 linear over [0, 2] s,
    drawn at the live time 1 s; returns the page's 3D view and the ghost's node prefix."""
    cfg = resolve(load_preset(preset).overrides)
    scenes = SceneManager(lambda sid: SceneInput(1.0, 0.0, 0.0, 0.0, 0.0, cfg, preset=preset), delay=0.0)
    view = connect(scenes, 1, "s1", PAGE_A)
    trace = {"t": [0.0, 2.0], "theta1": q1, "theta2": q2}
    gs = ghosts.set_compare(
        "s1", {"id": "c1", "duration": 2.0, "runs": [{"controller": "lqr", "trace": trace}]}, PAGE_A, preset
    )
    scenes.frame(1000.1)  # a wall time (s): the ghosts follow the live time
    return view, f"/ghosts/{gs.version}/0"


def test_a_tora_ghost_is_a_faded_cart_at_the_run_s_x() -> None:
    view, base = _show("tora-rtac", [0.0, 0.1], [0.0, 1.0])
    nodes = view.scene.live(base)
    cart = nodes[f"{base}/tora/cart"]
    assert cart.position[0] == pytest.approx(0.05)  # the run's x at 1 s of 2 (m)
    assert _angle(nodes[f"{base}/tora/cart/rotor"].wxyz) == pytest.approx(0.5)  # its rotor angle (rad)
    solids = [nodes[f"{base}/tora/cart/body"], nodes[f"{base}/tora/cart/rotor/proof-mass"]]
    assert all(h.kw["opacity"] == ghosts.OPACITY and h.kw["color"] == ghosts.GHOST for h in solids)
    assert not any(n.startswith(f"{base}/body") or "/wheel" in n for n in nodes)  # no IWIP pendulum
    assert view.scene.live("/tora/cart/body")  # the live cart, in its own colour
    assert view.scene.nodes["/tora/cart/body"].kw["color"] == systems3d.CART


def test_an_acrobot_ghost_is_two_faded_links_at_the_run_s_angles() -> None:
    view, base = _show("acrobot-spong", [0.0, 0.4], [0.0, -0.6])
    nodes = view.scene.live(base)
    assert _angle(nodes[f"{base}/acrobot/link1"].wxyz) == pytest.approx(0.2)
    assert _angle(nodes[f"{base}/acrobot/link1/link2"].wxyz) == pytest.approx(-0.3)  # relative to the first link
    bars = [nodes[f"{base}/acrobot/link1/bar"], nodes[f"{base}/acrobot/link1/link2/bar"]]
    assert all(h.kw["opacity"] == ghosts.OPACITY for h in bars)
    cfg = resolve(load_preset("acrobot-spong").overrides)
    assert bars[1].kw["dimensions"][2] == pytest.approx(float(cfg["acrobot.l2"]))  # the system's geometry
    assert nodes[base].position[1] > 0.0  # behind the live Acrobot, on its own track

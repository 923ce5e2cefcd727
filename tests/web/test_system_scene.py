"""The TORA's and the Acrobot's 3D scene (server/view3d/systems3d.py, issue 27): the nodes' poses put
the proof mass at x + e sin(theta) along the rail, and the Acrobot's links where forward kinematics does."""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import numpy as np
import viser.transforms as vtf

from server.view3d.geometry import Geometry
from server.view3d.systems3d import pose_nodes, spring_points
from sim_core import resolve
from sim_core.config.presets import load_preset


def _nodes(*names: str) -> dict[str, Any]:
    return {n: SimpleNamespace(position=(0.0, 0.0, 0.0), wxyz=(1.0, 0.0, 0.0, 0.0), points=None) for n in names}


def _world(frames: list[SimpleNamespace], local: tuple[float, float, float]) -> np.ndarray:
    """A point given in the last frame's coordinates, in the world's (frames from the root down)."""
    p = np.asarray(local, dtype=float)
    for f in reversed(frames):
        p = vtf.SO3(np.asarray(f.wxyz, dtype=float)).apply(p) + np.asarray(f.position, dtype=float)
    return p


def test_the_tora_s_cart_is_at_x_and_its_proof_mass_at_x_plus_e_sin_theta() -> None:
    geom = Geometry.from_config(resolve(load_preset("tora-rtac").overrides))
    shape = geom.shape
    assert shape is not None and shape.name == "tora" and shape.e == 0.0592  # the preset's e, m
    assert Geometry.from_config(resolve(load_preset("sim-s1-case1").overrides)).shape is None  # the IWIP's own
    h = _nodes("cart", "rotor", "spring")
    h["rotor"].position = (0.0, -0.025, 0.0)  # add_tora's, in the cart's frame
    for x, theta in ((0.02, 0.0), (-0.013, 0.7), (0.05, -2.4)):
        pose_nodes(h, shape, x, theta)
        mass = _world([h["cart"], h["rotor"]], (0.0, -0.008, shape.e))
        assert math.isclose(mass[0], x + shape.e * math.sin(theta), abs_tol=1e-12)
        assert math.isclose(mass[2], shape.axle_z + shape.e * math.cos(theta), abs_tol=1e-12)
        spring = h["spring"].points
        assert math.isclose(spring[0, 0, 0], shape.wall_x, abs_tol=1e-6)  # (float32 points)
        assert math.isclose(spring[-1, 1, 0], x - shape.cart_w / 2, abs_tol=1e-6)


def test_the_acrobot_s_links_follow_forward_kinematics_from_the_upright() -> None:
    geom = Geometry.from_config(resolve(load_preset("acrobot-spong").overrides))
    shape = geom.shape
    assert shape is not None and (shape.l1, shape.l2) == (1.0, 2.0)  # Spong's links, m
    h = _nodes("link1", "link2")
    h["link1"].position = (0.0, 0.0, shape.base_height)
    for q1, q2 in ((0.0, 0.0), (0.3, -0.5), (-1.2, 2.0)):
        pose_nodes(h, shape, q1, q2)
        h["link2"].position = (0.0, 0.0, shape.l1)  # add_acrobot's (its y offset aside)
        tip = _world([h["link1"], h["link2"]], (0.0, 0.0, shape.l2))
        want_x = shape.l1 * math.sin(q1) + shape.l2 * math.sin(q1 + q2)
        want_z = shape.base_height + shape.l1 * math.cos(q1) + shape.l2 * math.cos(q1 + q2)
        assert math.isclose(tip[0], want_x, abs_tol=1e-12) and math.isclose(tip[2], want_z, abs_tol=1e-12)
    pos, look = geom.camera()
    assert pos[1] < 0 and look[2] == shape.base_height  # in front, at the base joint


def test_the_spring_zig_zags_between_its_ends() -> None:
    segs = spring_points(-0.4, -0.1, 0.2, 0.02)
    assert np.allclose(segs[1:, 0], segs[:-1, 1])  # one line
    assert segs[:, :, 2].max() > 0.2 and segs[:, :, 2].min() < 0.2

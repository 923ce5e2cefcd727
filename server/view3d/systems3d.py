"""The TORA and the Acrobot in the 3D view (issue 27): their shapes from a session's configuration, their nodes and poses.

Same frame as the IWIP's (``server/view3d/geometry.py``: z up, motion in the x-z plane, a
rotation by ``a`` about +y takes +z towards +x). The TORA: a cart at ``x = q1`` (m) on a
horizontal rail, a spring from a wall to it, and on it a rotor turned by ``theta = q2`` (rad)
whose proof mass sits at ``e`` from its axis, at ``x + e sin(theta)`` along the rail. The
Acrobot: a base joint at the IWIP's pivot height, the first link (``l1``) at ``q1`` from the
upright, the second (``l2``) at ``q2`` relative to the first. Pushes (button and mouse) are
the kernel's: on the cart (TORA), at ``push.height`` on the first link (Acrobot).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser
import viser.transforms as vtf

RAIL = (73, 80, 87)
CART = (31, 111, 235)
SPRING = (134, 142, 150)
ROTOR = (206, 212, 218)
PROOF = (201, 42, 42)
LINK1 = (31, 111, 235)
LINK2 = (12, 133, 153)
PUSH = (232, 89, 12)
Y_AXIS_CYLINDER = tuple(vtf.SO3.from_x_radians(-math.pi / 2).wxyz)  # a cylinder's +z turned onto +y (client.py's too)
COILS = 12  # the spring's zig-zags
Number = Callable[[Mapping[str, Any], str, float], float]


def quat_y(angle: float) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) of a rotation by ``angle`` rad about +y."""
    return (math.cos(angle / 2), 0.0, math.sin(angle / 2), 0.0)


@dataclass(frozen=True)
class SystemShape:
    """What the 3D view draws of a system not the IWIP: ``name`` (tora | acrobot), the TORA's
    eccentricity ``e`` (m), the Acrobot's links ``l1``, ``l2`` (m), the base's height (m)."""

    name: str
    e: float = 0.0
    l1: float = 0.0
    l2: float = 0.0
    base_height: float = 0.0
    spring_k: float = 0.0  # the TORA's spring, N/m (the mouse's push scale, server/sessions/perturb.py)
    gravity_torque: float = 0.0  # the Acrobot's (m1 lc1 + m2 (l1 + lc2)) g, N m: gravity's torque lying flat

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], base_height: float, number: Number) -> SystemShape | None:
        """The shape of ``cfg``'s ``system.name`` (None: the IWIP, drawn by ``client.py``);
        ``number(cfg, key, default)`` reads a finite float (``geometry.config_number``)."""
        name = str(cfg.get("system.name", "iwip"))
        if name == "tora":
            return cls(name, e=max(1e-3, number(cfg, "tora.e", 0.0592)), spring_k=abs(number(cfg, "tora.k", 186.3)))
        if name == "acrobot":
            l1 = max(1e-3, number(cfg, "acrobot.l1", 1.0))
            m1, m2 = number(cfg, "acrobot.m1", 1.0), number(cfg, "acrobot.m2", 1.0)
            lc1, lc2 = number(cfg, "acrobot.lc1", 0.5), number(cfg, "acrobot.lc2", 1.0)
            torque = abs((m1 * lc1 + m2 * (l1 + lc2)) * number(cfg, "acrobot.g", 9.81))
            l2 = max(1e-3, number(cfg, "acrobot.l2", 2.0))
            return cls(name, l1=l1, l2=l2, base_height=base_height, gravity_torque=torque)
        return None

    @property
    def cart_w(self) -> float:
        """The TORA's cart along the rail, m (it holds the rotor and its proof mass's circle)."""
        return 3.0 * self.e

    @property
    def axle_z(self) -> float:
        """Height of the TORA's rotor axis above the floor, m."""
        return 0.04 + 0.5 * self.cart_w

    @property
    def wall_x(self) -> float:
        """x of the TORA's wall (the spring's fixed end), m."""
        return -4.0 * self.cart_w

    def push_point(self, q1: float, push_height: float) -> tuple[float, float]:
        """(x, z) in m where a push acts: the cart (TORA), ``push_height`` up the first link (Acrobot)."""
        if self.name == "tora":
            return q1, self.axle_z
        return push_height * math.sin(q1), self.base_height + push_height * math.cos(q1)

    def camera(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """A camera (position, look-at) in world coordinates framing the system in motion."""
        if self.name == "tora":
            look, d = (0.5 * self.wall_x, 0.0, self.axle_z), 1.5 * abs(self.wall_x)
        else:
            reach = self.l1 + self.l2
            look, d = (0.0, 0.0, self.base_height), 2.6 * reach
        return (look[0] - 0.35 * d, -0.9 * d, look[2] + 0.25 * d), look


def spring_points(wall_x: float, end_x: float, z: float, amplitude: float) -> np.ndarray:
    """Line segments (2 COILS + 2, 2, 3) of a zig-zag spring from ``wall_x`` to ``end_x`` (m) at height ``z``."""
    xs = np.linspace(wall_x, end_x, 2 * COILS + 3)
    zs = np.full_like(xs, z)
    zs[1:-1] += amplitude * np.where(np.arange(1, xs.size - 1) % 2 == 1, 1.0, -1.0)
    zs[1], zs[-2] = z, z  # straight at both ends
    pts = np.stack([xs, np.zeros_like(xs), zs], axis=1)
    return np.stack([pts[:-1], pts[1:]], axis=1).astype(np.float32)


@dataclass(frozen=True)
class Look:
    """How :func:`add_nodes` draws a system: under ``root`` (a node name; "" the scene's), every
    part in its own colour or all in ``colour`` with ``opacity`` (a ghost), the floor's grid or not."""

    root: str = ""
    colour: tuple[int, int, int] | None = None
    opacity: float | None = None
    grid: bool = True

    def paint(self, own: tuple[int, int, int]) -> dict[str, Any]:
        """The colour (and opacity) keywords of a solid part whose own colour is ``own``."""
        kw: dict[str, Any] = {"color": self.colour or own}
        if self.opacity is not None:
            kw.update(opacity=self.opacity, cast_shadow=False)
        return kw


LIVE = Look()


def add_tora(sc: viser.SceneApi, s: SystemShape, look: Look = LIVE) -> dict[str, Any]:
    """The TORA's rail, wall, spring, cart (``body``: grabbed to push), rotor (``hub``) and proof mass."""
    h: dict[str, Any] = {}
    w = s.cart_w
    span = 2.0 * abs(s.wall_x)
    r, p = f"{look.root}/tora", look.paint
    if look.grid:
        h["grid"] = sc.add_grid(f"{r}/grid", width=1.5 * span, height=0.6, cell_size=0.05, section_size=0.25)
    h["rail"] = sc.add_box(f"{r}/rail", **p(RAIL), dimensions=(span, 0.04, 0.01), position=(0.0, 0.0, 0.005))
    h["wall"] = sc.add_box(
        f"{r}/wall", **p(RAIL), dimensions=(0.01, 0.06, 2 * s.axle_z), position=(s.wall_x, 0.0, s.axle_z)
    )
    h["spring"] = sc.add_line_segments(
        f"{r}/spring",
        points=spring_points(s.wall_x, -w / 2, s.axle_z, 0.15 * w),
        colors=look.colour or SPRING,
        thickness=0.004,
    )
    h["cart"] = sc.add_frame(f"{r}/cart", show_axes=False, position=(0.0, 0.0, s.axle_z))
    h["body"] = sc.add_box(f"{r}/cart/body", **p(CART), dimensions=(w, 0.03, w), position=(0.0, 0.0, 0.0))
    h["rotor"] = sc.add_frame(f"{r}/cart/rotor", show_axes=False, position=(0.0, -0.025, 0.0))
    h["hub"] = sc.add_cylinder(
        f"{r}/cart/rotor/disc", radius=1.15 * s.e, height=0.006, **p(ROTOR), wxyz=Y_AXIS_CYLINDER
    )
    h["arm"] = sc.add_box(
        f"{r}/cart/rotor/arm", **p(PROOF), dimensions=(0.1 * s.e, 0.008, s.e), position=(0.0, -0.004, s.e / 2)
    )
    h["proof"] = sc.add_icosphere(
        f"{r}/cart/rotor/proof-mass", radius=0.22 * s.e, **p(PROOF), subdivisions=2, position=(0.0, -0.008, s.e)
    )
    return h


def add_acrobot(sc: viser.SceneApi, s: SystemShape, look: Look = LIVE) -> dict[str, Any]:
    """The Acrobot's base joint, first link (``body``: grabbed to push) and second link."""
    h: dict[str, Any] = {}
    reach = s.l1 + s.l2
    width = 0.04 * reach
    r, p = f"{look.root}/acrobot", look.paint
    if look.grid:
        h["grid"] = sc.add_grid(f"{r}/grid", width=3 * reach, height=1.0, cell_size=0.25, section_size=1.0)
    h["post"] = sc.add_box(
        f"{r}/post",
        **p(RAIL),
        dimensions=(width, width, s.base_height),
        position=(0.0, 1.5 * width, s.base_height / 2),
    )
    h["link1"] = sc.add_frame(f"{r}/link1", show_axes=False, position=(0.0, 0.0, s.base_height))
    h["body"] = sc.add_box(f"{r}/link1/bar", **p(LINK1), dimensions=(width, width, s.l1), position=(0.0, 0.0, s.l1 / 2))
    h["joint"] = sc.add_cylinder(
        f"{r}/link1/joint", radius=0.8 * width, height=1.2 * width, **p(ROTOR), wxyz=Y_AXIS_CYLINDER
    )
    h["link2"] = sc.add_frame(f"{r}/link1/link2", show_axes=False, position=(0.0, -width, s.l1))
    h["link2_bar"] = sc.add_box(
        f"{r}/link1/link2/bar", **p(LINK2), dimensions=(width, width, s.l2), position=(0.0, 0.0, s.l2 / 2)
    )
    h["elbow"] = sc.add_cylinder(
        f"{r}/link1/link2/joint", radius=0.8 * width, height=2.2 * width, **p(ROTOR), wxyz=Y_AXIS_CYLINDER
    )
    return h


def add_nodes(sc: viser.SceneApi, s: SystemShape, look: Look = LIVE) -> dict[str, Any]:
    """Every node of ``s``'s scene drawn with ``look``, keyed as :func:`pose_nodes` moves them."""
    return add_tora(sc, s, look) if s.name == "tora" else add_acrobot(sc, s, look)


def ghost_spacing(s: SystemShape) -> float:
    """y (m) between the live system and its ghosts, behind it on parallel tracks: the TORA's
    cart, 3 e wide and 3 cm deep, 1.5 cart widths apart; the Acrobot's links 0.4 of its reach."""
    return 1.5 * s.cart_w if s.name == "tora" else 0.4 * (s.l1 + s.l2)


def pose_nodes(h: dict[str, Any], s: SystemShape, q1: float, q2: float) -> None:
    """Move ``s``'s nodes to q1 (TORA: cart x, m; Acrobot: first link's angle, rad) and q2 (rad)."""
    if s.name == "tora":
        h["cart"].position = (q1, 0.0, s.axle_z)
        h["rotor"].wxyz = quat_y(q2)  # the proof mass at x + e sin(q2) along the rail
        h["spring"].points = spring_points(s.wall_x, q1 - s.cart_w / 2, s.axle_z, 0.15 * s.cart_w)
    else:
        h["link1"].wxyz = quat_y(q1)
        h["link2"].wxyz = quat_y(q2)  # relative to the first link


def label_text(s: SystemShape, q1: float, q2: float, tau: float) -> str:
    """The scene's label: the system's coordinates in its units, and the torque."""
    if s.name == "tora":
        return f"x = {100 * q1:+.1f} cm   θ = {math.degrees(q2):+.1f}°   τ = {tau:+.3f} N m"
    return f"q1 = {math.degrees(q1):+.1f}°   q2 = {math.degrees(q2):+.1f}°   τ = {tau:+.2f} N m"

"""The drawn testbed's sizes (from a session's configuration) and the torque arc's shape.

Geometry (SI units, metres and radians; z up, the pendulum swings in the x-z plane about
the y axis, ``theta1 = 0`` upright, positive towards +x):

- base plate and post; the pivot at ``pivot_height`` above the floor;
- the body from the pivot to the wheel's axis at ``plant.L1`` (and down to the centre of mass
  ``plant.l`` with a counterweight when ``l < 0``);
- the wheel (``plant.wheel_r_outer``, ``wheel_r_inner``, ``wheel_width``) turning by
  ``theta2`` relative to the body, with one orange and two white marks;
- the testbed's swinging mass on a gantry: it hangs raised, swings in and hits the body at
  ``push.height`` when a push is triggered, then swings back;
- an arc arrow around the wheel for the motor torque and a straight arrow for the push force.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from server.view3d.systems3d import SystemShape


def config_number(cfg: Mapping[str, Any], key: str, default: float) -> float:
    """A finite float from a configuration (the API writes infinities as strings)."""
    try:
        v = float(cfg.get(key, default))
    except (TypeError, ValueError):
        return default
    return v if math.isfinite(v) else default


@dataclass(frozen=True)
class Geometry:
    """Sizes of the drawn testbed, m (derived from a session's configuration)."""

    L1: float
    l: float
    r_outer: float
    r_inner: float
    wheel_width: float
    push_height: float
    torque_scale: float  # N m: |tau| at which the torque arc is about 3/4 of a turn
    shape: SystemShape | None = None  # a system not the IWIP (system.name): drawn instead (systems3d.py)

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> Geometry:
        """Geometry of a resolved configuration (dotted keys of the simulation core)."""
        m = config_number(cfg, "plant.m", 1.0)
        l_com = config_number(cfg, "plant.l", -0.25)
        big_m = config_number(cfg, "plant.M", 1.0)
        L1 = max(1e-3, config_number(cfg, "plant.L1", 0.3))
        m0 = cfg.get("plant.m0")
        m0v = config_number(cfg, "plant.m0", m * l_com + big_m * L1) if m0 is not None else m * l_com + big_m * L1
        g = config_number(cfg, "plant.g", 9.81)
        geom = cls(
            L1=L1,
            l=l_com,
            r_outer=max(1e-3, config_number(cfg, "plant.wheel_r_outer", 0.14)),
            r_inner=max(0.0, config_number(cfg, "plant.wheel_r_inner", 0.0)),
            wheel_width=max(1e-3, config_number(cfg, "plant.wheel_width", 0.02)),
            push_height=max(0.0, config_number(cfg, "push.height", 0.25)),
            torque_scale=max(0.05, abs(m0v * g)),
        )
        return replace(geom, shape=SystemShape.from_config(cfg, geom.pivot_height, config_number))

    # Derived sizes --------------------------------------------------------------------
    @property
    def reach(self) -> float:
        """Farthest point of the pendulum from the pivot, m."""
        return max(self.L1 + self.r_outer, self.body_top, -self.body_bottom + self.cw_size)

    @property
    def body_w(self) -> float:
        """Width of the body bar in the swing plane, m."""
        return max(0.015, 0.2 * self.r_outer)

    @property
    def body_d(self) -> float:
        """Thickness of the body bar along the pivot axis, m."""
        return max(0.006, 0.6 * self.wheel_width)

    @property
    def body_top(self) -> float:
        """Top of the body above the pivot (it reaches the push point), m."""
        return max(self.L1, self.push_height) + 0.3 * self.body_w

    @property
    def body_bottom(self) -> float:
        """Bottom of the body (negative: below the pivot), m."""
        return 1.1 * self.l if self.l < 0 else -0.6 * self.body_w

    @property
    def cw_size(self) -> float:
        """Edge of the counterweight cube, m (0 when the centre of mass is above the pivot)."""
        return max(0.03, 0.35 * self.r_outer) if self.l < 0 else 0.0

    @property
    def pivot_height(self) -> float:
        """Pivot above the floor, m: the pendulum clears the floor hanging down."""
        return self.reach + 0.06

    @property
    def wheel_y(self) -> float:
        """Wheel's mid-plane along the pivot axis (in front of the body, towards -y), m."""
        return -(self.body_d / 2 + self.wheel_width / 2 + 0.004)

    @property
    def post_y(self) -> float:
        """Post's centre along the pivot axis (behind the body, towards +y), m."""
        return self.body_d / 2 + 0.012 + 0.015

    @property
    def bob_r(self) -> float:
        """Radius of the swinging mass, m."""
        return min(0.04, max(0.015, 0.08 * self.reach))

    @property
    def hammer_len(self) -> float:
        """Pivot of the swinging mass to its centre, m."""
        return max(0.12, 0.7 * self.reach)

    @property
    def hammer_x(self) -> float:
        """|x| of the swinging mass's pivot: hanging straight, it touches the upright body."""
        return self.body_w / 2 + self.bob_r

    @property
    def hammer_y(self) -> float:
        """Plane of the swinging mass: just behind the body (+y), clear of the wheel in front, m."""
        return self.body_d / 2 + self.bob_r

    @property
    def hammer_z(self) -> float:
        """Height of the swinging mass's pivot above the floor, m."""
        return self.pivot_height + self.push_height + self.hammer_len

    def camera(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """A camera (position, look-at) in world coordinates framing the whole testbed."""
        if self.shape is not None:
            return self.shape.camera()
        top = self.hammer_z
        look = (0.0, 0.0, 0.5 * top)
        d = 1.25 * top
        # in front (-y) and to the side the swinging mass comes from (-x), so that both the
        # wheel's face and the mass hitting the body are in view; +x is to the right
        pos = (-0.6 * d, -0.8 * d, 0.5 * top + 0.2 * d)
        return pos, look


def framing_camera(
    geom: Geometry, xs: Sequence[float], fov: float, aspect: float, fill: float = 0.9
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """A camera (position, look-at) looking as :meth:`Geometry.camera` does that frames the
    testbed and pendulums pivoted at x = ``xs`` (m: ghosts beside it), each within ``fill`` of
    the view's half-width and half-height for a vertical field of view ``fov`` (rad) and a
    width/height ``aspect``; never closer than :meth:`Geometry.camera`."""
    pos0, look0 = (np.asarray(v, dtype=float) for v in geom.camera())
    f = (look0 - pos0) / np.linalg.norm(look0 - pos0)
    r = np.cross(f, (0.0, 0.0, 1.0))
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    reach, h = geom.reach, geom.pivot_height
    ys = (geom.wheel_y - geom.wheel_width, geom.post_y)
    pts = [(x + dx, y, z) for x in (0.0, *xs) for dx in (-reach, reach) for y in ys for z in (0.0, h + reach)]
    pts += [(sx * (geom.hammer_x + geom.bob_r), y, z) for sx in (-1, 1) for y in ys for z in (0.0, geom.hammer_z)]
    box = np.asarray(pts)
    look = look0.copy()
    look[0] = 0.5 * (box[:, 0].min() + box[:, 0].max())
    rel = box - look
    tan_v = math.tan(fov / 2) * fill
    tan_h = tan_v * aspect
    # a point at offsets (a along r, b along u, c along f) from the look-at point is in view
    # from distance D when |a| <= tan_h (D + c) and |b| <= tan_v (D + c)
    need = np.maximum(np.abs(rel @ r) / tan_h, np.abs(rel @ u) / tan_v) - rel @ f
    dist = max(float(np.linalg.norm(look0 - pos0)), float(need.max()))
    pos = look - dist * f
    return (float(pos[0]), float(pos[1]), float(pos[2])), (float(look[0]), float(look[1]), float(look[2]))


def torque_arc(tau: float, geom: Geometry, n: int = 24) -> np.ndarray:
    """Line segments (n+2, 2, 3) of an arc arrow around the wheel for the torque ``tau`` (N m).

    The arc turns the way the torque turns the wheel (about +y); its extent grows with |tau|
    and saturates near a full turn.
    """
    r = 1.15 * geom.r_outer
    extent = 0.85 * 2 * math.pi * math.tanh(abs(tau) / (2.0 * geom.torque_scale))
    if extent < 1e-3:
        return np.zeros((1, 2, 3), dtype=np.float32)
    sgn = 1.0 if tau >= 0 else -1.0
    # angle a measured from +z towards +x: a rotation by +a about +y
    a = np.linspace(0.0, sgn * extent, n + 1)
    pts = np.stack([r * np.sin(a), np.zeros_like(a), r * np.cos(a)], axis=1)
    segs = [np.stack([pts[:-1], pts[1:]], axis=1)]
    tip = pts[-1]
    tangent = np.array([math.cos(a[-1]), 0.0, -math.sin(a[-1])]) * sgn
    radial = np.array([math.sin(a[-1]), 0.0, math.cos(a[-1])])
    size = 0.25 * geom.r_outer
    for side in (1.0, -1.0):
        back = tip - size * tangent + side * 0.5 * size * radial
        segs.append(np.array([[tip, back]]))
    return np.concatenate(segs, axis=0).astype(np.float32)

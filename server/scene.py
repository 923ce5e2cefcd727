"""The 3D view: the pendulum drawn with viser, one scene per browser client.

Each browser page shows one session; its iframe opens viser's client under
``/viser/<session>/`` and the proxy (:mod:`server.viser_proxy`) hands viser a WebSocket that
this module maps to that session (:meth:`SceneManager.expect`). Every client gets its own
nodes (``client.scene``), built to scale from the session's plant parameters and rebuilt
when they change; a display thread moves them at ``hz`` from the session's latest state.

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

The view is drawn ``delay`` seconds of wall time behind the session, so that when a push is
triggered the mass can be seen swinging in for that long and hitting the body at the
instant the simulated push begins (a push is applied the moment it is requested).
"""

from __future__ import annotations

import asyncio
import bisect
import contextlib
import io
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import viser
import viser.transforms as vtf

from . import ghosts, perturb
from .viser_socket import PrivateEndpoint, start_viser

# Colours (RGB 0-255).
BASE = (73, 80, 87)
STEEL = (173, 181, 189)
BODY = (31, 111, 235)
COUNTERWEIGHT = (52, 58, 64)
RIM = (52, 58, 64)
HUB = (206, 212, 218)
MARK = (232, 89, 12)
MARK2 = (248, 249, 250)
BOB = (201, 42, 42)
PUSH = (232, 89, 12)
TORQUE = (47, 158, 68)

Y_AXIS_CYLINDER = tuple(vtf.SO3.from_x_radians(-math.pi / 2).wxyz)  # a cylinder's +z turned onto +y
WHEEL_SPEED_CAP = 0.45  # rad per displayed frame: faster wheels are drawn turning at this rate
PHI_RAISED = 0.75  # rad: the swinging mass's rod, raised and held, from hanging straight
MIN_CONTACT = 0.12  # s of wall time the contact is drawn at least, so that it is seen
# What a redraw must change to be sent (every update keeps viser's client drawing for 250 ms,
# on the page's main thread): angles in rad (2e-3 rad moves a point 0.5 m out by 1 mm, under a pixel),
# the wheel's speed in rad/s (the label shows tenths), the torque as a fraction of the
# geometry's torque scale (the arc's length).
VISIBLE_ANGLE = 2e-3
VISIBLE_SPEED = 0.05
VISIBLE_TAU = 0.005


def _num(cfg: Mapping[str, Any], key: str, default: float) -> float:
    """A finite float from a configuration (the API writes infinities as strings)."""
    try:
        v = float(cfg.get(key, default))
    except (TypeError, ValueError):
        return default
    return v if math.isfinite(v) else default


def _quat_y(angle: float) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) of a rotation by ``angle`` rad about +y."""
    return (math.cos(angle / 2), 0.0, math.sin(angle / 2), 0.0)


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

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> Geometry:
        """Geometry of a resolved configuration (dotted keys of the simulation core)."""
        m = _num(cfg, "plant.m", 1.0)
        l_com = _num(cfg, "plant.l", -0.25)
        big_m = _num(cfg, "plant.M", 1.0)
        L1 = max(1e-3, _num(cfg, "plant.L1", 0.3))
        m0 = cfg.get("plant.m0")
        m0v = _num(cfg, "plant.m0", m * l_com + big_m * L1) if m0 is not None else m * l_com + big_m * L1
        g = _num(cfg, "plant.g", 9.81)
        return cls(
            L1=L1,
            l=l_com,
            r_outer=max(1e-3, _num(cfg, "plant.wheel_r_outer", 0.14)),
            r_inner=max(0.0, _num(cfg, "plant.wheel_r_inner", 0.0)),
            wheel_width=max(1e-3, _num(cfg, "plant.wheel_width", 0.02)),
            push_height=max(0.0, _num(cfg, "push.height", 0.25)),
            torque_scale=max(0.05, abs(m0v * g)),
        )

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
        top = self.hammer_z
        look = (0.0, 0.0, 0.5 * top)
        d = 1.25 * top
        # in front (-y) and to the side the swinging mass comes from (-x), so that both the
        # wheel's face and the mass hitting the body are in view; +x is to the right
        pos = (-0.6 * d, -0.8 * d, 0.5 * top + 0.2 * d)
        return pos, look


# ------------------------------------------------------------------------------ timing
@dataclass(frozen=True)
class SceneInput:
    """What the scene reads from a session at each frame: the state and the configuration.

    ``t`` simulation time (s), ``theta1`` pendulum angle from the upright (rad), ``theta2``
    wheel angle relative to the body (rad), ``theta2_dot`` its rate (rad/s), ``tau`` motor
    torque (N m), ``config`` the session's resolved configuration.
    """

    t: float
    theta1: float
    theta2: float
    theta2_dot: float
    tau: float
    config: Mapping[str, Any]
    still: bool = False  # a moment of the past a paused page looks at (server/timeline.py): drawn as logged
    push_force: float = 0.0  # N, the push's force at t (drawn only when ``still``)
    preset: str | None = None  # the session's preset name (ghosts end when it changes)


def still_pose(inp: SceneInput, geom: Geometry) -> Pose:
    """The pose of a logged moment, drawn as it is (no delay, the swinging mass in contact
    while the logged push force is not zero)."""
    side = -1.0 if inp.push_force >= 0 else 1.0
    phi = Track.contact_angle(geom, inp.theta1, side) if inp.push_force else side * PHI_RAISED
    return Pose(inp.t, inp.theta1, inp.theta2, inp.theta2_dot, inp.tau, side, phi, inp.push_force)


Reader = Callable[[str], SceneInput | None]


@dataclass
class _Push:
    t: float  # simulation time the push begins, s
    force: float  # N
    duration: float  # s
    wall: float | None = None  # wall time the simulation reached t
    released: float | None = None  # displayed wall time after the impact when contact ended, s


@dataclass(frozen=True)
class Pose:
    """Everything one frame draws (angles in rad, force N, torque N m)."""

    t: float
    theta1: float
    wheel: float  # displayed wheel angle relative to the body
    wheel_speed: float
    tau: float
    hammer_side: float  # -1: the mass comes from -x (positive push), +1 from +x
    hammer_phi: float  # angle of the mass's rod from hanging straight, towards +x positive
    push_force: float  # drawn push force, 0: none

    def close_to(self, other: Pose | None, tau_eps: float = 1e-4) -> bool:
        """True when redrawing ``other`` as this pose would change nothing visible
        (:data:`VISIBLE_ANGLE`, :data:`VISIBLE_SPEED`; torques within ``tau_eps`` N m)."""
        if other is None:
            return False
        return (
            abs(self.theta1 - other.theta1) < VISIBLE_ANGLE
            and abs(self.wheel - other.wheel) < VISIBLE_ANGLE
            and abs(self.tau - other.tau) < tau_eps
            and abs(self.hammer_phi - other.hammer_phi) < VISIBLE_ANGLE
            and self.hammer_side == other.hammer_side
            and self.push_force == other.push_force
            and abs(self.wheel_speed - other.wheel_speed) < VISIBLE_SPEED
        )


@dataclass
class Track:
    """A session's recent states against wall time, to draw them ``delay`` s late."""

    delay: float
    samples: deque[tuple[float, float, float, float, float, float]] = field(default_factory=lambda: deque(maxlen=1024))
    pushes: list[_Push] = field(default_factory=list)
    last_push_t: float | None = None
    wheel_shown: float = 0.0
    wheel_prev: float | None = None
    swing_in: float = 0.25  # s of wall time the mass takes to swing in
    swing_back: float = 1.2  # s of wall time it takes to swing back up

    def observe(self, now: float, inp: SceneInput) -> None:
        """Record the session's state at wall time ``now`` (s, monotonic)."""
        if self.samples and inp.t < self.samples[-1][1] - 1e-9:
            # reset: the log restarted (or was forked at a past step)
            self.samples.clear()
            self.pushes.clear()
            self.last_push_t = None
            self.wheel_prev = None
            self.wheel_shown = 0.0
        push_t = _num(inp.config, "push.t", math.inf)
        if not self.samples and push_t + _num(inp.config, "push.duration", 0.0) < inp.t:
            self.last_push_t = push_t  # over before this track began (a fork after a push): not drawn again
        if math.isfinite(push_t) and push_t != self.last_push_t:
            self.last_push_t = push_t
            self.pushes.append(
                _Push(push_t, _num(inp.config, "push.force", 0.0), max(1e-4, _num(inp.config, "push.duration", 0.025)))
            )
            del self.pushes[:-4]
        prev = self.samples[-1] if self.samples else None
        self.samples.append((now, inp.t, inp.theta1, inp.theta2, inp.tau, inp.theta2_dot))
        for p in self.pushes:
            if p.wall is None and inp.t >= p.t:
                if prev is not None and prev[1] < p.t and inp.t > prev[1]:
                    p.wall = prev[0] + (p.t - prev[1]) / (inp.t - prev[1]) * (now - prev[0])
                else:
                    p.wall = now
        # forget what can no longer be drawn
        horizon = now - self.delay - 1.0
        while len(self.samples) > 2 and self.samples[1][0] < horizon:
            self.samples.popleft()

    def state_at(self, wall: float) -> tuple[float, float, float, float, float]:
        """(t, theta1, theta2, tau, theta2_dot) at wall time ``wall``, linearly interpolated."""
        s = self.samples
        if not s:
            return (0.0, 0.0, 0.0, 0.0, 0.0)
        if wall <= s[0][0]:
            return s[0][1:]
        if wall >= s[-1][0]:
            return s[-1][1:]
        walls = [x[0] for x in s]
        i = bisect.bisect_right(walls, wall)
        a, b = s[i - 1], s[i]
        f = (wall - a[0]) / (b[0] - a[0]) if b[0] > a[0] else 1.0
        return tuple(a[k] + f * (b[k] - a[k]) for k in range(1, 6))  # type: ignore[return-value]

    def pose(self, now: float, geom: Geometry) -> Pose:
        """The frame to draw at wall time ``now``."""
        wall = now - self.delay
        t, th1, th2, tau, th2d = self.state_at(wall)
        # wheel: true angle, but never more than WHEEL_SPEED_CAP per frame, so that the marks
        # are seen turning the right way at any speed instead of strobing
        if self.wheel_prev is None:
            self.wheel_shown = th2
        else:
            d = th2 - self.wheel_prev
            self.wheel_shown += max(-WHEEL_SPEED_CAP, min(WHEEL_SPEED_CAP, d))
        self.wheel_prev = th2
        side = -1.0
        amount = 0.0  # 0: raised, 1: in contact with the body
        force = 0.0
        for p in self.pushes:
            if p.wall is None:
                continue
            side = -1.0 if p.force >= 0 else 1.0
            u = wall - p.wall  # displayed wall time since the impact, s
            if u < -self.swing_in:
                continue
            if u < 0:
                s = (u + self.swing_in) / self.swing_in
                amount = max(amount, 1.0 - math.cos(0.5 * math.pi * s))  # released from rest
            elif p.released is None and (t <= p.t + p.duration or u < MIN_CONTACT):
                amount = 1.0
                force = p.force
            else:
                if p.released is None:
                    p.released = u
                v = (u - p.released) / self.swing_back
                if v < 1.0:
                    amount = max(amount, 0.5 * (1.0 + math.cos(math.pi * v)))  # swings back up
        phi_contact = self.contact_angle(geom, th1, side)
        phi_raised = side * PHI_RAISED
        phi = phi_raised + amount * (phi_contact - phi_raised)
        return Pose(t, th1, self.wheel_shown, th2d, tau, side, phi, force)

    @staticmethod
    def contact_angle(geom: Geometry, theta1: float, side: float) -> float:
        """Rod angle at which the mass touches the body at the push height (rad)."""
        h = geom.push_height
        # contact point on the body's face towards the mass, pivot-relative (x, z)
        cx = h * math.sin(theta1) + side * (geom.body_w / 2 + geom.bob_r) * math.cos(theta1)
        cz = h * math.cos(theta1) - side * (geom.body_w / 2 + geom.bob_r) * math.sin(theta1)
        hx = side * geom.hammer_x
        hz = h + geom.hammer_len
        return math.atan2(cx - hx, hz - cz)


# ------------------------------------------------------------------------------ per client
class ClientScene:
    """The nodes of one client's scene and how a pose moves them."""

    def __init__(self, client: viser.ClientHandle, session: str, on_drag: perturb.Hook | None = None) -> None:
        self.client = client
        self.session = session
        self.on_drag = on_drag  # push by mouse (server/perturb.py)
        self.page: str | None = None  # the dashboard page this view is in (server/ghosts.py)
        self.geom: Geometry | None = None
        self.last: Pose | None = None
        self.h: dict[str, Any] = {}
        self.lock = threading.Lock()
        self.reframed = 0  # camera re-framings after a size change
        self.updates = 0  # poses sent (a still pendulum sends none)
        self.label_text = ""

    def build(self, geom: Geometry) -> None:
        """(Re)create every node for ``geom``; re-frame the camera when the testbed's size changed.

        The first build keeps the camera the frame's URL set (``initialCameraPosition``, the
        same :meth:`Geometry.camera`); a later one with another size (a preset or plant change)
        moves the camera to frame the new testbed, the user's orbit and zoom are then lost.
        """
        previous = self.geom
        if previous is not None and previous.camera() != geom.camera():
            self.frame_camera(geom)
        sc = self.client.scene
        with self.lock:
            for handle in self.h.values():
                with contextlib.suppress(Exception):
                    handle.remove()
            self.h.clear()
            g = geom
            H = g.pivot_height
            h = self.h
            h["grid"] = sc.add_grid(
                "/iwip/grid", width=3 * g.reach + 1, height=2.0, cell_size=0.1, section_size=0.5, position=(0, 0, 0)
            )
            h["base"] = sc.add_box(
                "/iwip/base",
                color=BASE,
                dimensions=(max(0.4, 1.4 * g.reach), 0.3, 0.02),
                position=(0.0, g.post_y + 0.04, 0.01),
            )
            post_h = H + 0.02
            h["post"] = sc.add_box(
                "/iwip/post", color=STEEL, dimensions=(0.03, 0.03, post_h), position=(0.0, g.post_y, post_h / 2)
            )
            axle_len = g.post_y - g.wheel_y
            h["axle"] = sc.add_cylinder(
                "/iwip/axle",
                radius=0.007,
                height=axle_len,
                color=STEEL,
                wxyz=Y_AXIS_CYLINDER,
                position=(0.0, (g.post_y + g.wheel_y) / 2, H),
            )
            # pendulum: frame at the pivot, rotated by theta1 about +y
            h["pendulum"] = sc.add_frame("/iwip/pendulum", show_axes=False, position=(0.0, 0.0, H))
            body_len = g.body_top - g.body_bottom
            h["body"] = sc.add_box(
                "/iwip/pendulum/body",
                color=BODY,
                dimensions=(g.body_w, g.body_d, body_len),
                position=(0.0, 0.0, (g.body_top + g.body_bottom) / 2),
            )
            if g.l < 0:
                h["cw"] = sc.add_box(
                    "/iwip/pendulum/counterweight",
                    color=COUNTERWEIGHT,
                    dimensions=(g.cw_size,) * 3,
                    position=(0.0, 0.0, g.l),
                )
            # the striker plate the mass hits: on the body at the push height, reaching back
            # into the mass's plane
            pad_d = g.body_d + 2 * g.bob_r
            h["impact"] = sc.add_box(
                "/iwip/pendulum/impact-pad",
                color=PUSH,
                dimensions=(g.body_w, pad_d, max(0.012, 1.2 * g.bob_r)),
                position=(0.0, pad_d / 2 - g.body_d / 2, g.push_height),
            )
            # wheel: frame at the axis, rotated by theta2 about +y relative to the body
            h["wheel"] = sc.add_frame("/iwip/pendulum/wheel", show_axes=False, position=(0.0, g.wheel_y, g.L1))
            ww = g.wheel_width
            h["rim"] = sc.add_cylinder(
                "/iwip/pendulum/wheel/rim",
                radius=g.r_outer,
                height=ww,
                color=RIM,
                radial_segments=48,
                wxyz=Y_AXIS_CYLINDER,
            )
            hub_r = g.r_inner if g.r_inner > 0 else 0.82 * g.r_outer
            h["hub"] = sc.add_cylinder(
                "/iwip/pendulum/wheel/hub",
                radius=hub_r,
                height=ww * 1.04,
                color=HUB,
                radial_segments=48,
                wxyz=Y_AXIS_CYLINDER,
            )
            face = -(ww * 0.52 + 0.002)  # the wheel's face towards the camera
            for i, (ang, col) in enumerate(((0.0, MARK), (2 * math.pi / 3, MARK2), (4 * math.pi / 3, MARK2))):
                r_mid = 0.55 * g.r_outer
                h[f"mark{i}"] = sc.add_box(
                    f"/iwip/pendulum/wheel/mark{i}",
                    color=col if i else MARK,
                    dimensions=(0.16 * g.r_outer, 0.004, 0.8 * g.r_outer),
                    wxyz=_quat_y(ang),
                    position=(r_mid * math.sin(ang), face, r_mid * math.cos(ang)),
                )
            h["dot"] = sc.add_cylinder(
                "/iwip/pendulum/wheel/dot",
                radius=0.13 * g.r_outer,
                height=0.006,
                color=MARK,
                wxyz=Y_AXIS_CYLINDER,
                position=(0.0, face - 0.001, 0.86 * g.r_outer),
            )
            h["torque"] = sc.add_line_segments(
                "/iwip/pendulum/torque",
                points=np.zeros((1, 2, 3), dtype=np.float32),
                colors=TORQUE,
                thickness=0.006,
                position=(0.0, g.wheel_y - ww / 2 - 0.01, g.L1),
            )
            # swinging mass on its gantry
            h["hammer_root"] = sc.add_frame(
                "/iwip/hammer", show_axes=False, position=(-g.hammer_x, g.hammer_y, g.hammer_z)
            )
            gy = g.post_y + 0.1 - g.hammer_y  # gantry post behind, relative to the mass's plane
            h["gantry"] = sc.add_box(
                "/iwip/hammer/gantry",
                color=STEEL,
                dimensions=(0.025, 0.025, g.hammer_z),
                position=(0.0, gy, -g.hammer_z / 2),
            )
            h["arm"] = sc.add_box(
                "/iwip/hammer/arm", color=STEEL, dimensions=(0.02, gy + 0.01, 0.02), position=(0.0, gy / 2, 0.0)
            )
            h["hammer"] = sc.add_frame("/iwip/hammer/swing", show_axes=False)
            h["rod"] = sc.add_cylinder(
                "/iwip/hammer/swing/rod",
                radius=0.004,
                height=g.hammer_len,
                color=STEEL,
                position=(0.0, 0.0, -g.hammer_len / 2),
            )
            h["bob"] = sc.add_icosphere(
                "/iwip/hammer/swing/bob", radius=g.bob_r, color=BOB, subdivisions=3, position=(0.0, 0.0, -g.hammer_len)
            )
            h["push"] = sc.add_arrows(
                "/iwip/push",
                points=np.array([[[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]]], dtype=np.float32),
                colors=PUSH,
                shaft_radius=0.006,
                head_radius=0.016,
                head_length=0.03,
                visible=False,
            )
            h["label"] = sc.add_label(
                "/iwip/label", "", position=(0.0, -0.25, 0.02), anchor="bottom-center", font_screen_scale=0.9
            )
            self.geom = geom
            self.last = None
            self.label_text = ""  # a new, empty label node: its text goes with the next pose
            if self.on_drag is not None:
                perturb.bind(self, self.on_drag)

    def frame_camera(self, geom: Geometry) -> None:
        """Point this client's camera at ``geom``'s testbed (:meth:`Geometry.camera`)."""
        pos, look = geom.camera()
        camera = self.client.camera
        with self.client.atomic():
            camera.position = pos  # moves the look-at point along: set it after
            camera.look_at = look
        self.reframed += 1

    def apply(self, geom: Geometry, pose: Pose, now: float) -> None:
        """Move the nodes to ``pose`` (rebuilding first if the geometry changed).

        Only what shows is sent: nothing while the pose stays within the visible thresholds
        of the last one drawn (a balanced pendulum: then viser's client draws nothing, which
        under software WebGL costs the page a read-back of the canvas per frame). The label
        shows the pose's numbers at their display resolution (not the ever-changing time:
        the page shows it), sent when it changes.
        """
        if geom != self.geom:
            self.build(geom)
        moved = not pose.close_to(self.last, tau_eps=VISIBLE_TAU * geom.torque_scale)
        if not moved:
            return
        deg = math.degrees(pose.theta1)
        text = f"θ1 = {deg:+.1f}°   wheel {pose.wheel_speed:+.1f} rad/s   τ = {pose.tau:+.2f} N m"
        g = geom
        h = self.h
        with self.lock, self.client.atomic():
            h["pendulum"].wxyz = _quat_y(pose.theta1)
            h["wheel"].wxyz = _quat_y(pose.wheel)
            h["torque"].points = torque_arc(pose.tau, g)
            h["hammer_root"].position = (pose.hammer_side * g.hammer_x, g.hammer_y, g.hammer_z)
            h["hammer"].wxyz = _quat_y(-pose.hammer_phi)
            if pose.push_force:
                # arrow ending at the impact point, along the push
                th = pose.theta1
                px = g.push_height * math.sin(th) + pose.hammer_side * (g.body_w / 2) * math.cos(th)
                pz = g.pivot_height + g.push_height * math.cos(th) - pose.hammer_side * (g.body_w / 2) * math.sin(th)
                length = min(0.35, 0.015 * abs(pose.push_force) + 0.06)
                y = g.wheel_y - g.wheel_width / 2 - 0.02
                start = (px + pose.hammer_side * length, y, pz)
                end = (px, y, pz)
                h["push"].points = np.array([[start, end]], dtype=np.float32)
                h["push"].visible = True
            elif self.last is None or self.last.push_force:
                h["push"].visible = False
            if text != self.label_text:
                self.label_text = text
                h["label"].text = text
        self.last = pose
        self.updates += 1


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


# ------------------------------------------------------------------------------ manager
@dataclass
class Ticket:
    """A proxied connection waiting for viser to report its client (see :meth:`SceneManager.expect`)."""

    session: str
    claimed: threading.Event = field(default_factory=threading.Event)
    client_id: int | None = None
    page: str | None = None  # the dashboard page whose 3D view this is (its ghosts)


class SceneManager:
    """Runs viser on 127.0.0.1 and one scene per connected client, each showing its session.

    ``reader(session_id)`` returns the session's :class:`SceneInput` (or None when the
    session does not exist); it is called from the display thread at ``hz``.
    """

    def __init__(
        self, reader: Reader, hz: float = 60.0, delay: float = 0.25, on_drag: perturb.Hook | None = None
    ) -> None:
        self.reader = reader
        self.on_drag = on_drag  # a drag on the pendulum pushes it (server/perturb.py)
        self.hz = hz
        self.delay = delay
        self.server: viser.ViserServer | None = None
        self.endpoint: PrivateEndpoint | None = None  # viser's private socket (no TCP port)
        self._views: dict[int, ClientScene] = {}
        self._tracks: dict[str, Track] = {}
        self._tickets: deque[Ticket] = deque()
        self._session_of: dict[int, str] = {}  # viser client id -> session id
        self._page_of: dict[int, str | None] = {}  # viser client id -> dashboard page id
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._start_lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self.frames = 0

    # lifecycle ------------------------------------------------------------------------
    def start(self) -> None:
        """Start viser (on a private Unix socket, :mod:`server.viser_socket`) and the display thread; idempotent."""
        with self._start_lock:
            if self.server is None:
                self._start()

    def _start(self) -> None:
        # viser prints a banner with its own address; users open the lab's, so keep it quiet
        with contextlib.redirect_stdout(io.StringIO()):
            server, endpoint = start_viser(label="IWIP Lab", verbose=False)
        server.gui.configure_theme(show_share_button=False, show_logo=False, control_width="small")
        server.gui.main_panel.minimize()
        server.scene.set_up_direction("+z")
        # Plain lights, no environment map and no shadows: where WebGL runs in software
        # (headless Chromium here) this doubles the page's frame rate, and costs little look.
        server.scene.configure_default_lights(enabled=False, cast_shadow=False)
        server.scene.configure_environment_map(None)
        server.scene.add_light_ambient("/lights/ambient", intensity=0.9)
        server.scene.add_light_directional("/lights/key", intensity=2.0, position=(-1.0, -2.0, 3.0), cast_shadow=False)

        # ViserServer.on_client_connect fires only once the client has sent its first camera
        # message, in no particular order among clients; the WebSocket layer under it reports
        # each connection right after its handshake, while the proxy holds its connect lock,
        # which is what ties a connection to the session the proxy announced. (A private
        # attribute of viser: pyproject pins viser==1.1.1.)
        infra = getattr(server, "_websock_server", None)
        if infra is None or not hasattr(infra, "on_client_connect"):
            server.stop()
            endpoint.remove()
            raise RuntimeError("viser's WebSocket layer is not where viser 1.1.1 has it: pin viser==1.1.1")
        infra.on_client_connect(self._on_handshake)
        server.on_client_connect(self._on_connect)
        server.on_client_disconnect(self._on_disconnect)
        self.server = server
        self.endpoint = endpoint
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="iwip-scene", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the display thread and viser (start may be called again)."""
        with self._start_lock:
            self._stop.set()
            if self._thread is not None:
                self._thread.join(timeout=2.0)
                self._thread = None
            if self.server is not None:
                with contextlib.suppress(Exception):
                    self.server.stop()
                self.server = None
            if self.endpoint is not None:
                self.endpoint.remove()
                self.endpoint = None
            with self._lock:
                self._views.clear()
                self._tracks.clear()
                self._tickets.clear()
                self._session_of.clear()
                self._page_of.clear()

    # client <-> session ---------------------------------------------------------------
    def expect(self, session: str, page: str | None = None) -> Ticket:
        """Announce that the next connection viser accepts belongs to ``session``.

        The proxy calls this just before it opens its upstream WebSocket to viser, one
        connection at a time, and waits on ``ticket.claimed``: viser's WebSocket layer calls
        :meth:`_on_handshake` for that connection, which takes the ticket.
        """
        ticket = Ticket(session, page=page)
        with self._lock:
            self._tickets.append(ticket)
        return ticket

    def cancel(self, ticket: Ticket) -> None:
        """Forget a ticket whose connection failed."""
        with self._lock, contextlib.suppress(ValueError):
            self._tickets.remove(ticket)

    async def wait_claimed(self, ticket: Ticket, timeout: float = 5.0) -> bool:
        """Wait (without blocking the event loop) until viser reported the ticket's client."""
        deadline = time.monotonic() + timeout
        while not ticket.claimed.is_set():
            if time.monotonic() > deadline:
                self.cancel(ticket)
                return False
            await asyncio.sleep(0.002)
        return True

    def sessions_of_clients(self) -> dict[int, str]:
        """viser client id -> session id of every connected client (for tests and status)."""
        with self._lock:
            return dict(self._session_of)

    def pages_of_clients(self) -> dict[int, str | None]:
        """viser client id -> dashboard page id of every connected client (for tests and status)."""
        with self._lock:
            return dict(self._page_of)

    def _on_handshake(self, conn: Any) -> None:
        """A WebSocket connection was accepted by viser (viser's thread, right after the handshake)."""
        with self._lock:
            ticket = self._tickets.popleft() if self._tickets else None
            session = ticket.session if ticket is not None else "default"
            self._session_of[int(conn.client_id)] = session
            self._page_of[int(conn.client_id)] = ticket.page if ticket is not None else None
        if ticket is not None:
            ticket.client_id = int(conn.client_id)
            ticket.claimed.set()

    def _on_connect(self, client: viser.ClientHandle) -> None:
        """viser reports a client ready (its first camera message): build its scene."""
        with self._lock:
            session = self._session_of.get(client.client_id, "default")
            page = self._page_of.get(client.client_id)
        view = ClientScene(client, session, on_drag=self.on_drag)
        view.page = page
        ghosts.page_connected(session, page, client.client_id)
        inp = self._read(session)
        if inp is not None:
            view.build(Geometry.from_config(inp.config))
        with self._lock:
            self._views[client.client_id] = view

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            view = self._views.pop(client.client_id, None)
            self._session_of.pop(client.client_id, None)
            self._page_of.pop(client.client_id, None)
        if view is not None:
            ghosts.page_disconnected(view.session, view.page, client.client_id)
        ghosts.forget(client.client_id)
        perturb.forget(client.client_id)

    # display --------------------------------------------------------------------------
    def _read(self, session: str) -> SceneInput | None:
        try:
            return self.reader(session)
        except Exception:  # a session being deleted or reset under us: skip this frame
            return None

    def _run(self) -> None:
        period = 1.0 / self.hz
        next_t = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            try:
                self.frame(now)
            except Exception as exc:  # never let the display thread die
                print(f"iwip scene: frame failed: {exc!r}")
            next_t += period
            pause = next_t - time.monotonic()
            if pause < 0:
                next_t = time.monotonic()
                pause = 0.0
            self._stop.wait(pause)

    def frame(self, now: float) -> None:
        """Draw one frame of every connected client at wall time ``now`` (s)."""
        with self._lock:
            views = list(self._views.values())
        by_session: dict[str, list[ClientScene]] = {}
        for v in views:
            by_session.setdefault(v.session, []).append(v)
        for session, group in by_session.items():
            inp = self._read(session)
            if inp is None:
                continue
            track = self._tracks.get(session)
            if track is None:
                track = self._tracks[session] = Track(self.delay, swing_in=self.delay)
            geom = Geometry.from_config(inp.config)
            if inp.still:
                pose = still_pose(inp, geom)
            else:
                track.observe(now, inp)
                pose = track.pose(now, geom)
            for v in group:
                with self._lock:
                    if self._views.get(v.client.client_id) is not v:
                        continue  # disconnected during this frame
                try:
                    v.apply(geom, pose, now)
                    perturb.draw(v.client, geom, pose.theta1, inp.config)  # a push by mouse, held
                    # other runs, faint, beside it, at the live run's time, in the page that asked
                    ghosts.draw(v.client, session, geom, pose.t, page=v.page, preset=inp.preset)
                except Exception as exc:
                    print(f"iwip scene: client {v.client.client_id} update failed: {exc!r}")
        for session in list(self._tracks):
            if session not in by_session:
                del self._tracks[session]
        self.frames += 1

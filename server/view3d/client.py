"""One browser client's scene: the testbed's viser nodes, built to a geometry and moved to a pose."""

from __future__ import annotations

import contextlib
import math
import threading
from typing import Any

import numpy as np
import viser

from server.sessions import perturb
from server.view3d import systems3d
from server.view3d.geometry import Geometry, torque_arc
from server.view3d.motion import Pose, Redraws
from server.view3d.systems3d import Y_AXIS_CYLINDER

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

_quat_y = systems3d.quat_y


def _add_stand(sc: viser.SceneApi, g: Geometry) -> dict[str, Any]:
    """The ground grid, the base, the post and the axle (m, in the scene's frame)."""
    h: dict[str, Any] = {}
    H = g.pivot_height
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
    return h


def _add_pendulum(sc: viser.SceneApi, g: Geometry) -> dict[str, Any]:
    """The pendulum's frame at the pivot (rotated by theta1 about +y), its body, counterweight and striker plate."""
    h: dict[str, Any] = {}
    H = g.pivot_height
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
    return h


def _add_wheel(sc: viser.SceneApi, g: Geometry) -> dict[str, Any]:
    """The wheel's frame at its axis (rotated by theta2 about +y relative to the body), rim, hub, marks and torque line."""
    h: dict[str, Any] = {}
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
    return h


def _add_hammer(sc: viser.SceneApi, g: Geometry) -> dict[str, Any]:
    """The swinging mass on its gantry."""
    h: dict[str, Any] = {}
    # swinging mass on its gantry
    h["hammer_root"] = sc.add_frame("/iwip/hammer", show_axes=False, position=(-g.hammer_x, g.hammer_y, g.hammer_z))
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
    return h


def _add_markers(sc: viser.SceneApi, g: Geometry) -> dict[str, Any]:
    """The push arrow (hidden until a push) and the text label."""
    h: dict[str, Any] = {}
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
    return h


class ClientScene:
    """The nodes of one client's scene and how a pose moves them."""

    def __init__(self, client: viser.ClientHandle, session: str, on_drag: perturb.Hook | None = None) -> None:
        self.client = client
        self.session = session
        self.on_drag = on_drag  # push by mouse (server/sessions/perturb.py)
        self.page: str | None = None  # the dashboard page this view is in (server/view3d/ghosts.py)
        self.geom: Geometry | None = None
        self.last: Pose | None = None
        self.redraws = Redraws()  # when a pose is sent (visibly changed, at most at the display rate)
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
            if geom.shape is not None:  # the TORA or the Acrobot (server/view3d/systems3d.py)
                self.h.update(systems3d.add_nodes(sc, geom.shape))
                self.h.update(_add_markers(sc, geom))
            else:
                for add in (_add_stand, _add_pendulum, _add_wheel, _add_hammer, _add_markers):
                    self.h.update(add(sc, geom))
            self.geom = geom
            self.last = None
            self.redraws = Redraws()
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
        under software WebGL costs the page a read-back of the canvas per frame), and at most
        DISPLAY_HZ poses a second (:class:`server.view3d.motion.Redraws`). The label
        shows the pose's numbers at their display resolution (not the ever-changing time:
        the page shows it), sent when it changes.
        """
        if geom != self.geom:
            self.build(geom)
        if not self.redraws.due(pose, now, geom):
            return
        if geom.shape is not None:
            self.apply_system(geom, geom.shape, pose)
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
            arrow = None
            if pose.push_force:
                # arrow ending at the impact point, along the push
                th = pose.theta1
                px = g.push_height * math.sin(th) + pose.hammer_side * (g.body_w / 2) * math.cos(th)
                pz = g.pivot_height + g.push_height * math.cos(th) - pose.hammer_side * (g.body_w / 2) * math.sin(th)
                y = g.wheel_y - g.wheel_width / 2 - 0.02
                arrow = push_arrow(px, y, pz, pose.hammer_side, pose.push_force)
            self._show(arrow, text, pose)

    def _show(self, arrow: np.ndarray | None, text: str, pose: Pose) -> None:
        """(Under the lock, in an atomic update) the push's ``arrow`` (None: hidden) and the label's ``text``; ``pose`` drawn."""
        h = self.h
        if arrow is not None:
            h["push"].points = arrow
            h["push"].visible = True
        elif self.last is None or self.last.push_force:
            h["push"].visible = False
        if text != self.label_text:
            self.label_text = text
            h["label"].text = text
        self.last = pose
        self.updates += 1

    def apply_system(self, geom: Geometry, shape: systems3d.SystemShape, pose: Pose) -> None:
        """Move the TORA's or the Acrobot's nodes to ``pose`` (its theta1 is q1, its wheel q2) and draw the push."""
        text = systems3d.label_text(shape, pose.theta1, pose.wheel, pose.tau)
        with self.lock, self.client.atomic():
            systems3d.pose_nodes(self.h, shape, pose.theta1, pose.wheel)
            arrow = None
            if pose.push_force:
                px, pz = shape.push_point(pose.theta1, geom.push_height)
                side = -1.0 if pose.push_force >= 0 else 1.0  # the arrow comes from the side it pushes from
                arrow = push_arrow(px, -0.05, pz, side, pose.push_force)
            self._show(arrow, text, pose)


def push_arrow(x: float, y: float, z: float, side: float, force: float) -> np.ndarray:
    """The push's arrow (1, 2, 3), float32, ending at (x, y, z) m, coming from ``side`` (-1: -x), longer with |force| (N)."""
    length = min(0.35, 0.015 * abs(force) + 0.06)
    return np.array([[(x + side * length, y, z), (x, y, z)]], dtype=np.float32)

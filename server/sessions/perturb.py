"""Push by mouse, MuJoCo-style: grab the pendulum in the 3D view and drag to push it.

A left-button drag on the body, its counterweight, its striker plate or the wheel (viser's
per-node ``on_drag``: ``start``, throttled ``update`` at about 20 Hz, ``end`` at release)
applies a horizontal force at the grabbed point, proportional to the horizontal drag:

- ``height`` (m): where the body was grabbed, measured from the pivot along the body
  (negative below it), fixed at the drag's start;
- ``force`` (N) = :func:`drag_gain` x the pointer's horizontal distance (m, along +x, the
  swing plane's horizontal) from the grabbed point, which follows the body as it moves;
  rounded to 0.01 N and capped at +-``F_MAX``; 0 at release.

Each change is one ``Session.hold_push`` call, i.e. a ``push`` event setting
``perturb.force`` / ``perturb.height`` at the next control-step boundary, so it is in the
log (``push_force``, ``disturbance``), the stream's events and the replay document, and
``--replay`` repeats it exactly. The calls are made on one worker thread, in order, never
on viser's event loop (a session's lock may be held by a step request for a while); if
the worker is behind, only the newest force per session is applied.

Every 3D view of the session draws the held force as an orange arrow from the grabbed
point, as long as the drag, with its value in N (:func:`draw`).
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

log = logging.getLogger("iwip.server")

F_MAX = 1e3  # N, the bound of perturb.force
DRAG_TORQUES = 0.5  # a drag as long as the pendulum's reach gives this many m0 g of torque at L1 (2.0 gave 20 N for an 80 px drag: issue 30)
DRAG_SPRING = (
    0.5  # the TORA: the held force moves the cart's rest point on its spring (F/k) by this fraction of the drag
)
HELD = (214, 51, 108)  # the arrow's colour, RGB 0-255 (unlike the swinging mass's orange push)

Apply = Callable[[str, float, float], None]
"""``apply(session_id, force_N, height_m)``: hold that push (``Session.hold_push``)."""


def drag_gain(geom: Any) -> float:
    """N per m of horizontal drag on the system of :class:`server.view3d.geometry.Geometry` ``geom``
    (the one place the mouse's push scale is chosen, per system):

    - the IWIP: a drag of the pendulum's whole reach gives ``DRAG_TORQUES`` x |m0 g| of torque
      when grabbed at L1 (m0 g: gravity's torque on the body lying flat);
    - the Acrobot: the same rule on its links: a drag of l1 + l2 gives ``DRAG_TORQUES`` x
      (m1 lc1 + m2 (l1 + lc2)) g when grabbed at the elbow, l1 (Spong's: 4.1 N/m);
    - the TORA, pushed on its cart: the held force moves the cart's rest point on its spring
      (F/k) by ``DRAG_SPRING`` x the drag, i.e. ``DRAG_SPRING`` x k (RTAC's: 93 N/m).
    """
    shape = getattr(geom, "shape", None)
    if shape is not None and shape.name == "tora":
        return DRAG_SPRING * shape.spring_k
    if shape is not None and shape.name == "acrobot":
        return DRAG_TORQUES * shape.gravity_torque / (shape.l1 * (shape.l1 + shape.l2))
    return DRAG_TORQUES * geom.torque_scale / (geom.L1 * geom.reach)


def drag_force(dx: float, geom: Any) -> float:
    """The force (N) of a horizontal drag of ``dx`` m (positive towards +x), rounded to 0.01 N."""
    if not math.isfinite(dx):
        return 0.0
    f = max(-F_MAX, min(F_MAX, drag_gain(geom) * dx))
    return round(f, 2) + 0.0  # no -0.0


def grab_height(point: tuple[float, float, float], theta1: float, pivot_height: float) -> float:
    """Distance (m) along the body from the pivot to the world ``point`` (x, y, z) when the
    pendulum is at ``theta1`` (rad): its projection on the body's axis, rounded to 1 mm."""
    x, _, z = point
    r = x * math.sin(theta1) + (z - pivot_height) * math.cos(theta1)
    return round(max(-10.0, min(10.0, r)), 3) + 0.0


class PerturbController:
    """Turns drags from the 3D view into held pushes of their sessions, in order, off viser's loop."""

    def __init__(self, apply: Apply) -> None:
        self.apply = apply
        self._lock = threading.Lock()
        self._pending: dict[str, tuple[float, float]] = {}  # session -> newest (force, height)
        self._applied: dict[str, tuple[float, float]] = {}  # session -> last applied
        self._order: list[str] = []
        self._wake = threading.Condition(self._lock)
        self._thread: threading.Thread | None = None
        self.applied_count = 0  # hold_push calls made (for tests and status)

    def drag(self, session: str, phase: str, force: float, height: float) -> None:
        """A drag's ``phase`` (start/update/end) with its ``force`` (N; 0 at the end) and
        grab ``height`` (m). Never blocks: the push is applied by the worker thread."""
        if phase == "end":
            force = 0.0
        with self._lock:
            if session not in self._pending:
                self._order.append(session)
            self._pending[session] = (force, height)
            if self._thread is None or not self._thread.is_alive():
                self._thread = threading.Thread(target=self._run, name="iwip-perturb", daemon=True)
                self._thread.start()
            self._wake.notify()

    def flush(self, timeout: float = 2.0) -> bool:
        """Wait until every drag so far is applied (tests); True if done within ``timeout`` s."""
        with self._lock:
            return self._wake.wait_for(lambda: not self._pending, timeout=timeout)

    def _run(self) -> None:
        while True:
            with self._lock:
                if not self._wake.wait_for(lambda: bool(self._pending), timeout=30.0):
                    self._thread = None
                    return
                session = self._order.pop(0)
                force, height = self._pending.pop(session)
                last = self._applied.get(session, (0.0, math.nan))
            if (force, height) != last and not (force == 0.0 and last[0] == 0.0):
                try:
                    self.apply(session, force, height)
                    self.applied_count += 1
                except Exception as exc:  # a deleted or diverged session: the drag does nothing
                    log.info("push by mouse on %s not applied: %s", session, exc)
            with self._lock:
                self._applied[session] = (force, height)
                self._wake.notify_all()


# ------------------------------------------------------------------------------ drawing
_drawn: dict[int, dict[str, Any]] = {}  # viser client id -> {"arrow", "label", "shown"}
_drawn_lock = threading.Lock()


def draw(client: Any, geom: Any, theta1: float, config: Mapping[str, Any]) -> None:
    """Draw (or hide) the held push of ``config`` in one viser client, on the pendulum drawn at
    ``theta1`` (rad): an arrow from the grabbed point as long as the drag, and its value in N."""
    try:
        force = float(config.get("perturb.force", 0.0))
        height = float(config.get("perturb.height", 0.25))
    except (TypeError, ValueError):
        force, height = 0.0, 0.25
    cid = int(client.client_id)
    with _drawn_lock:
        nodes = _drawn.get(cid)
    if not force:
        if nodes is not None and nodes["shown"]:
            nodes["arrow"].visible = False
            nodes["label"].visible = False
            nodes["shown"] = False
        return
    sc = client.scene
    if nodes is None:
        nodes = {
            "arrow": sc.add_arrows(
                "/perturb/arrow",
                points=np.zeros((1, 2, 3), dtype=np.float32),
                colors=HELD,
                shaft_radius=0.005,
                head_radius=0.014,
                head_length=0.028,
            ),
            "label": sc.add_label("/perturb/label", "", anchor="bottom-center", font_screen_scale=0.9),
            "shown": False,
            "last": None,
        }
        with _drawn_lock:
            _drawn[cid] = nodes
    key = (round(theta1, 5), force, height)
    if nodes["shown"] and nodes["last"] == key:
        return
    length = force / drag_gain(geom)
    if abs(length) < 0.03:
        length = math.copysign(0.03, force)
    shape = getattr(geom, "shape", None)  # the TORA's or the Acrobot's (server/view3d/systems3d.py): theta1 is q1
    if shape is not None:
        y, (px, pz) = -0.06, shape.push_point(theta1, height)
    else:
        y = geom.wheel_y - geom.wheel_width / 2 - 0.03  # in front of the wheel, towards the camera
        px = height * math.sin(theta1)
        pz = geom.pivot_height + height * math.cos(theta1)
    end = (px + length, y, pz)
    with client.atomic():
        nodes["arrow"].points = np.array([[(px, y, pz), end]], dtype=np.float32)
        nodes["label"].position = (end[0], end[1], end[2] + 0.02)
        nodes["label"].text = f"{force:+.1f} N"
        nodes["arrow"].visible = True
        nodes["label"].visible = True
    nodes["shown"] = True
    nodes["last"] = key


def forget(client_id: int) -> None:
    """Drop what was drawn for a disconnected viser client."""
    with _drawn_lock:
        nodes = _drawn.pop(int(client_id), None)
    if nodes is not None:
        for name in ("arrow", "label"):
            with contextlib.suppress(Exception):
                nodes[name].remove()


def drag_targets(handles: Mapping[str, Any]) -> list[Any]:
    """The nodes of a client's pendulum that can be grabbed (body, counterweight, pad, wheel)."""
    return [handles[k] for k in ("body", "cw", "impact", "rim", "hub") if k in handles]


Hook = Callable[[str, str, float, float], None]
"""``hook(session_id, phase, force_N, height_m)``: :meth:`PerturbController.drag`."""


def bind(view: Any, hook: Hook) -> None:
    """Make ``view``'s pendulum (a :class:`server.view3d.scene.ClientScene`, just built) draggable."""
    grab: dict[str, float] = {"height": 0.25}

    async def on_drag(event: Any) -> None:  # async: viser runs these in order on its loop
        geom = view.geom
        if geom is None:
            return
        if event.phase == "start":
            theta1 = view.last.theta1 if view.last is not None else 0.0
            grab["height"] = grab_height(tuple(event.start_position), theta1, geom.pivot_height)
            force = 0.0
        else:
            force = drag_force(float(event.end_position[0]) - float(event.start_position[0]), geom)
        hook(view.session, str(event.phase), force, grab["height"])

    for handle in drag_targets(view.h):
        handle.on_drag(on_drag)

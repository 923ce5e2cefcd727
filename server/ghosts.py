"""Ghost pendulums: a compare result's runs drawn faintly beside a session's live pendulum.

``POST /api/sessions/{id}/ghosts`` with a compare result id (``POST /api/compare``) makes
every 3D view of that session draw one semi-transparent pendulum per compared controller,
side by side along -x/+x next to the live one, each following its own trace (theta1 in
rad, theta2 in rad) in a loop: the time shown is the wall time since the ghosts were set,
modulo the compare's duration (s). ``DELETE`` removes them. The registry is per session id
and in memory; the scene calls :func:`draw` once per client and frame
(``server/scene.py``, ``SceneManager.frame``).
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

GHOST = (134, 142, 150)  # grey, RGB 0-255 (unlike the live body's blue)
GHOST_WHEEL = (173, 181, 189)
OPACITY = 0.3
SPACING = 0.32  # m between neighbouring pendulums along x


@dataclass
class GhostSet:
    """The ghosts of one session: a compare result's traces and when they were set."""

    result_id: str
    runs: list[dict[str, Any]]  # {"controller", "t": array s, "theta1": rad, "theta2": rad}
    duration: float  # s, the loop's period
    started: float = field(default_factory=time.monotonic)  # wall time, s
    version: int = 0

    def at(self, now: float) -> tuple[float, list[tuple[float, float]]]:
        """(loop time s, [(theta1, theta2) rad per run]) at wall time ``now`` (s)."""
        t = (now - self.started) % self.duration if self.duration > 0 else 0.0
        out = []
        for run in self.runs:
            out.append((float(np.interp(t, run["t"], run["theta1"])), float(np.interp(t, run["t"], run["theta2"]))))
        return t, out


_lock = threading.Lock()
_sets: dict[str, GhostSet] = {}
_versions = iter(range(1, 1 << 62))
# per viser client: (version of the set drawn, its node handles)
_drawn: dict[int, tuple[int, list[dict[str, Any]]]] = {}  # keyed by viser client id
frames_drawn: dict[str, int] = {}  # session id -> frames drawn with ghosts (for status and tests)


def set_ghosts(session: str, result: dict[str, Any]) -> GhostSet:
    """Show ``result``'s runs (a ``POST /api/compare`` answer) as ghosts of ``session``."""
    runs = []
    for run in result["runs"]:
        tr = run["trace"]
        runs.append(
            {
                "controller": run["controller"],
                "t": np.asarray(tr["t"], dtype=float),
                "theta1": np.asarray(tr["theta1"], dtype=float),
                "theta2": np.asarray(tr.get("theta2", np.zeros(len(tr["t"]))), dtype=float),
            }
        )
    with _lock:
        gs = GhostSet(str(result["id"]), runs, float(result["duration"]), version=next(_versions))
        _sets[session] = gs
        frames_drawn[session] = 0
    return gs


def clear_ghosts(session: str) -> bool:
    """Remove ``session``'s ghosts; True if there were any."""
    with _lock:
        frames_drawn.pop(session, None)
        return _sets.pop(session, None) is not None


def ghosts_of(session: str) -> GhostSet | None:
    """``session``'s ghosts, if any."""
    with _lock:
        return _sets.get(session)


def status(session: str) -> dict[str, Any]:
    """``{"result", "controllers", "duration", "frames"}`` of ``session``'s ghosts (result None: none)."""
    gs = ghosts_of(session)
    with _lock:
        frames = frames_drawn.get(session, 0)
    if gs is None:
        return {"result": None, "controllers": [], "duration": None, "frames": 0}
    return {
        "result": gs.result_id,
        "controllers": [r["controller"] for r in gs.runs],
        "duration": gs.duration,
        "frames": frames,
    }


def _offset(i: int) -> float:
    """x (m) of ghost ``i``: alternately right and left of the live pendulum, further out."""
    k = i // 2 + 1
    return SPACING * k * (1 if i % 2 == 0 else -1)


def _remove(nodes: list[dict[str, Any]]) -> None:
    for group in nodes:
        for handle in group.values():
            with contextlib.suppress(Exception):
                handle.remove()


def _build(client: Any, geom: Any, gs: GhostSet) -> list[dict[str, Any]]:
    sc = client.scene
    cyl = tuple(float(v) for v in _y_cylinder())
    nodes = []
    for i, run in enumerate(gs.runs):
        base = f"/ghosts/{i}"
        frame = sc.add_frame(base, show_axes=False, position=(_offset(i), 0.0, geom.pivot_height))
        body_len = geom.body_top - geom.body_bottom
        body = sc.add_box(
            f"{base}/body",
            color=GHOST,
            opacity=OPACITY,
            dimensions=(geom.body_w, geom.body_d, body_len),
            position=(0.0, 0.0, (geom.body_top + geom.body_bottom) / 2),
            cast_shadow=False,
        )
        wheel = sc.add_frame(f"{base}/wheel", show_axes=False, position=(0.0, geom.wheel_y, geom.L1))
        rim = sc.add_cylinder(
            f"{base}/wheel/rim",
            radius=geom.r_outer,
            height=geom.wheel_width,
            color=GHOST_WHEEL,
            opacity=OPACITY,
            wxyz=cyl,
            cast_shadow=False,
        )
        mark = sc.add_box(
            f"{base}/wheel/mark",
            color=GHOST,
            opacity=min(1.0, 2 * OPACITY),
            dimensions=(0.16 * geom.r_outer, geom.wheel_width * 1.1, 0.8 * geom.r_outer),
            position=(0.0, 0.0, 0.55 * geom.r_outer),
        )
        label = sc.add_label(
            f"/ghosts/label{i}", str(run["controller"]), position=(_offset(i), -0.2, 0.02), anchor="bottom-center"
        )
        nodes.append({"frame": frame, "body": body, "wheel": wheel, "rim": rim, "mark": mark, "label": label})
    return nodes


def _y_cylinder() -> tuple[float, float, float, float]:
    """A cylinder's +z turned onto +y (as ``scene.Y_AXIS_CYLINDER``)."""
    a = -math.pi / 4
    return (math.cos(a), math.sin(a), 0.0, 0.0)


def _quat_y(angle: float) -> tuple[float, float, float, float]:
    return (math.cos(angle / 2), 0.0, math.sin(angle / 2), 0.0)


def draw(client: Any, session: str, geom: Any, now: float) -> None:
    """Draw (or remove) ``session``'s ghosts in one viser client at wall time ``now`` (s).

    ``geom`` is the live pendulum's :class:`server.scene.Geometry` (the ghosts share it).
    """
    gs = ghosts_of(session)
    cid = int(client.client_id)
    drawn = _drawn.get(cid)
    if gs is None:
        if drawn is not None:
            _remove(drawn[1])
            del _drawn[cid]
        return
    if drawn is None or drawn[0] != gs.version:
        if drawn is not None:
            _remove(drawn[1])
        drawn = (gs.version, _build(client, geom, gs))
        _drawn[cid] = drawn
    _, states = gs.at(now)
    with client.atomic():
        for nodes, (th1, th2) in zip(drawn[1], states, strict=True):
            nodes["frame"].wxyz = _quat_y(th1)
            nodes["wheel"].wxyz = _quat_y(th2)
    with _lock:
        if session in _sets:
            frames_drawn[session] = frames_drawn.get(session, 0) + 1


def forget(client_id: int) -> None:
    """Drop what was drawn for a disconnected viser client."""
    _drawn.pop(int(client_id), None)

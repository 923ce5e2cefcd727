"""Ghost pendulums: other runs drawn faintly beside a session's live pendulum in the 3D view.

On the TORA and the Acrobot the ghosts are drawn as the system (``server/view3d/systems3d.py``:
the cart, spring and rotor; the two links), in the ghosts' colour and opacity, each on a
parallel track behind the live one; their traces' theta1, theta2 are the system's q1, q2.

Two kinds, both set with ``POST /api/sessions/{id}/ghosts`` (``server/api/ghosts.py``):

- ``compare``: a compare result's runs (``POST /api/compare``), one ghost per controller,
  looping over the compare's duration;
- ``reference``: a stored run of the run library kept as a reference (the page's runs
  drawer), one ghost that holds its last pose after its end.

Time: a ghost shows its run at the **live run's time** ``t`` (s), the simulation time the
live pendulum is drawn at (``server/view3d/motion.py``, ``Pose.t``), never the wall clock: a paused
run has paused ghosts, a reset restarts them with it, a scrubbed view moves them with it
(compare ghosts at ``t`` modulo their duration).

Lifetime: a ghost set belongs to the page that asked for it (``page``: the page's random id,
also in its 3D view's address ``/viser/<session>/p/<page>/``) and is drawn only in that
page's 3D views. It ends

- when that page is gone: no 3D view of it connected for ``ORPHAN_GRACE`` s (a reload
  or a briefly hidden 3D view keeps it; the page also deletes its ghosts when it unloads);
- when the session's preset changes (the ghosts were of another scenario);
- when the session is deleted (``server/auth/privacy.py``);
- on ``DELETE /api/sessions/{id}/ghosts`` from any page (all of the session's ghosts, or
  one page's with ``?page=``).

A set without a page (an API client) is drawn in every 3D view of the session and ends only
with the preset change, the session or a DELETE. The registry is in memory; the clock is
injectable (:func:`set_clock`) for tests.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from server.view3d import systems3d
from server.view3d.geometry import framing_camera

GHOST = (134, 142, 150)  # grey, RGB 0-255 (unlike the live body's blue)
GHOST_WHEEL = (173, 181, 189)
REFERENCE = (214, 51, 108)  # a kept reference run: magenta, as the plots' reference trace
OPACITY = 0.3
SPACING = 0.32  # m between neighbouring pendulums along x
ORPHAN_GRACE = 20.0  # s a page's ghosts outlive its last 3D view
MAX_SETS = 16  # ghost sets per session (pages x kinds): a new one beyond ends the oldest
KINDS = ("compare", "reference")

_clock: Callable[[], float] = time.monotonic


def set_clock(clock: Callable[[], float]) -> None:
    """Use ``clock`` (s, monotonic) for the page lifetimes (tests pass a fake one)."""
    global _clock
    _clock = clock


@dataclass
class GhostSet:
    """One page's ghosts of one kind in one session: traces (t s, theta1 rad, theta2 rad)."""

    session: str
    page: str | None
    kind: str  # "compare" or "reference"
    source: str  # compare result id or run id
    runs: list[dict[str, Any]]  # {"label", "t": array s, "theta1": rad, "theta2": rad}
    duration: float  # s: the compare's loop period, or the reference run's length
    preset: str | None  # the session's preset when the ghosts were set
    version: int = 0
    frames: int = 0
    shown_t: float | None = None  # the run time last drawn, s
    created: float = field(default_factory=lambda: _clock())

    @property
    def loops(self) -> bool:
        """Compare ghosts loop over their duration; a reference run holds its last pose."""
        return self.kind == "compare"

    def run_time(self, t_live: float) -> float:
        """The ghosts' time (s) when the live run is at ``t_live`` s."""
        if not math.isfinite(t_live) or t_live < 0:
            return 0.0
        if self.loops:
            return t_live % self.duration if self.duration > 0 else 0.0
        return min(t_live, self.duration)

    def at(self, t_live: float) -> tuple[float, list[tuple[float, float]]]:
        """(run time s, [(theta1, theta2) rad per run]) when the live run is at ``t_live`` s."""
        t = self.run_time(t_live)
        out = []
        for run in self.runs:
            if run["t"].size == 0:
                out.append((0.0, 0.0))
                continue
            out.append((float(np.interp(t, run["t"], run["theta1"])), float(np.interp(t, run["t"], run["theta2"]))))
        return t, out

    def to_json(self) -> dict[str, Any]:
        """The set as ``GET /api/sessions/{id}/ghosts`` lists it."""
        return {
            "page": self.page,
            "kind": self.kind,
            "source": self.source,
            "labels": [r["label"] for r in self.runs],
            "duration": self.duration,
            "frames": self.frames,
            "t": self.shown_t,
        }


_lock = threading.Lock()
_sets: dict[tuple[str, str | None, str], GhostSet] = {}  # (session, page, kind) -> set
_versions = itertools.count(1)
_pages: dict[tuple[str, str], set[int]] = {}  # (session, page) -> connected viser client ids
_page_seen: dict[tuple[str, str], float] = {}  # (session, page) -> when its last 3D view left
# per viser client: {(session, page, kind): (version drawn, node handles)}
_drawn: dict[int, dict[tuple[str, str | None, str], tuple[int, list[dict[str, Any]]]]] = {}
_framed: dict[int, int] = {}  # per viser client: how many ghosts its camera was last framed for


def trace(label: str, t: Iterable[float], theta1: Iterable[float], theta2: Iterable[float] | None) -> dict[str, Any]:
    """One ghost's trace: times (s, increasing) and angles (rad); NaN angles drawn as 0."""
    ta = np.asarray(list(t), dtype=float)
    th1 = np.nan_to_num(np.asarray(list(theta1), dtype=float))
    th2 = np.zeros(ta.size) if theta2 is None else np.nan_to_num(np.asarray(list(theta2), dtype=float))
    return {"label": str(label), "t": ta, "theta1": th1, "theta2": th2}


def set_ghosts(
    session: str,
    runs: list[dict[str, Any]],
    *,
    kind: str,
    source: str,
    duration: float,
    page: str | None = None,
    preset: str | None = None,
) -> GhostSet:
    """Show ``runs`` (:func:`trace`) as ``page``'s ghosts of ``kind`` in ``session`` (replacing
    that page's previous ones of that kind)."""
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}")
    gs = GhostSet(session, page, kind, source, runs, float(duration), preset, version=next(_versions))
    with _lock:
        _sets[(session, page, kind)] = gs
        if page is not None and not _pages.get((session, page)):
            _page_seen.setdefault((session, page), _clock())
        mine = sorted((k for k in _sets if k[0] == session), key=lambda k: _sets[k].version)
        for k in mine[:-MAX_SETS]:
            del _sets[k]
        # forget when pages without ghosts or views left (the bookkeeping stays bounded)
        now = _clock()
        for key, left in list(_page_seen.items()):
            if now - left > 2 * ORPHAN_GRACE and not any(k[0] == key[0] and k[1] == key[1] for k in _sets):
                del _page_seen[key]
    return gs


def set_compare(session: str, result: dict[str, Any], page: str | None = None, preset: str | None = None) -> GhostSet:
    """Show a ``POST /api/compare`` answer's runs as ghosts (one per controller)."""
    runs = [
        trace(r["controller"], r["trace"]["t"], r["trace"]["theta1"], r["trace"].get("theta2")) for r in result["runs"]
    ]
    return set_ghosts(
        session, runs, kind="compare", source=str(result["id"]), duration=result["duration"], page=page, preset=preset
    )


def clear_ghosts(session: str, page: str | None = None, kind: str | None = None, every_page: bool = True) -> int:
    """Remove ``session``'s ghosts: all of them (``every_page``), or only ``page``'s; of one
    ``kind`` or all. Returns how many sets went."""
    with _lock:
        keys = [k for k in _sets if k[0] == session and (every_page or k[1] == page) and (kind is None or k[2] == kind)]
        for k in keys:
            del _sets[k]
        return len(keys)


def sets_of(session: str) -> list[GhostSet]:
    """``session``'s ghost sets, oldest first."""
    with _lock:
        return sorted((gs for k, gs in _sets.items() if k[0] == session), key=lambda g: g.version)


def prune(session: str, preset: str | None) -> None:
    """End ``session``'s ghosts of another preset than ``preset`` and those of gone pages."""
    now = _clock()
    with _lock:
        for key, gs in list(_sets.items()):
            if key[0] != session:
                continue
            if gs.preset != preset:
                del _sets[key]
                continue
            if gs.page is not None and not _pages.get((session, gs.page)):
                left = _page_seen.get((session, gs.page), gs.created)
                if now - max(left, gs.created) > ORPHAN_GRACE:
                    del _sets[key]


def status(session: str, preset: str | None = None, prune_first: bool = True) -> dict[str, Any]:
    """``{"ghosts": [...], "result", "controllers", "duration", "frames"}`` of ``session``: every
    set (any page's), and for the compare ghosts the newest compare set's fields (result None:
    none)."""
    if prune_first:
        prune(session, preset)
    sets = sets_of(session)
    compare = [g for g in sets if g.kind == "compare"]
    newest = compare[-1] if compare else None
    return {
        "ghosts": [g.to_json() for g in sets],
        "result": newest.source if newest else None,
        "controllers": [r["label"] for r in newest.runs] if newest else [],
        "duration": newest.duration if newest else None,
        "frames": sum(g.frames for g in sets),
    }


# ------------------------------------------------------------------------------ pages
def page_connected(session: str, page: str | None, client_id: int) -> None:
    """A 3D view of ``page`` (viser client ``client_id``) connected to ``session``."""
    if page is None:
        return
    with _lock:
        _pages.setdefault((session, page), set()).add(int(client_id))


def page_disconnected(session: str, page: str | None, client_id: int) -> None:
    """A 3D view of ``page`` left: its ghosts end ``ORPHAN_GRACE`` s after its last view."""
    if page is None:
        return
    with _lock:
        clients = _pages.get((session, page))
        if clients is not None:
            clients.discard(int(client_id))
            if not clients:
                del _pages[(session, page)]
                _page_seen[(session, page)] = _clock()


# ------------------------------------------------------------------------------ drawing
def _offset(i: int) -> float:
    """x (m) of ghost ``i``: alternately right and left of the live pendulum, further out."""
    k = i // 2 + 1
    return SPACING * k * (1 if i % 2 == 0 else -1)


def _remove(nodes: list[dict[str, Any]]) -> None:
    for group in nodes:
        for name, handle in group.items():
            if not name.startswith("_"):
                with contextlib.suppress(Exception):
                    handle.remove()


def _build_system(client: Any, shape: systems3d.SystemShape, gs: GhostSet, first: int) -> list[dict[str, Any]]:
    """``gs``'s ghosts as the TORA or the Acrobot of ``shape`` (server/view3d/systems3d.py), faded
    as the IWIP's ghosts, each on its own track behind the live one (``systems3d.ghost_spacing``)."""
    sc = client.scene
    colour = REFERENCE if gs.kind == "reference" else GHOST
    nodes = []
    for j, run in enumerate(gs.runs):
        y = systems3d.ghost_spacing(shape) * (first + j + 1)
        base = f"/ghosts/{gs.version}/{j}"
        frame = sc.add_frame(base, show_axes=False, position=(0.0, y, 0.0))
        look = systems3d.Look(root=base, colour=colour, opacity=OPACITY, grid=False)
        parts = systems3d.add_nodes(sc, shape, look)
        text = f"reference: {run['label']}" if gs.kind == "reference" else str(run["label"])
        label = sc.add_label(f"/ghosts/label{gs.version}-{j}", text, position=(0.0, y, 0.02), anchor="bottom-center")
        nodes.append({"frame": frame, **parts, "label": label, "_shape": shape})
    return nodes


def _build(client: Any, geom: Any, gs: GhostSet, first: int) -> list[dict[str, Any]]:
    if geom.shape is not None:  # the TORA or the Acrobot: drawn as the system, not as a pendulum
        return _build_system(client, geom.shape, gs, first)
    sc = client.scene
    cyl = _y_cylinder()
    color = REFERENCE if gs.kind == "reference" else GHOST
    nodes = []
    for j, run in enumerate(gs.runs):
        i = first + j
        base = f"/ghosts/{gs.version}/{j}"
        frame = sc.add_frame(base, show_axes=False, position=(_offset(i), 0.0, geom.pivot_height))
        body_len = geom.body_top - geom.body_bottom
        body = sc.add_box(
            f"{base}/body",
            color=color,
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
            color=color,
            opacity=min(1.0, 2 * OPACITY),
            dimensions=(0.16 * geom.r_outer, geom.wheel_width * 1.1, 0.8 * geom.r_outer),
            position=(0.0, 0.0, 0.55 * geom.r_outer),
        )
        text = f"reference: {run['label']}" if gs.kind == "reference" else str(run["label"])
        label = sc.add_label(
            f"/ghosts/label{gs.version}-{j}", text, position=(_offset(i), -0.2, 0.02), anchor="bottom-center"
        )
        nodes.append({"frame": frame, "body": body, "wheel": wheel, "rim": rim, "mark": mark, "label": label})
    return nodes


def _y_cylinder() -> tuple[float, float, float, float]:
    """A cylinder's +z turned onto +y (as ``scene_client.Y_AXIS_CYLINDER``)."""
    a = -math.pi / 4
    return (math.cos(a), math.sin(a), 0.0, 0.0)


def _quat_y(angle: float) -> tuple[float, float, float, float]:
    return (math.cos(angle / 2), 0.0, math.sin(angle / 2), 0.0)


def draw(
    client: Any, session: str, geom: Any, t_live: float, page: str | None = None, preset: str | None = None
) -> None:
    """Draw (or remove) the ghosts a viser client of ``page`` shows for ``session`` when the
    live run is drawn at ``t_live`` s (``geom``: the live pendulum's
    :class:`server.view3d.scene.Geometry`, which the ghosts share; ``preset``: the session's)."""
    prune(session, preset)
    cid = int(client.client_id)
    with _lock:
        wanted = {k: gs for k, gs in _sets.items() if k[0] == session and (k[1] is None or k[1] == page)}
        drawn = _drawn.setdefault(cid, {})
    for key in [k for k in drawn if k not in wanted or drawn[k][0] != wanted[k].version]:
        _remove(drawn.pop(key)[1])
    first = 0
    for key in sorted(wanted, key=lambda k: wanted[k].version):
        first += _draw_set(client, geom, drawn, key, wanted[key], first, t_live)
    if _framed.get(cid, 0) != first:  # ghosts came or went: the camera frames them all (none: the testbed)
        _frame(client, geom, first)
        _framed[cid] = first


def _draw_set(client: Any, geom: Any, drawn: dict[Any, Any], key: Any, gs: GhostSet, first: int, t_live: float) -> int:
    """Draw ghost set ``gs`` (its pendulums from the ``first``-th place on) at the live time ``t_live``;
    returns how many pendulums it has."""
    if key not in drawn:
        drawn[key] = (gs.version, _build(client, geom, gs, first))
    t, states = gs.at(t_live)
    nodes_of = drawn[key][1]
    if nodes_of and nodes_of[0].get("_states") != states:  # unchanged (paused): nothing sent, nothing redrawn
        with client.atomic():
            for nodes, (th1, th2) in zip(nodes_of, states, strict=True):
                if "_shape" in nodes:  # the TORA's (q1 the cart's x, m) or the Acrobot's (q1, q2 rad)
                    systems3d.pose_nodes(nodes, nodes["_shape"], th1, th2)
                    continue
                nodes["frame"].wxyz = _quat_y(th1)
                nodes["wheel"].wxyz = _quat_y(th2)
        nodes_of[0]["_states"] = states
    with _lock:
        gs.frames += 1
        gs.shown_t = t
    return len(gs.runs)


def _frame(client: Any, geom: Any, count: int) -> None:
    """Point ``client``'s camera at the testbed and its ``count`` ghosts (:func:`framing_camera`
    for the client's own field of view and aspect; none, or the TORA's and the Acrobot's ghosts
    behind the live system: :meth:`Geometry.camera`)."""
    camera = client.camera
    if count and geom.shape is None:
        pos, look = framing_camera(geom, [_offset(i) for i in range(count)], camera.fov, camera.aspect)
    else:
        pos, look = geom.camera()
    with client.atomic():
        camera.position = pos  # moves the look-at point along: set it after
        camera.look_at = look


def forget(client_id: int) -> None:
    """Drop what was drawn for a disconnected viser client."""
    _drawn.pop(int(client_id), None)
    _framed.pop(int(client_id), None)

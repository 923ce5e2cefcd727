"""A standalone recording of a run: ONE HTML file that plays the 3D and the plots back offline.

The file holds everything it needs: the run's rows (``RECORD_COLUMNS``, every k-th control
step so that at most ``MAX_POINTS`` rows are kept, plus the last; float64, base64), the
pendulum's drawn sizes (:class:`server.view3d.scene.Geometry`), its events, uPlot (inlined from
``web/node_modules/uplot``) and a small player (``web/recording/player.js``): a canvas
drawing of the testbed in perspective (drag to orbit), the plots of theta1, the torque and
the push force, and one time slider with play/pause and 0.1x-10x speed, both following the
same time. It opens from ``file://`` with no network.

Why not viser's serialised scene (``ViserServer.get_scene_serializer().as_html()``, viser
1.1.1)? It embeds viser's whole client (about 800 KB) with its own playback clock and no way
for the page to seek it, so the plots and the 3D could not share one time slider; and
recording it means replaying the run through a live viser server. The drawing here is the
same testbed (the same :class:`Geometry`), without viser.
"""

from __future__ import annotations

import base64
import html
import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import asdict
from functools import lru_cache
from typing import Any, NamedTuple

import numpy as np

from server.settings import WEB_DIR
from server.view3d.geometry import Geometry
from server.view3d.motion import PHI_RAISED
from sim_core.engine import layout as Lo

RECORD_COLUMNS = ("t", "theta1", "theta2", "theta2_dot", "tau", "push_force", "theta1d")
MAX_POINTS = 20_000  # rows kept in a recording (about 1.5 MB of HTML at most)


class RecordingError(RuntimeError):
    """The recording cannot be made (its assets are missing)."""


@lru_cache(maxsize=1)
def _assets() -> tuple[str, str, str, str]:
    """(uPlot JS, uPlot CSS, player JS, player CSS), read once."""
    uplot = WEB_DIR / "node_modules" / "uplot" / "dist"
    player = WEB_DIR / "recording"
    paths = (uplot / "uPlot.iife.min.js", uplot / "uPlot.min.css", player / "player.js", player / "player.css")
    missing = [str(p) for p in paths if not p.is_file()]
    if missing:
        raise RecordingError(f"missing {', '.join(missing)} (uPlot: run `./lab start`, it runs npm ci in web/)")
    texts = tuple(p.read_text(encoding="utf-8") for p in paths)
    return texts[0], texts[1], texts[2], texts[3]


def stride_for(n_steps: int, max_points: int = MAX_POINTS) -> int:
    """Every how many control steps a row is kept so that at most ``max_points`` rows are."""
    return max(1, math.ceil(n_steps / max(1, max_points - 1)))


class GridPart(NamedTuple):
    """Rows of some blocks on a recording's grid (steps ``first_step + j * stride``, copied) and
    their last row with its step (None: no row)."""

    rows: np.ndarray
    last: tuple[int, np.ndarray] | None


def on_grid(blocks: Iterable[tuple[int, np.ndarray]], first_step: int, stride: int) -> GridPart:
    """The rows of ``(first_step, rows)`` blocks (``RECORD_COLUMNS``) on the grid of ``stride`` from ``first_step``."""
    parts: list[np.ndarray] = []
    last: tuple[int, np.ndarray] | None = None
    for a, rows in blocks:
        if rows.shape[0]:
            parts.append(rows[(-(a - first_step)) % stride :: stride].copy())  # (a view would keep the block)
            last = (a + rows.shape[0] - 1, rows[-1].copy())
    return GridPart(np.concatenate(parts) if parts else np.empty((0, len(RECORD_COLUMNS))), last)


def joined(parts: Iterable[GridPart], first_step: int, stride: int) -> np.ndarray:
    """The rows of consecutive ``parts`` in order, then the last row of all when it is off the grid."""
    rows: list[np.ndarray] = [np.empty((0, len(RECORD_COLUMNS)))]
    last: tuple[int, np.ndarray] | None = None
    for part in parts:
        rows.append(part.rows)
        last = part.last if part.last is not None else last
    out = np.concatenate(rows)
    return np.vstack([out, last[1]]) if last is not None and (last[0] - first_step) % stride else out


def decimate(blocks: Iterable[tuple[int, np.ndarray]], first_step: int, n_steps: int) -> np.ndarray:
    """Rows of steps ``first_step, first_step + k, ...`` and the last, from ``(first_step, rows)``
    blocks (``RECORD_COLUMNS``), k = :func:`stride_for` ``(n_steps)``."""
    k = stride_for(n_steps)
    return joined([on_grid(blocks, first_step, k)], first_step, k)


def _b64(col: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(col, dtype="<f8").tobytes()).decode("ascii")


def _script_json(obj: Any) -> str:
    """JSON safe inside a ``<script>`` element."""
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")


def _finite(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _geometry(config: Mapping[str, Any]) -> dict[str, Any]:
    """The drawn sizes the player needs (m; the rod's raised angle in rad), as the live 3D's."""
    geom = Geometry.from_config(config)
    g = asdict(geom)
    for name in (
        "reach",
        "body_w",
        "body_d",
        "body_top",
        "body_bottom",
        "cw_size",
        "pivot_height",
        "wheel_y",
        "post_y",
        "bob_r",
        "hammer_len",
        "hammer_x",
        "hammer_y",
        "hammer_z",
    ):
        g[name] = getattr(geom, name)
    g["hammer_raised"] = PHI_RAISED  # rad: the mass's rod raised and held, as in the live 3D
    return g


def build_html(
    rows: np.ndarray,
    *,
    config: Mapping[str, Any],
    title: str,
    meta: Mapping[str, Any],
    events: Iterable[Mapping[str, Any]] = (),
    dt: float,
) -> str:
    """The recording of ``rows`` (``RECORD_COLUMNS``; ``dt`` the control period, s) of a run
    under ``config`` (its resolved configuration) as one HTML document."""
    uplot_js, uplot_css, player_js, player_css = _assets()
    g = _geometry(config)
    data = {
        "version": 1,
        "title": title,
        "meta": {k: _finite(v) for k, v in meta.items()},
        "dt": dt,
        "stride": stride_for(int(meta.get("steps", rows.shape[0]) or rows.shape[0])),
        "columns": list(RECORD_COLUMNS),
        "n": int(rows.shape[0]),
        "data": {name: _b64(rows[:, j]) for j, name in enumerate(RECORD_COLUMNS)},
        "geometry": g,
        "events": [
            {"t": _finite(float(e.get("t", 0.0))), "kind": str(e.get("kind", "")), "changes": e.get("changes", {})}
            for e in events
            if e.get("kind") in ("push", "set")
        ][:2000],
    }
    doc = f"""<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8" />
<meta name="viewport" content="width=device-width, initial-scale=1" />
<title>{html.escape(title)}</title>
<style>{uplot_css}</style>
<style>{player_css}</style>
</head>
<body>
<header><h1>{html.escape(title)}</h1><p id="rec-meta" class="muted"></p></header>
<main>
  <section class="view"><canvas id="rec-view" data-testid="rec-view" width="560" height="460"
    aria-label="3D view of the pendulum (drag to orbit)"></canvas></section>
  <section id="rec-plots" class="plots" data-testid="rec-plots"></section>
</main>
<footer class="controls">
  <button id="rec-play" data-testid="rec-play" type="button">Play</button>
  <label>time <input id="rec-slider" data-testid="rec-slider" type="range" min="0" max="0" step="1" value="0"
    aria-label="time" /></label>
  <span>t = <b id="rec-time" data-testid="rec-time">0.000</b> s</span>
  <span>θ1 = <b id="rec-theta1" data-testid="rec-theta1">0</b> rad</span>
  <label>speed <select id="rec-speed" data-testid="rec-speed" aria-label="playback speed">
    <option value="0.1">0.1×</option><option value="0.25">0.25×</option><option value="0.5">0.5×</option>
    <option value="1" selected>1×</option><option value="2">2×</option><option value="5">5×</option>
    <option value="10">10×</option></select></label>
  <span class="muted small">keys: space play/pause · ← → one sample · drag the 3D to orbit</span>
</footer>
<script>{uplot_js}</script>
<script>window.IWIP_RECORDING = {_script_json(data)};</script>
<script>{player_js}</script>
</body>
</html>
"""
    return doc


def column_ids() -> list[int]:
    """Indices of ``RECORD_COLUMNS`` in the log."""
    return [Lo.L[c] for c in RECORD_COLUMNS]

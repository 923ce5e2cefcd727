"""Compare runs (a worker process's work): each controller headless on one scenario, its metrics and a decimated trace.

Imports only the simulation core, so a ``spawn``ed worker of ``server/jobs/pool.py`` starts quickly.
Times in s, angles in rad, angular rates in rad/s, torques in N m.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sim_core import ConfigError, Simulation
from sim_core import metrics as M
from sim_core.config.values import to_json
from sim_core.engine import layout as Lo

MAX_POINTS = 2000  # points per series in the response
TRACE = ("t", "theta1", "theta1_dot", "theta2", "theta2_dot", "tau", "sigma")


def decimate(t: np.ndarray, ys: dict[str, np.ndarray], max_points: int = MAX_POINTS) -> dict[str, list[float]]:
    """At most ``max_points`` points per series, keeping every bucket's min and max.

    The rows are cut into ``max_points // 2`` buckets of consecutive samples; each bucket
    gives two points at its first and last time, carrying each series' min and max in the
    order they occur (so peaks survive; a point's time is off by at most one bucket). The
    last sample is kept as is. Fewer rows than ``max_points``: returned unchanged.
    """
    n = len(t)
    if n <= max_points:
        return {"t": t.tolist(), **{k: y.tolist() for k, y in ys.items()}}
    nb = (max_points - 1) // 2
    edges = np.linspace(0, n - 1, nb + 1).astype(int)  # buckets [edges[i], edges[i+1])
    starts, ends = edges[:-1], edges[1:]
    tt = np.empty(2 * nb + 1)
    tt[0:-1:2], tt[1:-1:2], tt[-1] = t[starts], t[ends - 1], t[-1]
    out: dict[str, list[float]] = {"t": tt.tolist()}
    for key, y in ys.items():
        lo = np.minimum.reduceat(y[: n - 1], starts)
        hi = np.maximum.reduceat(y[: n - 1], starts)
        # index of the first occurrence of each bucket's min and max
        first_lo = np.array([s + int(np.argmin(y[s:e])) for s, e in zip(starts, ends, strict=True)])
        first_hi = np.array([s + int(np.argmax(y[s:e])) for s, e in zip(starts, ends, strict=True)])
        lo_first = first_lo <= first_hi
        v = np.empty(2 * nb + 1)
        v[0:-1:2] = np.where(lo_first, lo, hi)
        v[1:-1:2] = np.where(lo_first, hi, lo)
        v[-1] = y[-1]
        out[key] = v.tolist()
    return out


def run_one(preset: str, cfg: dict[str, Any], controller: str, duration: float) -> dict[str, Any]:
    """Run ``controller`` headless for ``duration`` s; its metrics and decimated trace."""
    sim = Simulation({**cfg, "controller.name": controller}, preset=preset)
    sim.run(duration)
    log = sim.log
    metrics = to_json(M.compute(log, sim.dt, **M.options(sim.config)))
    cols = {k: np.asarray(log[:, Lo.COLUMNS.index(k)], dtype=float) for k in TRACE}
    return {
        "controller": controller,
        "metrics": metrics,
        "samples": len(log),
        "dt": sim.dt,
        "diverged": sim.diverged,
        "trace": decimate(cols["t"], {k: v for k, v in cols.items() if k != "t"}),
    }


def run_all(preset: str, configs: dict[str, dict[str, Any]], duration: float) -> dict[str, Any]:
    """:func:`run_one` of each controller on its configuration (``configs``: controller ->
    overrides, in the answer's order): ``{"runs": [...]}``, or ``{"error": [key, message]}``
    for a configuration the simulation refuses (plain data: it crosses a process boundary)."""
    try:
        return {"runs": [run_one(preset, cfg, name, duration) for name, cfg in configs.items()]}
    except ConfigError as exc:
        return {"error": [exc.key, exc.message]}

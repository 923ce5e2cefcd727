"""Stability analysis of a live session's configuration (``sim_core.analysis``).

``GET /api/sessions/{id}/analysis`` copies the configuration in effect and the controller's
state under the session's lock, then computes off the lock (in FastAPI's thread pool, so
neither the event loop nor the session's pacing waits): the closed-loop eigenvalues about
the upright (1/s), the zero dynamics on sigma = 0, the inertia margin (kg m^2 and % of the
model's I) and the sampled loop's poles at ``sim.dt``; beside them, for the sliding-mode
laws, the gain-dependent check (reaching at x0, the sampled chattering band) and, for every
law, a 5 s headless verification run of a new Simulation from the configuration's initial
condition (``sim_core.analysis.verify``): its compiled kernel releases the GIL, so it runs in
the same thread pool without holding the event loop (about 1-3 ms at dt = 1-6 ms, at most
``MAX_STEPS`` steps), and the verdict with its reasons. A session of the TORA or the Acrobot
answers their linear analysis instead (``server/api/system_analysis.py``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from fastapi import APIRouter

from server.api.deps import SessionDep
from server.api.system_analysis import system_analysis
from server.api.tool_models import Analysis, SystemAnalysis
from sim_core.analysis import analyse

router = APIRouter(prefix="/api/sessions", tags=["analysis"])


@router.get("/{session_id}/analysis", response_model=Analysis | SystemAnalysis, response_model_exclude_unset=True)
def session_analysis(session: SessionDep) -> dict[str, Any]:
    """The analysis of the session's configuration in effect (gains as the sliders set them); a
    TORA or Acrobot session: its linear analysis (:class:`SystemAnalysis`)."""
    with session.lock:
        cfg = dict(session.sim.config)
        state = np.array(session.sim.c, dtype=np.float64)
        preset = session.sim.preset
        t = session.sim.t
    if cfg["system.name"] != "iwip":  # the TORA, the Acrobot: their linear analysis (sim_core/analysis/class_one.py)
        return {"session": session.id, "preset": preset, "t": t, **system_analysis(cfg)}
    return {"session": session.id, "preset": preset, "t": t, **analyse(cfg, controller_state=state).to_json()}

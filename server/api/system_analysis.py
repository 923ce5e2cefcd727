"""The stability answer of a TORA or Acrobot session: ``sim_core/analysis/class_one.py`` as the panel draws it."""

from __future__ import annotations

import cmath
from typing import Any

from sim_core.analysis.class_one import SLIDING, analyse_system
from sim_core.config.systems import systems


def _pairs(zs: list[complex]) -> list[dict[str, float]]:
    return [{"re": z.real, "im": z.imag} for z in zs]


def system_analysis(cfg: dict[str, Any]) -> dict[str, Any]:
    """The :class:`server.api.tool_models.SystemAnalysis` fields (poles in 1/s) of ``cfg``
    (``system.name`` tora or acrobot), without the session's own fields."""
    a = analyse_system(cfg)
    dt = float(cfg["sim.dt"])
    closed = list(a.closed_loop)
    alpha1 = reaching = zero = None
    if a.controller in SLIDING:
        alpha1 = float(systems(cfg)[1].design.alpha1)  # the model's, as class_one.py's sliding loop
        reaching = -1.0 / alpha1
        # the ideal sliding mode's poles: -1/alpha1 (sigma's decay) and the zero dynamics on sigma = 0
        rest = list(closed)
        rest.pop(min(range(len(rest)), key=lambda i: abs(rest[i] - reaching)))
        zero = _pairs(rest)
    discrete = [cmath.exp(s * dt) for s in closed] if a.controller == "lqr" else []
    margin = None
    if a.me_delta is not None and a.me_margin is not None:
        c = float(cfg["tora.design.c"])
        margin = {
            "me_delta": a.me_delta,
            "me_margin": a.me_margin,
            "c": c,
            "alpha1": a.me_margin * c,
            "inside": a.me_delta < a.me_margin,
        }
    return {
        "system": a.system,
        "controller": a.controller,
        "how": a.how,
        "alpha1": alpha1,
        "open_loop": _pairs(list(a.open_loop)),
        "closed_loop": _pairs(closed),
        "reaching_pole": reaching,
        "zero_dynamics": zero,
        "dt": dt,
        "discrete_poles": _pairs(discrete),
        "stable": a.stable,
        "margin": margin,
        "local_only": a.system == "acrobot",
        "note": a.note,
    }

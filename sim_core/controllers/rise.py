"""``rise``: robust integral of the sign of the error (Xian et al., 2004), on sigma of (31).

The paper's RISE reference (Hfaiedh et al., 2021) was not available to us; we use the
standard RISE law with the filtered error e2 taken as the sliding variable sigma (which
has relative degree one in u, as RISE requires). Since sigma_dot = Psi + Phi u with
Phi > 0, the law enters with a minus sign:

    u = -[(ks + 1) (sigma(t) - sigma(0)) + nu],   nu_dot = (ks + 1) alpha2 sigma + beta sign(sigma)

nu advances by forward Euler after the output; sigma(0) is the first sample after reset.
Defaults are assumptions.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from sim_core.config.schema import fspec
from sim_core.controllers.base import ControllerInfo
from sim_core.controllers.common import change_of_control, pfl_specs, resolve_pfl, sign, sliding_variable
from sim_core.engine import layout as Lo
from sim_core.model.plant import PlantParams

G_ALPHA1 = 0
G_KS = 1
G_ALPHA2 = 2
G_BETA = 3
C_NU = 0
C_SIGMA0 = 1
C_STARTED = 2

SPECS = (
    *pfl_specs("rise", alpha1=0.05),
    fspec(
        "controller.rise.ks",
        400.0,
        "proportional gain (ks + 1) (assumption)",
        "1/s per rad",
        "ks",
        0.0,
        1e7,
        log_scale=True,
    ),
    fspec("controller.rise.alpha2", 5.0, "integral weight alpha2 (assumption)", "1/s", "α2", 0.0, 1e4, log_scale=True),
    fspec(
        "controller.rise.beta",
        50.0,
        "gain of the integral of sign(sigma) (assumption)",
        "1/s^3",
        "β",
        0.0,
        1e7,
        log_scale=True,
    ),
)


@njit(cache=True, nogil=True, error_model="numpy")
def output(p: Any, c: Any, m: Any, d: Any) -> float:
    """tau_cmd at t_k; fills the diagnostics ``d``."""
    return change_of_control(p, m[0], command(p, c, sliding_variable(p, m, d), d))


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def command(p: Any, c: Any, sigma: float, d: Any) -> float:
    """The law's u (rad/s^2) from sigma (rad); fills the diagnostics ``d`` (every system's)."""
    if c[C_STARTED] == 0.0:
        c[C_SIGMA0] = sigma
        c[C_STARTED] = 1.0
    u = -((p[Lo.P_C0 + G_KS] + 1.0) * (sigma - c[C_SIGMA0]) + c[C_NU])
    d[Lo.D_U] = u
    d[Lo.D_K1] = p[Lo.P_C0 + G_KS]
    d[Lo.D_K2] = p[Lo.P_C0 + G_BETA]
    d[Lo.D_W] = -c[C_NU]
    return u


@njit(cache=True, nogil=True, error_model="numpy")
def update(p: Any, c: Any, d: Any, sat: float, dt: float) -> None:
    """Forward-Euler step of nu; conditioned integration when anti-windup is on."""
    g = Lo.P_C0
    sigma = d[Lo.D_SIGMA]
    dnu = (p[g + G_KS] + 1.0) * p[g + G_ALPHA2] * sigma + p[g + G_BETA] * sign(sigma)
    # u = -(... + nu): a positive dnu lowers u, so it deepens a negative saturation.
    if p[Lo.P_ANTIWINDUP] != 0.0 and sat * dnu < 0.0:
        return
    c[C_NU] += dt * dnu


def _pack(cfg: dict[str, Any], model: PlantParams, dt: float) -> tuple[list[float], float, float]:
    theta, ups = resolve_pfl(cfg, "rise", model.Theta, model.upsilon_gain)
    k = "controller.rise."
    return [cfg[k + "alpha1"], cfg[k + "ks"], cfg[k + "alpha2"], cfg[k + "beta"]], theta, ups


INFO = ControllerInfo(
    name="rise",
    id=4,
    title="RISE",
    description="Robust integral of the sign of the error (Xian et al., 2004) on sigma of (31).",
    specs=SPECS,
    pack=_pack,
    initial_state=lambda cfg: np.zeros(Lo.N_C),
)

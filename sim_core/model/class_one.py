"""The kernel's plant, sliding variable and Lemma 1 torque for the Class-I systems other than the IWIP.

The lab's kernel runs every system through one tick path (sim_core/engine/kernel.py): the
parameter vector ``p`` names the system (``layout.P_SYSTEM``: 0 the IWIP, whose slots the rest
of the kernel reads; 1 the TORA, 2 the Acrobot) and carries its module's packed parameters for
the simulated plant (``P_SYS0``) and the controller's model (``P_SYSM0``), and the design vector
(``P_SYSD0``: sign(Phi), alpha1 in s, the system's design constants). The system modules
(sim_core/systems/tora.py, acrobot.py) hold the one copy of each formula; this module only
dispatches to them.

External forces on q1 (pushes, the constant external torque, scenario 3's D on the q1 channel)
and the matched D on the torque are evaluated at the control period's start and held over it
(the IWIP evaluates them at every RK4 stage). On the TORA a push is a horizontal force on the
cart (N; ``push.height`` does not apply); on the Acrobot a horizontal force at ``push.height``
along the first link (N m of torque, as on the IWIP's body).
"""

from __future__ import annotations

import math
from typing import Any

from numba import njit

from sim_core.engine import layout as Lo
from sim_core.model.disturbances import d_scenario3, matched_disturbance, pendulum_disturbance, total_push_force
from sim_core.systems import acrobot, tora

SYSTEM_TORA = 1.0  # p[P_SYSTEM]: the index in sim_core.systems.SYSTEM_NAMES
SYSTEM_ACROBOT = 2.0


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def other_system(p: Any) -> bool:
    """True if ``p`` is not the IWIP's (the C export and the IWIP's paths skip what follows it)."""
    return p[Lo.P_SYSTEM] != 0.0


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def q1_force(p: Any, t: float, q1: float) -> float:
    """The external generalised force on q1 at ``t``: N on the TORA's cart, N m on the Acrobot's base."""
    if p[Lo.P_SYSTEM] != SYSTEM_TORA:
        return pendulum_disturbance(p, t, q1)
    f = p[Lo.P_EXT_TORQUE] + total_push_force(p, t)
    if p[Lo.P_D_CHANNEL] == 1.0:
        f += d_scenario3(p, t, q1)
    return f


@njit(cache=True, nogil=True, error_model="numpy")  # (a call, not inlined: inlined, it cost the IWIP loop 20 %)
def rk4_interval(p: Any, x: Any, t0: float, dt: float, n_sub: int, tau: float) -> None:
    """Advance the system's state ``x`` = [q1, q1_dot, q2, q2_dot] over [t0, t0 + dt) with ``tau`` (N m) held."""
    f1 = q1_force(p, t0, x[0])
    tau_total = tau + matched_disturbance(p, t0, x[0])
    ps = p[Lo.P_SYS0 : Lo.P_SYS0 + Lo.N_SYS_SLOTS]
    if p[Lo.P_SYSTEM] == SYSTEM_TORA:
        tora.rk4_interval(ps, x, dt, n_sub, tau_total, f1)
    else:
        acrobot.rk4_interval(ps, x, dt, n_sub, tau_total, f1)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def sigma(p: Any, q1: float, q1_dot: float, q2: float, q2_dot: float, d: Any) -> float:
    """sigma (31) of the system's design from the measured state, rad; stores it in ``d`` (y_d: nan).

    The laws pass the measurement as four values read once, before they write ``d``: read from the
    array after, they could alias ``d``, so the sines :func:`torque` shares with this were computed twice."""
    pm = p[Lo.P_SYSM0 : Lo.P_SYSM0 + Lo.N_SYS_SLOTS]
    dv = p[Lo.P_SYSD0 : Lo.P_SYSD0 + Lo.N_SYSD_SLOTS]
    if p[Lo.P_SYSTEM] == SYSTEM_TORA:
        s = tora.sigma_of(pm, dv, q1, q1_dot, q2, q2_dot)
    else:
        s = acrobot.sigma_of(pm, dv, q1, q1_dot, q2, q2_dot)
    d[Lo.D_SIGMA] = s
    d[Lo.D_TH1D] = math.nan
    return s


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def torque(p: Any, q1: float, q1_dot: float, q2: float, q2_dot: float, u: float) -> float:
    """tau = Theta u' + Upsilon of Lemma 1 with u' = sign(Phi) u (the law's output u, rad/s^2), N m."""
    pm = p[Lo.P_SYSM0 : Lo.P_SYSM0 + Lo.N_SYS_SLOTS]
    v = p[Lo.P_SYSD0] * u
    if p[Lo.P_SYSTEM] == SYSTEM_TORA:
        return tora.torque_of(pm, q1, q1_dot, q2, q2_dot, v)
    return acrobot.torque_of(pm, q1, q1_dot, q2, q2_dot, v)

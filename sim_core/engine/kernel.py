"""The compiled simulation loop: whole control steps, one log row each.

The time-stepping contract (other tools rely on it):

1. At t_k = k dt the sensors sample the plant state, the controller computes its output
   from that measurement, and the actuator turns it into a torque.
2. The controller's internal states (w, k1, integrals) advance by forward Euler.
3. One log row records t_k, the plant state at t_k and the signals computed at t_k.
4. The plant is integrated over [t_k, t_k + dt) with that torque held, by ``substeps``
   classical RK4 steps (disturbances are evaluated at every RK4 stage).
5. The new state is checked; a non-finite or out-of-bounds state stops the run.

All per-run state lives in arrays owned by the caller, so runs are independent and the
same inputs give the same numbers however the run is split into calls.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from sim_core.controllers import astw, base, external, lqr, rise, smc, stw
from sim_core.controllers import class_one_laws as laws
from sim_core.engine import layout as Lo
from sim_core.model.actuator import actuate, commanded_torque
from sim_core.model.disturbances import matched_disturbance, pendulum_disturbance, total_push_force
from sim_core.model.plant import rk4_interval
from sim_core.model.sensors import measure


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _controller_output(cid: float, p: Any, c: Any, m: Any, d: Any) -> float:
    if cid == 1.0:
        return stw.output(p, c, m, d)
    if cid == 2.0:
        return astw.output(p, c, m, d)
    if cid == 3.0:
        return smc.output(p, c, m, d)
    if cid == 4.0:
        return rise.output(p, c, m, d)
    if cid == 5.0:
        return lqr.output(p, c, m, d)
    if cid == 6.0:
        return external.output(p, c, m, d)
    for i in range(Lo.N_D):
        d[i] = math.nan
    return 0.0


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _controller_update(cid: float, p: Any, c: Any, d: Any, sat: float, dt: float) -> None:
    if cid == 1.0:
        stw.update(p, c, d, sat, dt)
    elif cid == 2.0:
        astw.update(p, c, d, sat, dt)
    elif cid == 3.0:
        smc.update(p, c, d, sat, dt)
    elif cid == 4.0:
        rise.update(p, c, d, sat, dt)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def advance(p: Any, x: Any, t: float, n_sub: int, u_cmd: float, tau: float) -> int:
    """Steps 4 and 5 of the contract (after the law's ``update``, step 2): the plant over
    [t, t + dt), the checks; returns the step's status (``layout.STATUS_*``).

    A loop measures (ideal sensors: the state; else :func:`~sim_core.model.sensors.measure`), calls
    the law's ``output`` and :func:`~sim_core.model.actuator.actuate` itself, then the law's
    ``update`` and these steps, written out (RK4, then :func:`step_status` only when :func:`in_bounds`
    fails: this helper inlined cost the loop 20 %): the law's functions given to the loop, one loop
    compiled per law, not chosen at every step (the sensor branch in a helper, or the law chosen at
    every step, kept the loop from being specialised: 60 % slower).
    """
    dt = p[Lo.P_DT]
    rk4_interval(p, x, t, dt, n_sub, tau)
    return step_status(p, x, u_cmd)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def in_bounds(x: Any, u_cmd: float, theta1_limit: float, wheel_limit: float) -> bool:
    """True when :func:`step_status` is OK for sure: a finite sum means every term finite (an inf or a NaN
    makes it inf or NaN), and both bounds hold (False: :func:`step_status` decides). The tests are
    joined by ``&``, not ``and``: with its short-circuit branches the loop took 136 ns a step, not 123."""
    finite = math.isfinite(x[0] + x[1] + x[2] + x[3] + u_cmd)
    return (abs(x[Lo.X_TH1]) <= theta1_limit) & (abs(x[Lo.X_TH2D]) <= wheel_limit) & finite


@njit(cache=True, nogil=True, error_model="numpy")
def step_status(p: Any, x: Any, u_cmd: float) -> int:
    """Step 5 of the contract: the status (``layout.STATUS_*``) of the state ``x`` reached with the command
    ``u_cmd``: non-finite first, then |theta1| beyond its limit, then |theta2_dot| beyond its limit.

    The loops call it only when :func:`in_bounds` does not hold (the usual case then costs one test:
    these checks run at every step cost a loop 20 %)."""
    status = Lo.STATUS_OK
    for j in range(Lo.N_X):
        if not math.isfinite(x[j]):
            status = Lo.STATUS_NONFINITE
    if not math.isfinite(u_cmd):
        status = Lo.STATUS_NONFINITE
    if status == Lo.STATUS_OK and abs(x[Lo.X_TH1]) > p[Lo.P_THETA1_LIMIT]:
        status = Lo.STATUS_THETA1
    if status == Lo.STATUS_OK and abs(x[Lo.X_TH2D]) > p[Lo.P_WHEEL_LIMIT]:
        status = Lo.STATUS_WHEEL
    return status


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def quiet_span(p: Any, t0: float, t1: float) -> bool:
    """True when no push (punctual or held) and no D(z2, t) acts at any time in [t0, t1] (s): the
    log's three disturbance columns are then :func:`quiet_disturbances` at every step there."""
    if p[Lo.P_PERTURB_F] != 0.0:
        return False
    if t1 >= p[Lo.P_PUSH_T] and t0 < p[Lo.P_PUSH_T] + p[Lo.P_PUSH_DUR]:
        return False
    return not (p[Lo.P_D_ON] != 0.0 and t1 >= p[Lo.P_D_T0] and t0 <= p[Lo.P_D_T1])


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def quiet_disturbances(p: Any) -> tuple[float, float, float]:
    """(pendulum_disturbance, total_push_force, matched_disturbance) where :func:`quiet_span` holds:
    the same operations as those functions do there (no push, D off or outside its window)."""
    q = p[Lo.P_EXT_TORQUE]
    if p[Lo.P_D_CHANNEL] == 1.0:
        q += 0.0  # (d_scenario3's 0 added, as pendulum_disturbance does: -0.0 becomes 0.0)
    return q, 0.0 + p[Lo.P_PERTURB_F], 0.0


@njit(cache=True, nogil=True, error_model="numpy")
def run_steps_with(
    output: Any, update: Any, p: Any, x: Any, c: Any, s: Any, rng: Any, k0: int, n: int, log: Any
) -> tuple[int, int]:
    """:func:`run_steps` with the law's functions given (one loop is compiled per law,
    :func:`run_steps` chooses: the law called directly, not chosen at every step)."""
    dt = p[Lo.P_DT]
    n_sub = int(p[Lo.P_SUBSTEPS])
    m = np.empty(4)
    d = np.empty(Lo.N_D)
    inertia_true = p[Lo.P_I] + p[Lo.P_I2]
    i2_true = p[Lo.P_I2]
    inertia_model = p[Lo.P_MI] + p[Lo.P_MI2]
    i2_model = p[Lo.P_MI2]
    # the disturbance columns: constants over a call in which none acts (not evaluated again per step)
    quiet = quiet_span(p, k0 * dt, (k0 + n) * dt)
    theta1_limit, wheel_limit = p[Lo.P_THETA1_LIMIT], p[Lo.P_WHEEL_LIMIT]
    dist_q, push_q, dm_q = quiet_disturbances(p)
    for i in range(n):
        t = (k0 + i) * dt
        if p[Lo.P_SENSOR_MODE] == 0.0:  # (a branch here, not in a function: the loop is specialised to it)
            for j in range(4):  # (x and m: theta1, theta1_dot, theta2, theta2_dot)
                m[j] = x[j]
        else:
            measure(p, x, s, rng, dt, m)
        th1_meas = m[0]  # (read before the law: the same value, so its sin is the law's own, computed once)
        u_cmd = output(p, c, m, d)
        tau, volt, sat = actuate(p, u_cmd, x[Lo.X_TH2D], m[3])
        log[i, Lo.L_T] = t
        log[i, Lo.L_TH1] = x[Lo.X_TH1]
        log[i, Lo.L_TH1D] = x[Lo.X_TH1D]
        log[i, Lo.L_TH2] = x[Lo.X_TH2]
        log[i, Lo.L_TH2D] = x[Lo.X_TH2D]
        log[i, Lo.L_TAU] = tau
        log[i, Lo.L_U] = d[Lo.D_U]
        log[i, Lo.L_SIGMA] = d[Lo.D_SIGMA]
        log[i, Lo.L_K1] = d[Lo.D_K1]
        log[i, Lo.L_K2] = d[Lo.D_K2]
        log[i, Lo.L_W] = d[Lo.D_W]
        log[i, Lo.L_TH1REF] = d[Lo.D_TH1D]
        log[i, Lo.L_Z1] = inertia_true * x[Lo.X_TH1D] + i2_true * x[Lo.X_TH2D]
        log[i, Lo.L_Z2] = x[Lo.X_TH1]
        log[i, Lo.L_Z3] = x[Lo.X_TH2D]
        log[i, Lo.L_THETA] = p[Lo.P_THETA]
        log[i, Lo.L_UPS] = p[Lo.P_UPS] * math.sin(th1_meas)
        log[i, Lo.L_TAU_CMD] = commanded_torque(p, u_cmd, m[3])
        log[i, Lo.L_VOLT] = volt
        log[i, Lo.L_SAT] = abs(sat)
        if quiet:
            log[i, Lo.L_DIST] = dist_q
            log[i, Lo.L_PUSH] = push_q
            log[i, Lo.L_DM] = dm_q
        else:
            log[i, Lo.L_DIST] = pendulum_disturbance(p, t, x[Lo.X_TH1])
            log[i, Lo.L_PUSH] = total_push_force(p, t)
            log[i, Lo.L_DM] = matched_disturbance(p, t, x[Lo.X_TH1])
        log[i, Lo.L_M_TH1] = m[0]
        log[i, Lo.L_M_TH1D] = m[1]
        log[i, Lo.L_M_TH2] = m[2]
        log[i, Lo.L_M_TH2D] = m[3]
        log[i, Lo.L_Z1_MODEL] = inertia_model * m[1] + i2_model * m[3]
        log[i, Lo.L_U_CMD] = u_cmd
        update(p, c, d, sat, dt)
        rk4_interval(p, x, t, dt, n_sub, tau)  # (advance, written in the loop: through a helper, 20 % slower)
        if not in_bounds(x, u_cmd, theta1_limit, wheel_limit):
            status = step_status(p, x, u_cmd)
            if status != Lo.STATUS_OK:
                return i + 1, status
    return n, Lo.STATUS_OK


@njit(cache=True, nogil=True, error_model="numpy")
def _run_other_system(
    cid: float, p: Any, x: Any, c: Any, s: Any, rng: Any, k0: int, n: int, log: Any
) -> tuple[int, int]:
    """:func:`run_steps` for a sliding-mode law (``cid`` 1-4) on another Class-I system."""
    if cid == 1.0:
        return run_steps_with(laws.stw_output, stw.update, p, x, c, s, rng, k0, n, log)
    if cid == 2.0:
        return run_steps_with(laws.astw_output, astw.update, p, x, c, s, rng, k0, n, log)
    if cid == 3.0:
        return run_steps_with(laws.smc_output, smc.update, p, x, c, s, rng, k0, n, log)
    return run_steps_with(laws.rise_output, rise.update, p, x, c, s, rng, k0, n, log)


@njit(cache=True, nogil=True, error_model="numpy")
def run_steps(p: Any, x: Any, c: Any, s: Any, rng: Any, k0: int, n: int, log: Any) -> tuple[int, int]:
    """Run ``n`` control steps from step index ``k0``; write rows ``log[0:n]``.

    ``x`` plant state, ``c`` controller state, ``s`` sensor state, ``rng`` the noise
    generator's state: all updated in place. Returns (steps done, status); on divergence
    the diverging step's row is written and counted. The loop is the one compiled for the law
    ``p`` names (``p[layout.P_CTRL]``), chosen here once a call (at every step, it cost the loop 60 %).
    """
    cid = p[Lo.P_CTRL]
    if p[Lo.P_SYSTEM] != 0.0 and 1.0 <= cid <= 4.0:  # the TORA, the Acrobot: the laws on their sigma
        return _run_other_system(cid, p, x, c, s, rng, k0, n, log)
    if cid == 1.0:
        return run_steps_with(stw.output, stw.update, p, x, c, s, rng, k0, n, log)
    elif cid == 2.0:
        return run_steps_with(astw.output, astw.update, p, x, c, s, rng, k0, n, log)
    elif cid == 3.0:
        return run_steps_with(smc.output, smc.update, p, x, c, s, rng, k0, n, log)
    elif cid == 4.0:
        return run_steps_with(rise.output, rise.update, p, x, c, s, rng, k0, n, log)
    elif cid == 5.0:
        return run_steps_with(lqr.output, lqr.update, p, x, c, s, rng, k0, n, log)
    elif cid == 6.0:
        return run_steps_with(external.output, external.update, p, x, c, s, rng, k0, n, log)
    return run_steps_with(base.no_law_output, base.no_law_update, p, x, c, s, rng, k0, n, log)

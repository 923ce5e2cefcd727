"""Many runs in one compiled call: packed parameter rows in, each run's metrics out, no per-step log.

A row of the batch is one run as :class:`~sim_core.Simulation` would start it (its parameter vector
``p``, initial plant and controller states, noise seed) and its length in control steps. Every
step is the kernel's own (:func:`~sim_core.engine.kernel.run_steps_with`'s and
:func:`~sim_core.engine.kernel.advance`'s: the same operations in the same order), and the metrics of
:func:`sim_core.metrics.compute` over the whole run (and the max |theta1| over its last rows) are
accumulated as the run goes, so they equal, bit for bit, those computed from the run's log:

- the sums (ISE (51), IAE (52), control energy, the chattering indices' total variations) follow
  NumPy's pairwise summation of ``np.sum`` (leaves of up to 128 values in 8 partial sums, halved
  at multiples of 8) over a plan made for the run's length: only the current leaf's values are
  held (128 per sum); a run that diverges before its end is run again to the step it diverged at,
  with the plan for that length;
- maxima propagate NaN as ``np.max`` does; the saturated samples are counted (exact in any order).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from sim_core import metrics as metrics_mod
from sim_core.controllers import CONTROLLERS, astw, base, external, lqr, rise, smc, stw
from sim_core.controllers import class_one_laws as laws
from sim_core.engine import layout as Lo
from sim_core.engine.kernel import in_bounds, step_status
from sim_core.model.actuator import actuate
from sim_core.model.plant import rk4_interval
from sim_core.model.sensors import measure

# slots of a run's row of results
B_ISE = 0  # pairwise sum of theta1^2 over the run's samples
B_IAE = 1  # ... of |theta1|
B_ENERGY = 2  # ... of tau^2
B_CHAT = 3  # ... of |tau_k - tau_{k-1}|
B_CHAT_CMD = 4  # ... of |u_cmd_k - u_cmd_{k-1}|
N_SUMS = 5
B_PEAK_TAU = 5  # max |tau|, N m
B_MAX_TH1 = 6  # max |theta1|, rad
B_TAIL = 7  # max |theta1| over the last ``tail`` rows, rad
B_PEAK_K1 = 8  # max of the finite k1 (NaN: none finite)
B_SAT = 9  # saturated samples
B_FINAL_TH1 = 10  # the last row's theta1, rad
B_FINAL_TH2D = 11  # the last row's theta2_dot, rad/s
B_SETTLE = 12  # first sample from which |theta1| < band to the end
B_DONE = 13  # control steps run
B_STATUS = 14  # the kernel's status (layout.STATUS_*)
N_B = 15

_BLOCK = 128  # NumPy's PW_BLOCKSIZE


@njit(cache=True, nogil=True, error_model="numpy")
def pairwise_plan(n: int) -> Any:
    """NumPy's pairwise summation tree of ``n`` values in post-order: a leaf's size (> 0) or 0 (add
    the two last partial sums)."""
    out = np.empty(2 * (n // 32) + 8, dtype=np.int64)
    todo = np.empty(128, dtype=np.int64)
    todo[0] = n
    top = 1
    k = 0
    while top > 0:  # pre-order, right subtree first; reversed below, that is post-order
        top -= 1
        size = todo[top]
        if size <= _BLOCK:
            out[k] = size
        else:
            half = size // 2
            half -= half % 8
            out[k] = 0
            todo[top] = half
            todo[top + 1] = size - half
            top += 2
        k += 1
    return out[:k][::-1].copy()


@njit(cache=True, nogil=True, error_model="numpy")
def _leaf_sum(v: Any, size: int) -> float:
    """NumPy's sum of one leaf of ``size`` <= 128 values: 8 partial sums, then the rest in turn."""
    if size < 8:
        total = 0.0
        for i in range(size):
            total += v[i]
        return total
    r0, r1, r2, r3, r4, r5, r6, r7 = v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7]  # (locals: no array a leaf)
    body = size - size % 8
    for i in range(8, body, 8):
        r0, r1, r2, r3 = r0 + v[i], r1 + v[i + 1], r2 + v[i + 2], r3 + v[i + 3]
        r4, r5, r6, r7 = r4 + v[i + 4], r5 + v[i + 5], r6 + v[i + 6], r7 + v[i + 7]
    total = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    for i in range(body, size):
        total += v[i]
    return total


@njit(cache=True, nogil=True, error_model="numpy")
def _flush(group: Any, leaf: Any, plan: Any, at: int, stack: Any, depth: Any) -> int:
    """The leaf at plan position ``at`` is full for the sums ``group`` (their values in ``leaf``):
    push each leaf's sum, do the additions the plan has next; returns the next leaf's position."""
    size = plan[at]
    k = at + 1
    for j in group:
        sp = depth[j]
        stack[j, sp] = _leaf_sum(leaf[j], size)
        sp += 1
        k = at + 1
        while k < plan.shape[0] and plan[k] == 0:
            stack[j, sp - 2] = stack[j, sp - 2] + stack[j, sp - 1]
            sp -= 1
            k += 1
        depth[j] = sp
    return k


@njit(cache=True, nogil=True, error_model="numpy")
def _max_nan(cur: float, v: float) -> float:
    """np.max's rule: NaN once any value is NaN."""
    return cur if (cur != cur) | (v <= cur) else v  # (a NaN cur kept; a NaN v fails v <= cur)


@njit(cache=True, nogil=True, error_model="numpy")
def _run_arrays(x0: Any, c0: Any, seed: Any) -> tuple[Any, Any, Any, Any, Any, Any]:
    """A run's own arrays as a Simulation's reset makes them: x, c, sensor state, noise state, m, d."""
    rng = np.empty(1, dtype=np.uint64)
    rng[0] = seed
    return x0.copy(), c0.copy(), np.zeros(Lo.N_S), rng, np.empty(4), np.empty(Lo.N_D)


@njit(cache=True, nogil=True, error_model="numpy")
def _one_run(
    output: Any, update: Any, p: Any, x0: Any, c0: Any, seed: Any, n: int, tail: int, band: float, out: Any
) -> int:
    """Run one row for ``n`` steps with its law's ``output`` and ``update``, its results into ``out``;
    returns the steps done."""
    plan = pairwise_plan(max(n, 1))  # the sums over the n samples
    plan1 = pairwise_plan(max(n - 1, 1))  # ... over the n - 1 differences
    group = np.array([B_ISE, B_IAE, B_ENERGY])
    group1 = np.array([B_CHAT, B_CHAT_CMD])
    leaf = np.zeros((N_SUMS, _BLOCK))  # the current leaf's values of each sum
    stack = np.zeros((N_SUMS, 128))
    depth = np.zeros(N_SUMS, dtype=np.int64)
    at, pos, size = 0, 0, plan[0]
    at1, pos1, size1 = 0, 0, plan1[0]
    x, c, s, rng, m, d = _run_arrays(x0, c0, seed)
    dt, n_sub = p[Lo.P_DT], int(p[Lo.P_SUBSTEPS])
    theta1_limit, wheel_limit = p[Lo.P_THETA1_LIMIT], p[Lo.P_WHEEL_LIMIT]
    peak_tau = max_th1 = tail_max = peak_k1 = -math.inf
    any_k1, last_out = False, -1
    sat_n = tau_prev = u_prev = last_th1 = last_th2d = 0.0
    status, done = Lo.STATUS_OK, n
    for i in range(n):
        t = i * dt
        th1 = x[Lo.X_TH1]
        th2d = x[Lo.X_TH2D]
        if p[Lo.P_SENSOR_MODE] == 0.0:  # (as in kernel.run_steps_with)
            for j in range(4):
                m[j] = x[j]
        else:
            measure(p, x, s, rng, dt, m)
        u_cmd = output(p, c, m, d)
        tau, _volt, sat = actuate(p, u_cmd, x[Lo.X_TH2D], m[3])
        e_abs = abs(th1)
        leaf[B_ISE, pos] = th1 * th1
        leaf[B_IAE, pos] = e_abs
        leaf[B_ENERGY, pos] = tau * tau
        pos += 1
        if pos == size:
            at = _flush(group, leaf, plan, at, stack, depth)
            pos, size = 0, plan[at] if at < plan.shape[0] else 0
        if i > 0:
            leaf[B_CHAT, pos1] = abs(tau - tau_prev)
            leaf[B_CHAT_CMD, pos1] = abs(u_cmd - u_prev)
            pos1 += 1
            if pos1 == size1:
                at1 = _flush(group1, leaf, plan1, at1, stack, depth)
                pos1, size1 = 0, plan1[at1] if at1 < plan1.shape[0] else 0
        tau_prev, u_prev = tau, u_cmd
        peak_tau = _max_nan(peak_tau, abs(tau))
        max_th1 = _max_nan(max_th1, e_abs)
        if i >= n - tail:
            tail_max = _max_nan(tail_max, e_abs)
        k1 = d[Lo.D_K1]
        if math.isfinite(k1):
            any_k1 = True
            peak_k1 = max(peak_k1, k1)
        sat_n += abs(sat)
        if not e_abs < band:
            last_out = i
        last_th1, last_th2d = th1, th2d
        update(p, c, d, sat, dt)
        rk4_interval(p, x, t, dt, n_sub, tau)  # (kernel.advance, as kernel.run_steps_with writes it)
        if not in_bounds(x, u_cmd, theta1_limit, wheel_limit):
            status = step_status(p, x, u_cmd)
            if status != Lo.STATUS_OK:
                done = i + 1
                break
    for j in range(N_SUMS):
        out[j] = stack[j, 0]
    out[B_PEAK_TAU] = peak_tau
    out[B_MAX_TH1] = max_th1
    out[B_TAIL] = tail_max
    out[B_PEAK_K1] = peak_k1 if any_k1 else math.nan
    out[B_SAT] = sat_n
    out[B_FINAL_TH1] = last_th1
    out[B_FINAL_TH2D] = last_th2d
    out[B_SETTLE] = last_out + 1
    out[B_DONE] = done
    out[B_STATUS] = status
    return done


@njit(cache=True, nogil=True, error_model="numpy")
def _row(
    output: Any, update: Any, p: Any, x0: Any, c0: Any, seed: Any, n: int, tail: int, band: float, out: Any
) -> None:
    """One row run with the law's ``output`` and ``update``, again to its last step if it diverged."""
    done = _one_run(output, update, p, x0, c0, seed, n, tail, band, out)
    if done < n:
        _one_run(output, update, p, x0, c0, seed, done, tail, band, out)


@njit(cache=True, nogil=True, error_model="numpy")
def run_rows(
    p_rows: Any, x_rows: Any, c_rows: Any, seeds: Any, n_steps: Any, tail_rows: Any, bands: Any, out: Any
) -> None:
    """Run every row (``p_rows[i]`` a kernel parameter vector, ``x_rows[i]``/``c_rows[i]`` the initial
    plant/controller states, ``seeds[i]`` the noise seed, ``n_steps[i]`` control steps, ``tail_rows[i]``
    rows of the tail maximum, ``bands[i]`` the settling band in rad); results into ``out[i]`` (slots
    ``B_*``). A row that diverges is run again to its last step (see the module). Each row runs the
    loop compiled for its law (chosen once a row, as :func:`~sim_core.engine.kernel.run_steps` does)."""
    for i in range(p_rows.shape[0]):
        row = (p_rows[i], x_rows[i], c_rows[i], seeds[i], n_steps[i], tail_rows[i], bands[i], out[i])
        p, x0, c0, seed, n, tail, band, res = row
        cid = p[Lo.P_CTRL]
        if p[Lo.P_SYSTEM] != 0.0 and cid == 1.0:  # the TORA, the Acrobot: the laws on their sigma
            _row(laws.stw_output, stw.update, p, x0, c0, seed, n, tail, band, res)
        elif p[Lo.P_SYSTEM] != 0.0 and cid == 2.0:
            _row(laws.astw_output, astw.update, p, x0, c0, seed, n, tail, band, res)
        elif p[Lo.P_SYSTEM] != 0.0 and cid == 3.0:
            _row(laws.smc_output, smc.update, p, x0, c0, seed, n, tail, band, res)
        elif p[Lo.P_SYSTEM] != 0.0 and cid == 4.0:
            _row(laws.rise_output, rise.update, p, x0, c0, seed, n, tail, band, res)
        elif cid == 1.0:
            _row(stw.output, stw.update, p, x0, c0, seed, n, tail, band, res)
        elif cid == 2.0:
            _row(astw.output, astw.update, p, x0, c0, seed, n, tail, band, res)
        elif cid == 3.0:
            _row(smc.output, smc.update, p, x0, c0, seed, n, tail, band, res)
        elif cid == 4.0:
            _row(rise.output, rise.update, p, x0, c0, seed, n, tail, band, res)
        elif cid == 5.0:
            _row(lqr.output, lqr.update, p, x0, c0, seed, n, tail, band, res)
        elif cid == 6.0:
            _row(external.output, external.update, p, x0, c0, seed, n, tail, band, res)
        else:
            _row(base.no_law_output, base.no_law_update, p, x0, c0, seed, n, tail, band, res)


def initial_arrays(cfg: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, int]:
    """(x0, c0 padded to ``layout.N_C``, seed) of a resolved configuration, as :meth:`Simulation.reset` makes them."""
    x0 = np.array([cfg["init.theta1"], cfg["init.theta1_dot"], cfg["init.theta2"], cfg["init.theta2_dot"]])
    c = CONTROLLERS[cfg["controller.name"]].initial_state(cfg).astype(np.float64)
    if c.shape[0] > Lo.N_C:
        raise ValueError(f"controller state of {c.shape[0]} values, the batch holds {Lo.N_C}")
    c0 = np.zeros(Lo.N_C)
    c0[: c.shape[0]] = c
    return x0, c0, int(cfg["sim.seed"])


def metrics_of(row: np.ndarray, dt: float, settling_dwell: float) -> dict[str, Any]:
    """The dict of :func:`sim_core.metrics.compute` over the whole run from its row of results."""
    n = int(row[B_DONE])
    if n == 0:
        return {"samples": 0}
    span = n * dt
    start = int(row[B_SETTLE])
    settle = None if n - start < metrics_mod.dwell_samples(settling_dwell, dt) else float(start * dt)
    return {
        "samples": n,
        "t0": 0.0,
        "t1": float((n - 1) * dt + dt),
        "ise": float(row[B_ISE] * dt),
        "iae": float(row[B_IAE] * dt),
        "settling_time": settle,
        "peak_tau": float(row[B_PEAK_TAU]),
        "control_energy": float(row[B_ENERGY] * dt),
        "chattering": float(row[B_CHAT] / span) if n >= 2 else 0.0,
        "chattering_cmd": float(row[B_CHAT_CMD] / span) if n >= 2 else 0.0,
        "final_wheel_speed": float(row[B_FINAL_TH2D]),
        "final_theta1": float(row[B_FINAL_TH1]),
        "peak_k1": None if math.isnan(row[B_PEAK_K1]) else float(row[B_PEAK_K1]),
        "saturated_time": float(row[B_SAT] * dt),
        "max_abs_theta1": float(row[B_MAX_TH1]),
    }

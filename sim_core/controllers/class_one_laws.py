"""The sliding-mode laws' outputs on the TORA and the Acrobot: each law's command on the system's sigma and torque.

The IWIP's ``output`` of each law (sim_core/controllers/stw.py, ...) is sigma (31) of the
IWIP, the law's ``command``, then Lemma 1's torque; these are the same with the system's sigma
and torque (sim_core/model/class_one.py, u' = sign(Phi) u). The kernel and the batch path pick
them once a call when ``p[layout.P_SYSTEM]`` is not 0 (a branch inside the IWIP's sigma halved
the IWIP loop's speed). The laws' ``update`` functions are every system's.
"""

from __future__ import annotations

from typing import Any

from numba import njit

from sim_core.controllers import astw, rise, smc, stw
from sim_core.model.class_one import sigma, torque


@njit(cache=True, nogil=True, error_model="numpy")
def stw_output(p: Any, c: Any, m: Any, d: Any) -> float:
    """The STW's torque (N m) on the system of ``p``."""
    q1, q1_dot, q2, q2_dot = m[0], m[1], m[2], m[3]
    return torque(p, q1, q1_dot, q2, q2_dot, stw.command(p, c, sigma(p, q1, q1_dot, q2, q2_dot, d), d))


@njit(cache=True, nogil=True, error_model="numpy")
def astw_output(p: Any, c: Any, m: Any, d: Any) -> float:
    """The ASTW's torque (N m) on the system of ``p``."""
    q1, q1_dot, q2, q2_dot = m[0], m[1], m[2], m[3]
    return torque(p, q1, q1_dot, q2, q2_dot, astw.command(p, c, sigma(p, q1, q1_dot, q2, q2_dot, d), d))


@njit(cache=True, nogil=True, error_model="numpy")
def smc_output(p: Any, c: Any, m: Any, d: Any) -> float:
    """The first-order SMC's torque (N m) on the system of ``p``."""
    q1, q1_dot, q2, q2_dot = m[0], m[1], m[2], m[3]
    return torque(p, q1, q1_dot, q2, q2_dot, smc.command(p, c, sigma(p, q1, q1_dot, q2, q2_dot, d), d))


@njit(cache=True, nogil=True, error_model="numpy")
def rise_output(p: Any, c: Any, m: Any, d: Any) -> float:
    """RISE's torque (N m) on the system of ``p``."""
    q1, q1_dot, q2, q2_dot = m[0], m[1], m[2], m[3]
    return torque(p, q1, q1_dot, q2, q2_dot, rise.command(p, c, sigma(p, q1, q1_dot, q2, q2_dot, d), d))

"""``external``: the kernel's hook for a controller run outside it (the C module in the loop).

Not a selectable law: :mod:`sim_core.codegen.sil` writes the external controller's output into slot
``P_C0`` and its diagnostics (sigma, theta1d, u, k1, k2, w) into ``P_C0 + 1 ...`` before each
control step, and the kernel then actuates, logs and integrates exactly as for its own laws.
"""

from __future__ import annotations

from typing import Any

from numba import njit

from sim_core.engine import layout as Lo

ID = 6  # the kernel's controller id for an external controller


@njit(cache=True, nogil=True, error_model="numpy")
def output(p: Any, c: Any, m: Any, d: Any) -> float:
    """The externally computed command at t_k, and its diagnostics into ``d``."""
    for i in range(Lo.N_D):
        d[i] = p[Lo.P_C0 + 1 + i]
    return p[Lo.P_C0]


@njit(cache=True, nogil=True, error_model="numpy")
def update(p: Any, c: Any, d: Any, sat: float, dt: float) -> None:
    """No internal states to advance (the kernel's loop calls every law's update)."""

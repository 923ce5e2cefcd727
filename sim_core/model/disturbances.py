"""Disturbances: the punctual push, a held push by mouse, scenario 3's D(z2, t), a constant torque.

All are evaluated inside the plant's ODE (at every RK4 stage), since they act on the plant
continuously, unlike the controller's torque that is held over a control period.

Punctual push (experiment 2): the testbed's swinging mass hits the pendulum body. It is
modelled as a horizontal force pulse ``F(t)`` (N) at height ``h`` above the pivot, whose
generalised torque on theta1 is ``F h cos(theta1)``. Shapes: rectangle, half-sine, triangle.

Held push (a drag on the 3D body, ``server/sessions/perturb.py``): a horizontal force
``perturb.force`` (N) at ``perturb.height`` (m) above the pivot along the body, held until
it is set back to 0; same generalised torque ``F h cos(theta1)``. It is logged with the
punctual push in ``push_force`` (their sum, N) and in ``disturbance``.

Scenario 3: ``D = 1/(1 + (1500 z2)^2) + 1/(1 + (20 cos t)^2)`` for t in [t0, t1] (paper:
[0, 60] s). The paper does not say where D enters; we add ``gain * D`` (N m) to the wheel
torque by default (a matched disturbance, the case super-twisting is designed for), or to
the pendulum joint. Stated assumption.
"""

from __future__ import annotations

import math
from typing import Any

from numba import njit

from sim_core.config.schema import ParamSpec, fspec
from sim_core.engine import layout as Lo

PUSH_SHAPES = ("rectangle", "half-sine", "triangle")
D_CHANNELS = ("wheel", "pendulum")

DISTURBANCE_SPECS: tuple[ParamSpec, ...] = (
    fspec("push.t", math.inf, "start time of the punctual push (inf: none)", "s", "t1", 0.0, math.inf),
    fspec(
        "push.force",
        8.0,
        "peak force of the push (assumption: a 0.2 kg mass at ~1 m/s stopped in 25 ms)",
        "N",
        "F_ext",
        -1e4,
        1e4,
    ),
    fspec("push.duration", 0.025, "duration of the push's contact", "s", "", 1e-4, 5.0),
    ParamSpec("push.shape", "choice", "half-sine", "pulse shape of the push", choices=PUSH_SHAPES),
    fspec("push.height", 0.25, "impact height above the pivot", "m", "h", 0.0, 10.0),
    ParamSpec("disturbance.d_on", "bool", False, "apply scenario 3's D(z2, t)"),
    fspec("disturbance.d_t0", 0.0, "D(z2, t) applied from", "s", "", 0.0, math.inf),
    fspec("disturbance.d_t1", 60.0, "D(z2, t) applied until (paper: 60 s)", "s", "", 0.0, math.inf),
    fspec("disturbance.d_gain", 1.0, "scale of D (paper: 1)", "N m", "", -1e3, 1e3),
    ParamSpec(
        "disturbance.d_channel", "choice", "wheel", "where D enters (assumption: the wheel torque)", choices=D_CHANNELS
    ),
    fspec("disturbance.ext_torque", 0.0, "constant external torque on the pendulum joint", "N m", "", -1e3, 1e3),
    fspec(
        "perturb.force", 0.0, "held horizontal force of a push by mouse (drag in 3D; 0: none)", "N", "F_m", -1e3, 1e3
    ),
    fspec(
        "perturb.height",
        0.25,
        "where the push by mouse acts: height above the pivot along the body (below: < 0)",
        "m",
        "h_m",
        -10.0,
        10.0,
    ),
)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def push_force(p: Any, t: float) -> float:
    """Force of the punctual push at time ``t``, N."""
    t0 = p[Lo.P_PUSH_T]
    dur = p[Lo.P_PUSH_DUR]
    if t < t0 or t >= t0 + dur:
        return 0.0
    s = (t - t0) / dur
    shape = p[Lo.P_PUSH_SHAPE]
    if shape == 0.0:
        return p[Lo.P_PUSH_F]
    if shape == 1.0:
        return p[Lo.P_PUSH_F] * math.sin(math.pi * s)
    return p[Lo.P_PUSH_F] * (1.0 - abs(2.0 * s - 1.0))


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def total_push_force(p: Any, t: float) -> float:
    """Punctual push plus the held push by mouse at time ``t``, N (the log's ``push_force``)."""
    return push_force(p, t) + p[Lo.P_PERTURB_F]


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def scenario3_shape(t: float, z2: float) -> float:
    """Scenario 3's D(z2, t) = 1/(1 + (1500 z2)^2) + 1/(1 + (20 cos t)^2) without its gain (1)."""
    a = 1500.0 * z2
    b = 20.0 * math.cos(t)
    return 1.0 / (1.0 + a * a) + 1.0 / (1.0 + b * b)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def d_scenario3(p: Any, t: float, z2: float) -> float:
    """Scenario 3's D(z2, t) times its gain, N m (0 outside its window or when off)."""
    if p[Lo.P_D_ON] == 0.0 or t < p[Lo.P_D_T0] or t > p[Lo.P_D_T1]:
        return 0.0
    return p[Lo.P_D_GAIN] * scenario3_shape(t, z2)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def matched_disturbance(p: Any, t: float, theta1: float) -> float:
    """Disturbance torque added to the wheel torque, N m."""
    if p[Lo.P_D_CHANNEL] == 0.0:
        return d_scenario3(p, t, theta1)
    return 0.0


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def pendulum_disturbance(p: Any, t: float, theta1: float) -> float:
    """Generalised external torque on the pendulum joint (push, constant torque, D), N m."""
    q = p[Lo.P_EXT_TORQUE]
    f = push_force(p, t)
    if f != 0.0:
        q += f * p[Lo.P_PUSH_H] * math.cos(theta1)
    if p[Lo.P_PERTURB_F] != 0.0:
        q += p[Lo.P_PERTURB_F] * p[Lo.P_PERTURB_H] * math.cos(theta1)
    if p[Lo.P_D_CHANNEL] == 1.0:
        q += d_scenario3(p, t, theta1)
    return q

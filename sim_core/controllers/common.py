"""What the sliding-mode controllers share: the sliding variable (31) and Lemma 1's change
of control.

All PFL-based controllers (STW, ASTW, SMC, RISE) store ``alpha1`` as their first gain
(slot ``P_C0``) and compute, from the measured state and the controller's *model*
(I, i2, m0, g):

- z1 = (I + i2) theta1_dot + i2 theta2_dot (23)-(25)
- theta1d = -arctan(z1) (26), theta1d_dot = -m0 g sin(theta1) / (1 + z1^2) (27)
- sigma = (theta1d - theta1) + alpha1 (theta1d_dot - theta1_dot) (31)

and apply tau = Theta u + Upsilon with Upsilon = P_UPS sin(theta1) (Lemma 1), where Theta
and P_UPS are either the model's (i2 I/(I+i2), i2 m0 g/(I+i2)) or overridden as gains.
"""

from __future__ import annotations

import math
from typing import Any

from numba import njit

from sim_core.config.schema import ParamSpec, fspec
from sim_core.engine import layout as Lo


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def sign(x: float) -> float:
    """sign(x) with sign(0) = 0."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return 0.0


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def twisting_term(k1: float, sigma: float) -> float:
    """-k1 |sigma|^(1/2) sign(sigma): the super-twisting output (6)/(29) is this + w, rad/s^2."""
    return -k1 * math.sqrt(abs(sigma)) * sign(sigma)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def sliding_variable(p: Any, m: Any, d: Any) -> float:
    """Compute sigma of (31) from measurement ``m``; store sigma and theta1d in ``d`` (the IWIP's;
    another system's: :mod:`sim_core.controllers.class_one_laws`, chosen by the kernel per run,
    not here: a branch here halved the IWIP loop's speed)."""
    inertia = p[Lo.P_MI]
    i2 = p[Lo.P_MI2]
    m0g = p[Lo.P_MM0] * p[Lo.P_G]
    alpha1 = p[Lo.P_C0]
    z1 = (inertia + i2) * m[1] + i2 * m[3]
    th1d = -math.atan(z1)
    th1d_dot = -m0g * math.sin(m[0]) / (1.0 + z1 * z1)
    sigma = (th1d - m[0]) + alpha1 * (th1d_dot - m[1])
    d[Lo.D_SIGMA] = sigma
    d[Lo.D_TH1D] = th1d
    return sigma


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def change_of_control(p: Any, theta1: float, u: float) -> float:
    """tau = Theta u + Upsilon sin(theta1) of Lemma 1, N m, theta1 the measured angle (rad) (the IWIP's;
    another system's: sim_core.model.class_one). The laws pass ``m[0]`` read before they write their
    diagnostics ``d``: read after, it could alias them, so its sine was computed again (8 % of a step)."""
    return p[Lo.P_THETA] * u + p[Lo.P_UPS] * math.sin(theta1)


def pfl_specs(
    name: str, alpha1: float, theta: float | None = None, upsilon: float | None = None
) -> tuple[ParamSpec, ...]:
    """The keys every PFL-based controller has: alpha1, Theta, Upsilon, antiwindup."""
    return (
        fspec(
            f"controller.{name}.alpha1",
            alpha1,
            "weight of the rate error in the sliding variable (31)",
            "s",
            "α1",
            0.0,
            100.0,
            log_scale=True,
        ),
        fspec(
            f"controller.{name}.Theta",
            theta,
            "Theta of tau = Theta u + Upsilon; null: i2 I/(I+i2) from the model",
            "kg m^2",
            "Θ",
            1e-9,
            1e3,
            nullable=True,
            log_scale=True,
            tuning_steps=(1, 4),
        ),
        fspec(
            f"controller.{name}.Upsilon",
            upsilon,
            "Upsilon = Upsilon sin(theta1); null: i2 m0 g/(I+i2) from the model",
            "N m",
            "Υ",
            -1e3,
            1e3,
            nullable=True,
            tuning_steps=(1,),
        ),
        ParamSpec(
            f"controller.{name}.antiwindup",
            "bool",
            False,
            "stop integrating while the actuator saturates in the direction the integral pushes",
        ),
    )


def resolve_pfl(cfg: dict[str, Any], name: str, model_theta: float, model_ups: float) -> tuple[float, float]:
    """(Theta, Upsilon amplitude) for controller ``name``: overrides or the model's."""
    theta = cfg[f"controller.{name}.Theta"]
    ups = cfg[f"controller.{name}.Upsilon"]
    return (model_theta if theta is None else theta, model_ups if ups is None else ups)

"""Numeric zero dynamics for the system tests: the plant's motion on sigma = 0, linearised by differences."""

from __future__ import annotations

import numpy as np
from scipy.optimize import newton

from sim_core.systems.base import ClassISystem


def shape_rate_on_sigma_zero(plant: ClassISystem, controller: ClassISystem, w: np.ndarray) -> float:
    """xi2 = q2_dot at which the controller's sigma vanishes, the plant in its normal-form
    coordinates (z1, z2, xi1) = ``w`` (the controller's model may differ from the plant), on
    the branch through xi2 = 0 (a mismatched sigma may vanish on others far away)."""

    def sigma(xi2: float) -> float:
        q, qd = plant.from_normal_form(np.array([w[0], w[1], w[2], xi2]))
        return controller.sliding_variable(q, qd)

    return float(newton(sigma, 0.0, tol=1e-14, maxiter=100))  # the branch through the upright


def zero_dynamics_field(plant: ClassISystem, controller: ClassISystem, w: np.ndarray) -> np.ndarray:
    """d/dt (z1, z2, xi1) of the plant's (5) on the controller's sigma = 0."""
    xi2 = shape_rate_on_sigma_zero(plant, controller, w)
    return np.asarray(plant.normal_form_rhs(np.array([w[0], w[1], w[2], xi2]), 0.0)[:3])


def zero_dynamics_eigenvalues(plant: ClassISystem, controller: ClassISystem, step: float = 1e-6) -> np.ndarray:
    """Eigenvalues of the Jacobian of :func:`zero_dynamics_field` at the upright, by central differences."""
    jac = np.zeros((3, 3))
    for k in range(3):
        e = np.zeros(3)
        e[k] = step
        jac[:, k] = (zero_dynamics_field(plant, controller, e) - zero_dynamics_field(plant, controller, -e)) / (
            2 * step
        )
    return np.linalg.eigvals(jac)


def matched(a: np.ndarray, b: np.ndarray, tol: float) -> bool:
    """Whether the multisets of complex numbers a and b agree within tol (relative to their size)."""
    xs = sorted(np.asarray(a, complex), key=lambda z: (z.real, z.imag))
    ys = sorted(np.asarray(b, complex), key=lambda z: (z.real, z.imag))
    return len(xs) == len(ys) and all(abs(x - y) <= tol * max(1.0, abs(y)) for x, y in zip(xs, ys, strict=True))

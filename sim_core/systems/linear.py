"""Linearised closed-loop analysis of a Class-I system at its upright: (A, B), sigma's gradient, the sliding loop, LQR.

States x = [q1, q1_dot, q2, q2_dot] (the system's units), input tau (N m). The linearisation
is taken from the system's own compiled dynamics by central differences. The sliding loop
is the design's linear skeleton: the equivalent control of sigma plus a proportional reaching
term, tau = -K x with c (A - B K) = -lam c (c = d sigma/dx), so that sigma_dot = -lam sigma;
its poles are the zero dynamics' poles on sigma = 0 and -lam (a check of both).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from sim_core.systems.base import ClassISystem

STEP = 1e-7  # central-difference step, in the states' units


@dataclass(frozen=True)
class LinearLoop:
    """A linear state feedback tau = -K x and the poles of A - B K (1/s)."""

    K: np.ndarray
    poles: tuple[complex, ...]

    @property
    def stable(self) -> bool:
        """All poles strictly in the left half-plane."""
        return all(z.real < 0.0 for z in self.poles)


def _sorted(values: np.ndarray) -> tuple[complex, ...]:
    return tuple(complex(z) for z in sorted(np.asarray(values, complex), key=lambda z: (z.real, z.imag)))


def _rhs(system: ClassISystem, x: np.ndarray, tau: float) -> np.ndarray:
    a = system.accelerations(x[[0, 2]], x[[1, 3]], tau)
    return np.array([x[1], a[0], x[3], a[1]])


def linearise(system: ClassISystem) -> tuple[np.ndarray, np.ndarray]:
    """(A 4x4, B 4x1) of the compiled dynamics at the upright."""
    x0 = system.upright()
    A = np.zeros((4, 4))
    for j in range(4):
        e = np.zeros(4)
        e[j] = STEP
        A[:, j] = (_rhs(system, x0 + e, 0.0) - _rhs(system, x0 - e, 0.0)) / (2 * STEP)
    B = ((_rhs(system, x0, STEP) - _rhs(system, x0, -STEP)) / (2 * STEP)).reshape(4, 1)
    return A, B


def controllable(A: np.ndarray, B: np.ndarray) -> bool:
    """Kalman's rank test."""
    ctrb = np.hstack([np.linalg.matrix_power(A, k) @ B for k in range(A.shape[0])])
    return bool(np.linalg.matrix_rank(ctrb) == A.shape[0])


def open_loop_poles(system: ClassISystem) -> tuple[complex, ...]:
    """Eigenvalues of A at the upright, 1/s."""
    return _sorted(np.linalg.eigvals(linearise(system)[0]))


def sigma_gradient(system: ClassISystem) -> np.ndarray:
    """c = d sigma/dx (1x4) at the upright, from the system's sliding variable (31)."""
    x0 = system.upright()
    grad = np.zeros((1, 4))
    for j in range(4):
        e = np.zeros(4)
        e[j] = STEP
        ahead, behind = x0 + e, x0 - e
        grad[0, j] = (
            system.sliding_variable(ahead[[0, 2]], ahead[[1, 3]])
            - system.sliding_variable(behind[[0, 2]], behind[[1, 3]])
        ) / (2 * STEP)
    return grad


def sliding_loop(system: ClassISystem, lam: float, plant: ClassISystem | None = None) -> LinearLoop:
    """tau = -K x with K = c (A + lam I)/(c B): sigma_dot = -lam sigma (lam in 1/s).

    ``plant`` (default: ``system``) gives (A, B), ``system`` (the controller's model) gives c =
    d sigma/dx: the ideal sliding mode on the model's sigma = 0 of a mismatched plant, whose poles
    are -lam and the plant's zero dynamics on the model's sigma = 0 (the margin's analysis)."""
    A, B = linearise(plant or system)
    c = sigma_gradient(system)
    K = (c @ (A + lam * np.eye(4))) / float((c @ B)[0, 0])
    return LinearLoop(K.reshape(4), _sorted(np.linalg.eigvals(A - B @ K)))


def lqr(system: ClassISystem, q_weights: tuple[float, float, float, float], r: float) -> LinearLoop:
    """Continuous LQR on the linearisation: cost int x' diag(q_weights) x + r tau^2 dt."""
    A, B = linearise(system)
    P = scipy.linalg.solve_continuous_are(A, B, np.diag(q_weights), np.array([[r]]))
    K = (B.T @ P) / r
    return LinearLoop(K.reshape(4), _sorted(np.linalg.eigvals(A - B @ K)))

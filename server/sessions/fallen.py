"""The ``fallen`` state of a session: the body has tipped over without the run diverging.

A run *diverges* when its state leaves sane bounds (``sim.theta1_limit``, 10 rad, or the
wheel's speed limit) and stops. A pendulum hanging near theta1 = pi with its wheel spinning
stays within those bounds for ever, yet it is not balanced: it has *fallen*. The detector
says so when the body's angle from the upright, |theta1| wrapped to (-pi, pi] (rad),
exceeds ``fallen_angle`` (default pi/2) for ``fallen_hold`` seconds of simulation time
(default 0.5 s) in a row, and says it has *recovered* once the angle stays within
``fallen_angle`` for ``fallen_hold`` again (a swing-up, or a body caught after a swing
through the bottom). Every row of the log passes through :meth:`FallenDetector.update`, so
the verdict is the same whatever the batch sizes (tested), and it is the same for every
controller, ``none`` included.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from sim_core.engine import layout as Lo


@dataclass(frozen=True)
class Transition:
    """The state changed at control step ``step`` (time ``t``, s): ``fallen`` True or False."""

    step: int
    t: float
    fallen: bool


@njit("float64(float64)", cache=True, nogil=True, error_model="numpy")
def _tilt(theta1: float) -> float:
    """The body's angle from the upright, |theta1| wrapped to [0, pi] (rad): the one formula."""
    return abs((theta1 + math.pi) % (2.0 * math.pi) - math.pi)  # Python's (and np.remainder's) sign rule


@njit("float64[:](float64[:])", cache=True, nogil=True, error_model="numpy")
def _tilts(theta1: Any) -> Any:
    out = np.empty(theta1.shape[0])
    for i in range(theta1.shape[0]):
        out[i] = _tilt(theta1[i])
    return out


def tilt(theta1: np.ndarray) -> np.ndarray:
    """:func:`_tilt` of every angle of ``theta1`` (rad)."""
    return np.asarray(_tilts(np.ascontiguousarray(theta1, dtype=np.float64)))


@njit(
    "int64(float64[:, :], int64, int64, float64, float64, float64[:], int64[:])",
    cache=True,
    nogil=True,
    error_model="numpy",
)  # eager (compiled or loaded from the cache at import): the first tick does not compile
def _scan(rows: Any, c_t: int, c_th1: int, angle: float, hold: float, state: Any, flips: Any) -> int:
    """Pass ``rows`` through the detector: ``state`` = [fallen (0 or 1), start of the current
    streak of the opposite condition (s, NaN: none)], updated in place; the rows at which the
    state flips are written to ``flips``; returns how many."""
    m = 0
    for i in range(rows.shape[0]):
        down = _tilt(rows[i, c_th1]) > angle
        if down == (state[0] != 0.0):
            state[1] = math.nan
            continue
        t = rows[i, c_t]
        if math.isnan(state[1]):
            state[1] = t
        if t - state[1] >= hold - 1e-12:
            state[0] = 0.0 if state[0] != 0.0 else 1.0
            state[1] = math.nan
            flips[m] = i
            m += 1
    return m


@njit("int64(float64[:, :], float64, float64, float64[:], int64[:])", cache=True, nogil=True, error_model="numpy")
def scan_rows(rows: Any, angle: float, hold: float, state: Any, flips: Any) -> int:
    """:func:`_scan` of log rows (n x ``layout.COLUMNS``)."""
    return _scan(rows, Lo.L_T, Lo.L_TH1, angle, hold, state, flips)


class FallenDetector:
    """Fallen / recovered from the log's rows (see the module docstring).

    ``angle``: rad from the upright beyond which the body counts as down; ``hold``: simulated
    seconds the condition must last before the state flips (either way).
    """

    def __init__(self, angle: float = math.pi / 2, hold: float = 0.5) -> None:
        self.angle = float(angle)
        self.hold = float(hold)
        self.fallen = False
        self.fallen_t: float | None = None  # s: when the current fall was detected
        self._state = np.array([0.0, math.nan])  # fallen, start of the current opposite streak (s)

    def update(self, rows: np.ndarray, first_step: int) -> list[Transition]:
        """Feed the next rows (rows x ``layout.COLUMNS``; the first is control step
        ``first_step``); returns the transitions they contain, in order."""
        n = rows.shape[0]
        if n == 0:
            return []
        flips = np.empty(n, dtype=np.int64)
        m = scan_rows(rows, self.angle, self.hold, self._state, flips)
        return self.flipped(rows, first_step, flips[:m])

    @property
    def state(self) -> np.ndarray:
        """The state vector :func:`scan_rows` updates (replaced only with the object)."""
        return self._state

    def flipped(self, rows: np.ndarray, first_step: int, flips: np.ndarray) -> list[Transition]:
        """The transitions at positions ``flips`` of ``rows`` (first: step ``first_step``), which
        :func:`scan_rows` found and already counted in :attr:`state`."""
        out: list[Transition] = []
        for j in flips.tolist():
            self.fallen = not self.fallen
            t = float(rows[j, Lo.L_T])
            self.fallen_t = t if self.fallen else None
            out.append(Transition(first_step + j, t, self.fallen))
        return out

    def describe(self) -> str:
        """One line for the banner: what the state means, with the thresholds."""
        return f"|theta1| more than {math.degrees(self.angle):g} deg from the upright for {self.hold:g} s"

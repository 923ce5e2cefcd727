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

import numpy as np

from sim_core import layout as Lo


@dataclass(frozen=True)
class Transition:
    """The state changed at control step ``step`` (time ``t``, s): ``fallen`` True or False."""

    step: int
    t: float
    fallen: bool


def tilt(theta1: np.ndarray) -> np.ndarray:
    """The body's angle from the upright, |theta1| wrapped to [0, pi] (rad)."""
    return np.abs(np.remainder(theta1 + math.pi, 2.0 * math.pi) - math.pi)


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
        self._streak_t: float | None = None  # s: start of the current streak of the opposite condition

    def update(self, rows: np.ndarray, first_step: int) -> list[Transition]:
        """Feed the next rows (rows x ``layout.COLUMNS``; the first is control step
        ``first_step``); returns the transitions they contain, in order."""
        out: list[Transition] = []
        n = rows.shape[0]
        if n == 0:
            return out
        t = rows[:, Lo.L_T]
        down = tilt(rows[:, Lo.L_TH1]) > self.angle
        i = 0
        while i < n:
            # rows i.. that contradict the current state (down while up, up while down)
            against = down[i:] != self.fallen
            if not against[0]:
                self._streak_t = None
                agree = np.flatnonzero(against)
                if agree.size == 0:
                    return out
                i += int(agree[0])
                continue
            if self._streak_t is None:
                self._streak_t = float(t[i])
            stop = np.flatnonzero(~against)
            end = n if stop.size == 0 else i + int(stop[0])  # the streak covers rows i..end-1
            due = np.flatnonzero(t[i:end] - self._streak_t >= self.hold - 1e-12)
            if due.size:
                j = i + int(due[0])
                self.fallen = not self.fallen
                self.fallen_t = float(t[j]) if self.fallen else None
                self._streak_t = None
                out.append(Transition(first_step + j, float(t[j]), self.fallen))
                i = j + 1
                continue
            if end < n:
                self._streak_t = None
            i = end
        return out

    def describe(self) -> str:
        """One line for the banner: what the state means, with the thresholds."""
        return f"|theta1| more than {math.degrees(self.angle):g} deg from the upright for {self.hold:g} s"

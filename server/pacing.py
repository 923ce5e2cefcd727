"""Pacing: how many whole control steps a session owes the wall clock.

The simulation advances only in whole control steps; the monotonic wall clock only says how
many are due. A :class:`Pacer` holds an anchor (wall time, step index) and a speed factor:
step ``k`` is due at wall time ``anchor_wall + (k - anchor_step) dt / speed``. It is pure
arithmetic on the times it is given, so tests drive it with a fake clock.

The re-sync rule is in wall time: a run more than ``resync_threshold`` wall-clock seconds
behind its schedule drops the backlog, at any speed (at 10x, 0.1 s of simulation is only
10 ms of wall clock, which a busy machine loses routinely).
"""

from __future__ import annotations

import math
from collections import deque

MIN_SPEED = 0.1
MAX_SPEED = 10.0


class Pacer:
    """Whole-step pacing of one session against a wall clock (all times in seconds)."""

    def __init__(self, dt: float, speed: float = 1.0, rtf_window: float = 1.0) -> None:
        self.dt = dt
        self.speed = speed
        self.rtf_window = rtf_window
        self.anchor_wall = 0.0
        self.anchor_step = 0
        self.resyncs = 0
        self.skipped = 0.0  # simulation seconds dropped by re-syncs
        self._history: deque[tuple[float, int]] = deque()

    def anchor(self, now: float, step: int, dt: float | None = None, speed: float | None = None) -> None:
        """Restart the schedule: ``step`` is due at ``now`` (after start, speed change, reset)."""
        if dt is not None:
            self.dt = dt
        if speed is not None:
            self.speed = speed
        self.anchor_wall = now
        self.anchor_step = step
        self._history.clear()

    def due(self, now: float) -> int:
        """Index of the step the simulation should have reached at wall time ``now``."""
        elapsed = max(0.0, now - self.anchor_wall)
        return self.anchor_step + math.floor(elapsed * self.speed / self.dt + 1e-9)

    def due_wall(self, step: int) -> float:
        """Wall time at which simulation step ``step`` is due, s."""
        return self.anchor_wall + (step - self.anchor_step) * self.dt / self.speed

    def lag(self, now: float, step: int) -> float:
        """Wall-clock seconds by which step ``step`` trails the schedule at ``now`` (>= 0)."""
        return max(0.0, now - self.due_wall(step))

    def behind(self, now: float, step: int) -> float:
        """Simulation seconds by which the run trails the schedule at ``now``."""
        return self.lag(now, step) * self.speed

    def overdue(self, now: float, step: int, threshold: float, allowance: float = 0.0) -> bool:
        """True when step ``step`` trails the schedule at ``now`` by more than ``threshold``
        plus ``allowance`` seconds of wall clock (the re-sync rule, in wall time at any speed)."""
        return self.lag(now, step) - allowance > threshold

    def resync(self, now: float, step: int) -> float:
        """Drop the backlog (skip, don't race): ``step`` is due now; returns the skipped simulation time, s."""
        skipped = self.behind(now, step)
        self.resyncs += 1
        self.skipped += skipped
        self.anchor_wall = now
        self.anchor_step = step
        return skipped

    def owed(self, now: float, step: int, threshold: float, allowance: float) -> int:
        """Steps due at ``now`` beyond ``step`` (:meth:`due`), or -1 when :meth:`overdue` (one
        call for the loop's lockstep plan, ``server/lockstep.py``)."""
        if self.lag(now, step) - allowance > threshold:
            return -1
        return max(0, self.due(now) - step)

    def record(self, now: float, step: int) -> None:
        """Note that the run stood at ``step`` at wall time ``now`` (for the real-time factor)."""
        self._history.append((now, step))
        while len(self._history) > 2 and now - self._history[1][0] >= self.rtf_window:
            self._history.popleft()

    def rtf(self) -> float:
        """Achieved real-time factor over about the last ``rtf_window`` s (0 until measured)."""
        if len(self._history) < 2:
            return 0.0
        (w0, k0), (w1, k1) = self._history[0], self._history[-1]
        if w1 <= w0:
            return 0.0
        return (k1 - k0) * self.dt / (w1 - w0)

"""Pacing: how many whole control steps a session owes the wall clock.

The simulation advances only in whole control steps; the monotonic wall clock only says how
many are due. A :class:`Pacer` holds an anchor (wall time, step index) and a speed factor:
step ``k`` is due at wall time ``anchor_wall + (k - anchor_step) dt / speed``. It is pure
arithmetic on the times it is given, so tests drive it with a fake clock.

The re-sync rule is in wall time: a run more than ``resync_threshold`` wall-clock seconds
behind its schedule drops the backlog, at any speed (at 10x, 0.1 s of simulation is only
10 ms of wall clock, which a busy machine loses routinely).

A pacer is plain Python numbers (no vector, no compiled rule: a tick asks it a few questions
and the answers cost less than the calls). The real-time factor's history is a bounded
deque of :data:`RING_SIZE` (wall time, step) records: exact while at most that many records
fall within ``rtf_window`` (the loop records once per tick, and ``tick_hz`` is at most 1000);
beyond, the oldest go early (the window shortens).
"""

from __future__ import annotations

import math
from collections import deque

MIN_SPEED = 0.1
MAX_SPEED = 10.0
RING_SIZE = 1024  # (wall s, step) records of the real-time factor's history at most


class Pacer:
    """Whole-step pacing of one session against a wall clock (all times in seconds)."""

    def __init__(self, dt: float, speed: float = 1.0, rtf_window: float = 1.0) -> None:
        self.dt = dt  # control period, s
        self.speed = speed  # speed factor (simulation s per wall s)
        self.rtf_window = rtf_window  # s of wall clock the real-time factor looks back
        self.anchor_wall = 0.0  # s
        self.anchor_step = 0
        self.resyncs = 0
        self.skipped = 0.0  # simulation seconds dropped by re-syncs
        self.history: deque[tuple[float, int]] = deque(maxlen=RING_SIZE)  # (wall s, step), oldest first

    def anchor(self, now: float, step: int, dt: float | None = None, speed: float | None = None) -> None:
        """Restart the schedule: ``step`` is due at ``now`` (after start, speed change, reset)."""
        if dt is not None:
            self.dt = dt
        if speed is not None:
            self.speed = speed
        self.anchor_wall = now
        self.anchor_step = step
        self.history.clear()

    def due(self, now: float) -> int:
        """Index of the step the simulation should have reached at wall time ``now``."""
        elapsed = max(0.0, now - self.anchor_wall)
        return self.anchor_step + math.floor(elapsed * self.speed / self.dt + 1e-9)

    def due_wall(self, step: int) -> float:
        """Wall time at which simulation step ``step`` is due, s."""
        return self.anchor_wall + (step - self.anchor_step) * self.dt / self.speed

    def lag(self, now: float, step: int) -> float:
        """Wall-clock seconds by which step ``step`` trails the schedule at ``now`` (>= 0)."""
        return max(0.0, now - (self.anchor_wall + (step - self.anchor_step) * self.dt / self.speed))

    def behind(self, now: float, step: int) -> float:
        """Simulation seconds by which the run trails the schedule at ``now``."""
        return self.lag(now, step) * self.speed

    def overdue(self, now: float, step: int, threshold: float, allowance: float = 0.0) -> bool:
        """True when step ``step`` trails the schedule at ``now`` by more than ``threshold``
        plus ``allowance`` seconds of wall clock (the re-sync rule, in wall time at any speed)."""
        return self.lag(now, step) - allowance > threshold

    def resync(self, now: float, step: int) -> float:
        """Drop the backlog (skip, don't race): ``step`` is due now; returns the skipped simulation time, s."""
        skipped = self.lag(now, step) * self.speed
        self.resyncs += 1
        self.skipped += skipped
        self.anchor_wall = now
        self.anchor_step = step
        return skipped

    def owed(self, now: float, step: int, threshold: float, allowance: float) -> int:
        """Steps due at ``now`` beyond ``step`` (:meth:`due`), or -1 when :meth:`overdue`."""
        if self.overdue(now, step, threshold, allowance):
            return -1
        return max(0, self.due(now) - step)

    def record(self, now: float, step: int) -> None:
        """Note that the run stood at ``step`` at wall time ``now`` (for the real-time factor):
        the newest record, the records older than the second one within ``rtf_window`` of
        ``now`` dropped (two stay)."""
        history = self.history
        history.append((now, step))
        window = self.rtf_window
        while len(history) > 2 and now - history[1][0] >= window:
            history.popleft()

    def rtf(self) -> float:
        """Achieved real-time factor over about the last ``rtf_window`` s (0 until measured)."""
        history = self.history
        if len(history) < 2:
            return 0.0
        (w0, k0), (w1, k1) = history[0], history[-1]
        if w1 <= w0:
            return 0.0
        return (k1 - k0) * self.dt / (w1 - w0)

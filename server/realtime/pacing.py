"""Pacing: how many whole control steps a session owes the wall clock.

The simulation advances only in whole control steps; the monotonic wall clock only says how
many are due. A :class:`Pacer` holds an anchor (wall time, step index) and a speed factor:
step ``k`` is due at wall time ``anchor_wall + (k - anchor_step) dt / speed``. It is pure
arithmetic on the times it is given, so tests drive it with a fake clock.

The re-sync rule is in wall time: a run more than ``resync_threshold`` wall-clock seconds
behind its schedule drops the backlog, at any speed (at 10x, 0.1 s of simulation is only
10 ms of wall clock, which a busy machine loses routinely).

A pacer's whole state is one float64 vector (:attr:`Pacer.state`, layout below) and every
rule is one function of it (``register_jitable``), run by Python for the Python methods; the
compiled status writer (``server/streaming/status.py``) reads the real-time factor from the
same vector with the same function. The real-time
factor's history is a fixed ring of :data:`RING_SIZE` (wall time, step) records: exact while
at most that many records fall within ``rtf_window`` (the loop records once per tick, and
``tick_hz`` is at most 1000); beyond, the oldest go early (the window shortens).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba.extending import register_jitable

MIN_SPEED = 0.1
MAX_SPEED = 10.0

# the state vector: the anchor (wall s, step), speed factor, dt (s), RTF window (s), re-syncs
# (count), skipped (simulation s), the ring's oldest record and count, then the ring's
# (wall s, step) pairs
ANCHOR_WALL, ANCHOR_STEP, SPEED, DT, RTF_WINDOW, RESYNCS, SKIPPED, RING_HEAD, RING_COUNT = range(9)
RING = 9  # index of the ring's first record
RING_SIZE = 1024  # records (16 KiB a session)
STATE_SIZE = RING + 2 * RING_SIZE


@register_jitable
def due_wall(state: Any, step: int) -> float:
    """Wall time at which simulation step ``step`` is due, s."""
    return state[ANCHOR_WALL] + (step - state[ANCHOR_STEP]) * state[DT] / state[SPEED]


@register_jitable
def lag(state: Any, now: float, step: int) -> float:
    """Wall-clock seconds by which step ``step`` trails the schedule at ``now`` (>= 0)."""
    return max(0.0, now - due_wall(state, step))


@register_jitable
def due(state: Any, now: float) -> int:
    """Index of the step the simulation should have reached at wall time ``now``."""
    elapsed = max(0.0, now - state[ANCHOR_WALL])
    return int(state[ANCHOR_STEP]) + math.floor(elapsed * state[SPEED] / state[DT] + 1e-9)


@register_jitable
def owed(state: Any, now: float, step: int, threshold: float, allowance: float) -> int:
    """Steps due at ``now`` beyond ``step`` (:func:`due`), or -1 when more than ``threshold``
    plus ``allowance`` s of wall clock behind (:meth:`Pacer.overdue`)."""
    if lag(state, now, step) - allowance > threshold:
        return -1
    return max(0, due(state, now) - step)


@register_jitable
def resync(state: Any, now: float, step: int) -> float:
    """Drop the backlog: ``step`` is due at ``now``; returns the skipped simulation time, s."""
    skipped = lag(state, now, step) * state[SPEED]
    state[RESYNCS] += 1.0
    state[SKIPPED] += skipped
    state[ANCHOR_WALL] = now
    state[ANCHOR_STEP] = step
    return skipped


@register_jitable
def record(state: Any, now: float, step: int) -> None:
    """Note that the run stood at ``step`` at wall time ``now``: the newest record of the ring,
    whose records older than the second one within ``rtf_window`` of ``now`` go (two stay)."""
    head, count = int(state[RING_HEAD]), int(state[RING_COUNT])
    if count == RING_SIZE:  # full: the oldest goes (see the module docstring)
        head = (head + 1) % RING_SIZE
        count -= 1
    j = RING + 2 * ((head + count) % RING_SIZE)
    state[j] = now
    state[j + 1] = step
    count += 1
    while count > 2 and now - state[RING + 2 * ((head + 1) % RING_SIZE)] >= state[RTF_WINDOW]:
        head = (head + 1) % RING_SIZE
        count -= 1
    state[RING_HEAD] = head
    state[RING_COUNT] = count


@register_jitable
def rtf(state: Any) -> float:
    """Achieved real-time factor over the ring's records (0 until two are there)."""
    head, count = int(state[RING_HEAD]), int(state[RING_COUNT])
    if count < 2:
        return 0.0
    first = RING + 2 * head
    last = RING + 2 * ((head + count - 1) % RING_SIZE)
    w0, k0, w1, k1 = state[first], state[first + 1], state[last], state[last + 1]
    if w1 <= w0:
        return 0.0
    return (k1 - k0) * state[DT] / (w1 - w0)


class _Field:
    """A pacer attribute kept in its state vector (``as_int``: a count or step index)."""

    def __init__(self, index: int, as_int: bool = False) -> None:
        self.index = index
        self.as_int = as_int

    def __get__(self, obj: Any, objtype: type | None = None) -> Any:
        value = obj.state.item(self.index)
        return int(value) if self.as_int else value

    def __set__(self, obj: Any, value: float) -> None:
        obj.state[self.index] = value


class Pacer:
    """Whole-step pacing of one session against a wall clock (all times in seconds)."""

    dt = _Field(DT)  # control period, s
    speed = _Field(SPEED)  # speed factor (simulation s per wall s)
    rtf_window = _Field(RTF_WINDOW)  # s of wall clock the real-time factor looks back
    anchor_wall = _Field(ANCHOR_WALL)  # s
    anchor_step = _Field(ANCHOR_STEP, as_int=True)
    resyncs = _Field(RESYNCS, as_int=True)
    skipped = _Field(SKIPPED)  # simulation seconds dropped by re-syncs

    def __init__(self, dt: float, speed: float = 1.0, rtf_window: float = 1.0) -> None:
        self.state = np.zeros(STATE_SIZE)  # (module docstring)
        self.dt = dt
        self.speed = speed
        self.rtf_window = rtf_window

    def anchor(self, now: float, step: int, dt: float | None = None, speed: float | None = None) -> None:
        """Restart the schedule: ``step`` is due at ``now`` (after start, speed change, reset)."""
        if dt is not None:
            self.dt = dt
        if speed is not None:
            self.speed = speed
        self.anchor_wall = now
        self.anchor_step = step
        self.state[RING_HEAD] = self.state[RING_COUNT] = 0.0

    def due(self, now: float) -> int:
        """Index of the step the simulation should have reached at wall time ``now``."""
        return int(due(self.state, now))

    def due_wall(self, step: int) -> float:
        """Wall time at which simulation step ``step`` is due, s."""
        return float(due_wall(self.state, step))

    def lag(self, now: float, step: int) -> float:
        """Wall-clock seconds by which step ``step`` trails the schedule at ``now`` (>= 0)."""
        return float(lag(self.state, now, step))

    def behind(self, now: float, step: int) -> float:
        """Simulation seconds by which the run trails the schedule at ``now``."""
        return self.lag(now, step) * self.speed

    def overdue(self, now: float, step: int, threshold: float, allowance: float = 0.0) -> bool:
        """True when step ``step`` trails the schedule at ``now`` by more than ``threshold``
        plus ``allowance`` seconds of wall clock (the re-sync rule, in wall time at any speed)."""
        return self.lag(now, step) - allowance > threshold

    def resync(self, now: float, step: int) -> float:
        """Drop the backlog (skip, don't race): ``step`` is due now; returns the skipped simulation time, s."""
        return float(resync(self.state, now, step))

    def owed(self, now: float, step: int, threshold: float, allowance: float) -> int:
        """Steps due at ``now`` beyond ``step`` (:meth:`due`), or -1 when :meth:`overdue`."""
        return int(owed(self.state, now, step, threshold, allowance))

    def record(self, now: float, step: int) -> None:
        """Note that the run stood at ``step`` at wall time ``now`` (for the real-time factor)."""
        record(self.state, now, step)

    def rtf(self) -> float:
        """Achieved real-time factor over about the last ``rtf_window`` s (0 until measured)."""
        return float(rtf(self.state))

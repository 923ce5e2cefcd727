"""A session's loop state as one float64 vector, read and written by the lockstep's call.

The numbers a simply-running tick reads and updates (``server/realtime/lockstep.py``) live in
``Session.tick_state``, one vector per session (never replaced); the session keeps its usual
attributes for them (``lag``, ``jitter``, ``_cost``...) as views of its entries
(:class:`Entry`), so the Python path and the compiled call share one copy. Step indices are
stored as float64 (exact below 2**53). The run library recorder's checkpoint schedule is
mirrored here by :meth:`Session._mirror_recorder` after each of the loop's checkpoints: a
mirror that is behind (a checkpoint taken elsewhere) only sends a tick to Python early.
"""

from __future__ import annotations

import math
from typing import Any, Generic, TypeVar

import numpy as np
from numba.extending import register_jitable

(
    COST,  # estimated wall time per control step, s (NaN: not measured yet)
    LAG,  # s of wall clock the run trails its schedule (after the last tick)
    JITTER,  # s the last tick started late
    ROOM_UNTIL,  # step up to which the log has room without rechecking the limits (Session._room)
    PUBLISHED,  # the first step not yet sent to the clients
    NEXT_FLUSH,  # wall time the next batch is due, s
    LAST_FLUSH,  # wall time of the last batch, s
    RECORDED,  # 1.0 when a run library recorder checkpoints the session
    CK_LAST,  # the recorder's last checkpoint, wall s
    CK_INTERVAL,  # its checkpoint interval, wall s
    CK_SAVED,  # the first step it has not handed over
    CK_HALF,  # half its window, rows (an early checkpoint once that many wait)
    CK_BACKOFF,  # no early checkpoint before this wall time, s
    RUNNING,  # 1.0 while the session runs on its own (Session.running)
    ANCHOR_DUE,  # 1.0 until its pacer is anchored at the next tick (Session._needs_anchor)
    SCHEDULED,  # imported changes waiting for their steps (len(Session._scheduled))
    DIRTY,  # 1.0 when the clients should get a batch even without new rows (Session._dirty)
    EVENTS,  # events of the run (len(Session._events))
    EVENTS_PUBLISHED,  # of them, those sent to the clients
    GENERATION,  # +1 whenever the session's simulation, metrics or fallen detector is replaced
    PLAN,  # +1 whenever what its frames' plan holds may change (clients, note, divergence, falls: server/streaming/frames.py)
    BUSY,  # threads holding or waiting for the session's lock (server/realtime/session_lock.py): the loop skips it
) = range(22)
SIZE = 22
V = TypeVar("V")


def new_state() -> np.ndarray:
    """A fresh vector: nothing measured, nothing sent, no recorder."""
    state = np.zeros(SIZE)
    state[COST] = math.nan
    state[ROOM_UNTIL] = -1.0
    state[NEXT_FLUSH] = state[LAST_FLUSH] = -math.inf
    state[ANCHOR_DUE] = 1.0
    return state


class Entry:
    """A float attribute kept in the owner's ``tick_state`` entry ``index``."""

    def __init__(self, index: int) -> None:
        self.index = index

    def __get__(self, obj: Any, objtype: type | None = None) -> Any:
        return obj.tick_state.item(self.index)

    def __set__(self, obj: Any, value: float) -> None:
        obj.tick_state[self.index] = value


class BoolEntry(Entry):
    """A bool attribute kept in ``tick_state`` (1.0: True)."""

    def __get__(self, obj: Any, objtype: type | None = None) -> Any:
        return obj.tick_state.item(self.index) != 0.0

    def __set__(self, obj: Any, value: float) -> None:
        obj.tick_state[self.index] = 1.0 if value else 0.0


class Replaced(Generic[V]):
    """An attribute holding an object the lockstep's table points into (the simulation, the
    metrics, the fallen detector): replacing it adds 1 to ``tick_state``'s ``GENERATION``, so
    the compiled call refills the session's slot before it reads anything else of it. (No
    ``__get__``: reads find the value in the instance's dict at a plain attribute's speed.)"""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __set__(self, obj: Any, value: V) -> None:
        obj.__dict__[self.name] = value
        obj.tick_state[GENERATION] += 1.0


class Replans(Generic[V]):
    """An attribute a session's frames' plan is made from (``server/streaming/frames.py``; its ``note``):
    setting it adds 1 to ``tick_state``'s ``PLAN``, so the plan is made again before the next
    frame. (No ``__get__``, as :class:`Replaced`.)"""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __set__(self, obj: Any, value: V) -> None:
        obj.__dict__[self.name] = value
        obj.tick_state[PLAN] += 1.0


class IntEntry(Entry):
    """An int attribute (a step index) kept in ``tick_state`` (exact below 2**53)."""

    def __get__(self, obj: Any, objtype: type | None = None) -> Any:
        return int(obj.tick_state.item(self.index))


class OptionalEntry(Entry):
    """A float attribute that may be None (stored as NaN) kept in ``tick_state``."""

    def __get__(self, obj: Any, objtype: type | None = None) -> Any:
        value = obj.tick_state.item(self.index)
        return None if value != value else value  # (NaN: None)

    def __set__(self, obj: Any, value: float | None) -> None:
        obj.tick_state[self.index] = math.nan if value is None else value


@register_jitable
def checkpoint_due(
    now: float, k: float, last: float, interval: float, saved: float, half: float, backoff: float
) -> bool:
    """The run library's checkpoint rule (``SessionRecorder.checkpoint``): due every
    ``interval`` s of wall clock since ``last``, or sooner once ``half`` a window of rows waits
    (steps ``saved..k``) and the queue's back-off (until ``backoff``, s) is over."""
    return now - last >= interval or (k - saved >= half and now >= backoff)


@register_jitable
def flush_due(state: Any, now: float, k: int, tick_period: float, stream_period: float, heartbeat: float) -> bool:
    """The stream's batch rule (``Session._publish``), at wall time ``now`` (s) with the run at
    step ``k``: with news (rows, events or changes not sent) a batch is due on a fixed schedule
    of ``stream_period`` s (half a tick early at most, so late ticks do not lower the average
    rate), else a heartbeat every ``heartbeat`` s. When due, the schedule moves on (restarted
    when far off) and True is returned: the caller sends the batch."""
    news = state[DIRTY] != 0.0 or state[EVENTS] > state[EVENTS_PUBLISHED] or k > state[PUBLISHED]
    if news:
        period = stream_period
        due = now >= state[NEXT_FLUSH] - 0.5 * tick_period
    else:
        period = heartbeat
        due = now - state[LAST_FLUSH] >= heartbeat
    if due:
        state[LAST_FLUSH] = now
        upcoming = state[NEXT_FLUSH] + period
        if not now - period <= upcoming <= now + period:  # first batch, or far off: restart
            upcoming = now + period
        state[NEXT_FLUSH] = upcoming
    return due

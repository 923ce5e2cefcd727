"""A session's lock: reentrant, its holders counted where the loop's compiled call reads them.

The loop takes no lock per session. It holds its worker's *gate* (one :class:`Gate`) for a
whole tick and the lockstep steps only the sessions whose count (``tick_state[BUSY]``) is 0
(``server/realtime/lockstep.py``). A thread takes a session's :class:`SessionLock` by counting itself
in while holding the gate, so never during a tick, and then taking the session's own lock;
it counts itself out after releasing it. So a session whose count is 0 when a tick starts has
no holder and gets none before the tick ends, and a session with a holder or a waiter is
skipped by that tick: what the per-session locks the loop took before gave, for one lock per
tick instead of one per session. The holder's reentrant acquisitions touch neither the gate
nor the count, and the loop's own acquisitions during a tick (the sessions Python ticks) take
the gate reentrantly. A thread waits for the gate at most one tick's work, as it waited for
a session's lock the loop held. Elsewhere, "under the session's lock" means either: the
caller holds it, or the caller is the loop in a tick that did not skip the session.
"""

from __future__ import annotations

import threading
import time
from threading import get_ident
from types import TracebackType

import numpy as np

Gate = threading.RLock  # (the loop thread takes it again for the sessions Python ticks)


class SessionLock:
    """A reentrant lock whose holders and waiters are counted in ``state[index]`` (module docstring)."""

    __slots__ = ("_count", "_depth", "_gate", "_index", "_lock", "_owner", "_state")

    def __init__(self, state: np.ndarray, index: int, gate: threading.RLock) -> None:
        self._state = state  # (the session's tick_state: its entry ``index`` counts)
        self._index = index
        self._gate = gate
        self._lock = threading.Lock()
        self._count = threading.Lock()  # (held only to change the count: never while waiting)
        self._owner: int | None = None  # the holding thread's ident
        self._depth = 0

    def _add(self, n: float) -> None:
        with self._count:
            self._state[self._index] += n

    def acquire(self, blocking: bool = True, timeout: float = -1.0) -> bool:
        """Take the lock (as ``threading.RLock.acquire``: ``timeout`` in s, -1 for none);
        True if taken."""
        me = get_ident()
        if self._owner == me:
            self._depth += 1
            return True
        deadline = time.monotonic() + timeout if blocking and timeout >= 0 else None
        if not self._gate.acquire(blocking, timeout if blocking else -1.0):
            return False
        try:
            self._add(1.0)
        finally:
            self._gate.release()
        left = -1.0 if deadline is None else max(0.0, deadline - time.monotonic())
        if self._lock.acquire(blocking, left if blocking else -1.0):
            self._owner = me
            self._depth = 1
            return True
        self._add(-1.0)
        return False

    def release(self) -> None:
        """Release once; the last release of the holder frees the lock and counts it out."""
        if self._owner != get_ident():
            raise RuntimeError("cannot release un-acquired lock")
        self._depth -= 1
        if self._depth:
            return
        self._owner = None
        self._lock.release()
        self._add(-1.0)  # (after: a waiter already counted keeps the count above 0)

    def held(self) -> bool:
        """True when the calling thread holds the lock."""
        return self._owner == get_ident()

    def __enter__(self) -> bool:
        return self.acquire()

    def __exit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, traceback: TracebackType | None
    ) -> None:
        self.release()

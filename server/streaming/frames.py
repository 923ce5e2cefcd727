"""The lockstep's third call: every due binary batch of a tick written in one compiled call.

After the lockstep's two calls (``server/realtime/lockstep.py``), the sessions whose batch is due get
their frames here, with no Python per session: one nopython call writes, for every (session,
view codec) pair of the session's *plan*, the status block
(:func:`server.streaming.status.session_block`'s numbers) and the frame
(:func:`server.streaming.codec.write_log_frame`'s bytes, through the same ``_fill``) into one
preallocated buffer of :data:`BUFFER_BYTES`, and marks the rows sent in the session's loop
state (as ``Session._flush`` does; a session without clients only has its rows marked sent).
Python then hands one :class:`~server.streaming.queue.Frame` per view, a slice of a read-only view of
that buffer (no copy), to the offers of its clients (``Subscriber.offer_frame``). A buffer is
not written again while a frame holds it (a weak reference to the view tells): the next tick
takes another of at most :data:`SHARED_BUFFERS`, and when all are held, writes into a spare
one and copies the frames out (one ``bytes`` for the tick). A client behind queues its frames
as their own bytes (``server/streaming/queue.py``), so each client holds one tick's buffer at most.

A session's plan is what its frames need that its arrays do not hold: its clients grouped by
view codec, their header and trailer (state, reason) bytes, and five status numbers (when it
diverged, fell, its clients, the settling dwell). It is made in Python at the first due batch
after anything it holds may have changed: the call uses it only while the session's ``PLAN``
(renewed by ``Session._replan``: a client comes or goes, the note is set, the run diverges or
falls or rises; and by the lockstep for every session Python stepped, ticked or refilled, not
one it only took a checkpoint of), ``GENERATION`` and
``RUNNING`` are those it was made at, and otherwise leaves the session to ``_flush`` once and
the plan is made again. A session the call refuses (events in its batch, a JSON client, more
than :data:`MAX_VIEWS` views, an unfit slot, a log out of bounds, no room left in the buffer)
is left untouched and takes ``Session._flush``, the one path for everything else (JSON
clients, a step request's chunks, history). The frames are those ``_flush`` sends, byte for
byte (tested: ``tests/server/test_frames.py``).
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Callable
from functools import lru_cache
from typing import TYPE_CHECKING, Any

import numpy as np
from numba import carray, njit

from server.realtime import pacing as P
from server.realtime import tickstate as T
from server.realtime.pointers import f64, i64, u8
from server.sessions.live_metrics import STATE_SIZE
from server.streaming.codec import _fill, codec_for, head_layout, kept_of
from server.streaming.queue import Frame
from server.streaming.status import N_STATUS, session_block, strings_trailer
from sim_core.engine import layout as Lo
from sim_core.engine.simulation import BASE, K

if TYPE_CHECKING:
    from server.sessions.session import Session
    from server.streaming.codec import ViewCodec
    from server.streaming.queue import Subscriber

BUFFER_BYTES = 1 << 20  # one tick's frames at most (30 sessions' page views: ~90 kB); the rest: _flush
SHARED_BUFFERS = 4  # buffers queued frames may hold at once; all held: the tick's frames are copied out
MAX_VIEWS = 4  # distinct views (codecs) of one session's clients the call writes; more: _flush
# a slot's plan (plan[i]): the loop state's PLAN, GENERATION and RUNNING it was made at, and the
# number of views (-1: not for the call, e.g. a JSON client: _flush)
_P_PLAN, _P_GENERATION, _P_RUNNING, _P_VIEWS = range(4)
_N_PLAN = 4
# a view's job (jobs[i, v]): the header's address and bytes (the codec's ``head``), the trailer's
_HEAD, _HEAD_N, _META, _META_N = range(4)
_N_JOB = 4
# a session's numbers the arrays do not hold (numbers[i]): diverged_t (s, NaN: null), fallen
# (1.0/0.0), fallen_t (s, NaN: null), clients, dwell_n (samples)
_N_NUMBERS = 5
# a due slot's verdict: its frames written (or, without clients, its rows marked sent), its plan
# out of date (made again; _flush this time), refused (events in the batch, not for the call,
# out of bounds, no room left: _flush)
WRITTEN, STALE, REFUSED = range(3)
# written[w]: the (slot, view) pair's index (slot * MAX_VIEWS + view), the frame's start and end
# in the buffer, the batch's steps
_N_WRITTEN = 4


# (keeps the GIL, as a live frame's writer does: a few microseconds, and releasing it could let
# another thread hold it for up to the switch interval)
@njit(cache=True, error_model="numpy")
def _write_due(
    address: Any,
    size: Any,
    cols: Any,
    due: Any,
    n_due: int,
    plan: Any,
    jobs: Any,
    numbers: Any,
    buffer: Any,
    written: Any,
    verdict: Any,
    status: Any,
) -> tuple[int, int]:
    """Write the frames of the slots ``due[:n_due]`` (``verdict[j]`` each: see above) into
    ``buffer`` as their plans say (``plan``, ``jobs``, ``numbers``), each frame a row of
    ``written``, and mark each written session's rows sent (``PUBLISHED``, ``DIRTY``); returns
    the frames written and the slots not written. ``address``/``size``: the lockstep's table, ``cols`` its columns
    (kernel parameters, log, metrics, counters, pacer, loop state); ``status``: scratch for one
    status block. A plan is used only while the session's PLAN, GENERATION and RUNNING are those
    it was made at; a session is written whole or not at all; every size and bound is checked
    here, not trusted."""
    c_p, c_log, c_metrics, c_counters, c_pace, c_tick = cols[0], cols[1], cols[2], cols[3], cols[4], cols[5]
    used = 0
    n_written = 0
    for j in range(n_due):
        verdict[j] = REFUSED
        i = due[j]
        if i < 0 or i >= address.shape[0] or i >= plan.shape[0]:
            continue
        a = address[i]
        z = size[i]
        ok = z[c_tick] == T.SIZE and z[c_pace] == P.STATE_SIZE and z[c_metrics] == STATE_SIZE and z[c_p] > Lo.P_DT
        if not (ok and z[c_counters] > BASE and a[c_log] != 0):
            continue
        tick = carray(f64(a[c_tick]), (T.SIZE,))
        made = plan[i]
        if (
            made[_P_PLAN] != tick[T.PLAN]
            or made[_P_GENERATION] != tick[T.GENERATION]
            or made[_P_RUNNING] != tick[T.RUNNING]
        ):
            verdict[j] = STALE
            continue
        n_views = int(made[_P_VIEWS])
        if n_views < 0 or n_views > jobs.shape[1]:
            continue
        counters = carray(i64(a[c_counters]), (z[c_counters],))
        k, base = counters[K], counters[BASE]
        first = int(tick[T.PUBLISHED])
        if tick[T.EVENTS] != tick[T.EVENTS_PUBLISHED] or not (base <= first <= k and k - base <= z[c_log]):
            continue
        steps = k - first
        total = 0
        for v in range(n_views):
            value_bytes, stride, n_cols, _ = head_layout(carray(u8(jobs[i, v, _HEAD]), (jobs[i, v, _HEAD_N],)))
            total += jobs[i, v, _HEAD_N] + kept_of(first, steps, stride) * n_cols * value_bytes + jobs[i, v, _META_N]
        if used + total > buffer.shape[0] or n_written + n_views > written.shape[0]:
            continue
        if n_views:
            dt = carray(f64(a[c_p]), (z[c_p],))[Lo.P_DT]
            nums = numbers[i]
            session_block(
                status,
                carray(f64(a[c_pace]), (P.STATE_SIZE,)),
                tick,
                carray(f64(a[c_metrics]), (STATE_SIZE,)),
                k,
                dt,
                tick[T.RUNNING] != 0.0,
                nums[0],
                nums[1] != 0.0,
                nums[2],
                int(nums[3]),
                int(nums[4]),
            )
            log = carray(f64(a[c_log]), (z[c_log], Lo.N_L))
            rows = log[first - base : k - base]
            for v in range(n_views):
                head = carray(u8(jobs[i, v, _HEAD]), (jobs[i, v, _HEAD_N],))
                meta = carray(u8(jobs[i, v, _META]), (jobs[i, v, _META_N],))
                value_bytes, stride, n_cols, _ = head_layout(head)
                n = kept_of(first, steps, stride)
                length = jobs[i, v, _HEAD_N] + n * n_cols * value_bytes + jobs[i, v, _META_N]
                _fill(buffer[used : used + length], head, rows, first, n, meta, status)
                row = written[n_written]
                row[0], row[1], row[2], row[3] = i * jobs.shape[1] + v, used, used + length, steps
                n_written += 1
                used += length
        verdict[j] = WRITTEN
    for j in range(n_due):  # (last: a call that raised has marked nothing, every session flushes itself)
        if verdict[j] == WRITTEN:
            a = address[due[j]]
            z = size[due[j]]
            tick = carray(f64(a[c_tick]), (T.SIZE,))
            tick[T.PUBLISHED] = carray(i64(a[c_counters]), (z[c_counters],))[K]
            tick[T.DIRTY] = 0.0
    n_left = 0
    for j in range(n_due):
        n_left += verdict[j] != WRITTEN
    return n_written, n_left


def warm() -> None:
    """Compile the call, or load it from numba's cache, before the first tick needs it."""
    table = np.zeros((0, 1), dtype=np.int64)  # (the lockstep's table: only its type matters here)
    _write_due(
        table,
        table,
        np.zeros(6, dtype=np.int64),
        np.zeros(0, dtype=np.int64),
        0,
        np.zeros((0, _N_PLAN)),
        np.zeros((0, MAX_VIEWS, _N_JOB), dtype=np.int64),
        np.zeros((0, _N_NUMBERS)),
        np.zeros(0, np.uint8),
        np.zeros((0, _N_WRITTEN), dtype=np.int64),
        np.zeros(0, dtype=np.int64),
        np.zeros(N_STATUS),
    )


def _nothing() -> None:
    """(a buffer's holder before it held frames)"""


@lru_cache(maxsize=256)  # bounded: the states times the reasons seen lately (as strings_trailer)
def _trailer(state: str, reason: str | None) -> tuple[int, int, np.ndarray]:
    """(address, bytes, array) of :func:`strings_trailer`'s bytes, kept alive here."""
    array = np.frombuffer(strings_trailer(state, reason), dtype=np.uint8)
    return array.ctypes.data, array.shape[0], array


class FrameWriter:
    """The buffers and plans of the third call and the Python around it (module docstring)."""

    def __init__(self, cols: tuple[int, ...]) -> None:
        self._cols = np.asarray(cols, dtype=np.int64)  # the lockstep table's columns (see _write_due)
        # the buffers the frames are written into, and per buffer the view its last frames hold
        self._buffers = [np.empty(BUFFER_BYTES, dtype=np.uint8)]
        self._holders: list[Callable[[], memoryview | None]] = [_nothing]
        self._current = 0
        self._copied: np.ndarray | None = None  # (written into when every buffer is held, then copied out)
        self._status = np.empty(N_STATUS)
        self.resize(0)

    def resize(self, n_slots: int) -> None:
        """Plans for ``n_slots`` slots, none made yet (the lockstep's table was rebuilt)."""
        self._plan = np.full((n_slots, _N_PLAN), math.nan)  # (NaN: never equal, made at first use)
        self._jobs = np.zeros((n_slots, MAX_VIEWS, _N_JOB), dtype=np.int64)
        self._numbers = np.zeros((n_slots, _N_NUMBERS))
        # per (slot, view) pair (slot * MAX_VIEWS + view), the offer of each client reading it;
        # per slot, what the addresses point into
        self._fanout: list[list[Callable[[Frame], None]]] = [[] for _ in range(n_slots * MAX_VIEWS)]
        self._kept: list[Any] = [None] * n_slots
        self._verdict = np.zeros(n_slots, dtype=np.int64)
        self._written = np.zeros((n_slots * MAX_VIEWS, _N_WRITTEN), dtype=np.int64)

    def forget(self, slots: np.ndarray) -> None:
        """The plans of ``slots`` are made again before their next frame (Python touched their sessions)."""
        self._plan[slots, _P_PLAN] = math.nan

    def write(self, sessions: list[Session], due: np.ndarray, address: np.ndarray, size: np.ndarray) -> list[int]:
        """Queue the due batches of the slots ``due`` (no thread holding their sessions' locks,
        their slots filled this tick) to their clients; returns the slots left to ``Session._flush``."""
        n_due = len(due)
        k = self._free_buffer()
        buffer = self._buffers[k] if k >= 0 else self._copy_buffer()
        n, n_left = _write_due(
            address,
            size,
            self._cols,
            due,
            n_due,
            self._plan,
            self._jobs,
            self._numbers,
            buffer,
            self._written,
            self._verdict,
            self._status,
        )
        if n:
            written = self._written[:n]
            data: memoryview | bytes
            if k >= 0:  # the frames hold the buffer (read only) until the last is taken or dropped
                data = buffer.data.toreadonly()
                self._holders[k] = weakref.ref(data)
            else:
                data = buffer[: written[n - 1, 2]].tobytes()
            fanout = self._fanout
            for pair, start, end, steps in written.tolist():
                frame = Frame(steps, data, start, end)
                for offer in fanout[pair]:
                    offer(frame)
        if not n_left:
            return []
        verdict = self._verdict[:n_due]
        left: list[int] = []
        for j in np.flatnonzero(verdict).tolist():
            i = int(due[j])
            if verdict[j] == STALE:
                self._make_plan(i, sessions[i])
            left.append(i)
        return left

    def _free_buffer(self) -> int:
        """A buffer no queued frame holds (the last one's if free), made if fewer than
        :data:`SHARED_BUFFERS` are; -1: all held."""
        if self._holders[self._current]() is None:
            return self._current
        for k, holder in enumerate(self._holders):
            if holder() is None:
                self._current = k
                return k
        if len(self._buffers) >= SHARED_BUFFERS:
            return -1
        self._buffers.append(np.empty(BUFFER_BYTES, dtype=np.uint8))
        self._holders.append(_nothing)
        self._current = len(self._buffers) - 1
        return self._current

    def _copy_buffer(self) -> np.ndarray:
        if self._copied is None:
            self._copied = np.empty(BUFFER_BYTES, dtype=np.uint8)
        return self._copied

    def _make_plan(self, i: int, session: Session) -> None:
        """Slot ``i``'s plan from ``session`` now (under its lock: ``server/realtime/session_lock.py``): its
        clients grouped by view codec, their header and trailer bytes, the status numbers Python keeps."""
        tick = session.tick_state
        made = self._plan[i]
        made[_P_PLAN], made[_P_GENERATION], made[_P_RUNNING] = tick[T.PLAN], tick[T.GENERATION], tick[T.RUNNING]
        made[_P_VIEWS] = -1.0
        first = i * MAX_VIEWS
        self._fanout[first : first + MAX_VIEWS] = [[] for _ in range(MAX_VIEWS)]
        self._kept[i] = None
        sim = session.sim
        dt = sim.dt
        subs = list(session.subscribers)
        by_codec: dict[ViewCodec, list[Subscriber]] = {}
        for sub in subs:
            codec = codec_for(sub.view, dt)
            if not codec.binary:
                return  # (a JSON client: every batch by _flush)
            by_codec.setdefault(codec, []).append(sub)
        if len(by_codec) > MAX_VIEWS:
            return
        meta, meta_n, trailer = _trailer(session.state, session.reason)
        for v, codec in enumerate(by_codec):
            self._jobs[i, v] = (codec.head_address, codec.header_bytes, meta, meta_n)
        fallen = session.fallen
        diverged_t, fallen_t = sim.diverged_t, fallen.fallen_t
        self._numbers[i] = (
            math.nan if diverged_t is None else diverged_t,
            1.0 if fallen.fallen else 0.0,
            math.nan if fallen_t is None else fallen_t,
            len(subs),
            session.metrics.dwell_n,
        )
        for v, group in enumerate(by_codec.values()):
            self._fanout[first + v] = [sub.offer_frame for sub in group]
        self._kept[i] = (tuple(by_codec), trailer)  # (the header and trailer bytes the jobs point at)
        made[_P_VIEWS] = len(by_codec)

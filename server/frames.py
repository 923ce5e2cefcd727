"""The lockstep's third call: every due binary batch of a tick written in one compiled call.

After the lockstep's two calls (``server/lockstep.py``), the sessions whose batch is due and
whose clients all read binary views get their frames here: one nopython call writes, for
every (session, view codec) pair, the status block (:func:`server.stream_status.session_block`'s
numbers) and the frame (:func:`server.frame_codec.write_log_frame`'s bytes, through the same
``_fill``) into one preallocated buffer of :data:`BUFFER_BYTES`, and marks the rows sent in
the session's loop state (as ``Session._flush`` does). Python then cuts one ``bytes`` per
frame and queues one :class:`~server.stream.Frame` per view to its clients. A session the call
refuses (events in its batch, an unfit slot, a log out of bounds, no room left in the buffer)
is left untouched and takes ``Session._flush``, the one path for everything else (JSON
clients, a step request's chunks, history). The frames are those ``_flush`` sends, byte for
byte (tested: ``tests/server/test_frames.py``).
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import TYPE_CHECKING, Any

import numpy as np
from numba import carray, njit

from sim_core import layout as Lo
from sim_core.simulation import BASE, K

from . import pacing as P
from . import tickstate as T
from .frame_codec import _fill, codec_for, head_layout, kept_of
from .live_metrics import STATE_SIZE
from .pointers import f64, i64, u8
from .stream import Frame
from .stream_status import N_STATUS, session_block, strings_trailer

if TYPE_CHECKING:
    from .frame_codec import ViewCodec
    from .session import Session
    from .stream import Subscriber

BUFFER_BYTES = 1 << 20  # one tick's frames at most (30 sessions' page views: ~50 kB); the rest: _flush
# a job (one session and view codec; a session's jobs adjacent): the slot, the session's row in
# ``numbers``, the header's address and bytes (the codec's ``head``), the trailer's address and bytes
_SLOT, _ROW, _HEAD, _HEAD_N, _META, _META_N = range(6)
_N_JOB = 6
# a session's numbers the arrays do not hold: diverged_t (s, NaN: null), fallen (1.0/0.0),
# fallen_t (s, NaN: null), clients, dwell_n (samples)
_N_NUMBERS = 5
# placed[j]: the frame's offset in the buffer, its bytes (-1: not written) and the batch's steps


# (keeps the GIL, as a live frame's writer does: a few microseconds, and releasing it could let
# another thread hold it for up to the switch interval)
@njit(cache=True, error_model="numpy")
def _write_all(
    address: Any,
    size: Any,
    cols: Any,
    jobs: Any,
    n_jobs: int,
    numbers: Any,
    buffer: Any,
    placed: Any,
    status: Any,
) -> int:
    """Write the frames of ``jobs[:n_jobs]`` into ``buffer`` (``placed``: where, see above) and
    mark each written session's rows sent (``PUBLISHED``, ``DIRTY``); returns the bytes used.
    ``address``/``size``: the lockstep's table, ``cols`` its columns (kernel parameters, log,
    metrics, counters, pacer, loop state); ``status``: scratch for one status block. A session
    is written whole or not at all; every size and bound is checked here, not trusted."""
    c_p, c_log, c_metrics, c_counters, c_pace, c_tick = cols[0], cols[1], cols[2], cols[3], cols[4], cols[5]
    used = 0
    j = 0
    while j < n_jobs:
        row = jobs[j, _ROW]
        e = j
        while e < n_jobs and jobs[e, _ROW] == row:
            placed[e, 1] = -1
            e += 1
        i = jobs[j, _SLOT]
        a = address[i]
        z = size[i]
        first, k, base = 0, 0, 0
        ok = z[c_tick] == T.SIZE and z[c_pace] == P.STATE_SIZE and z[c_metrics] == STATE_SIZE and z[c_p] > Lo.P_DT
        ok = ok and z[c_counters] > BASE and a[c_log] != 0
        if ok:
            tick = carray(f64(a[c_tick]), (T.SIZE,))
            counters = carray(i64(a[c_counters]), (z[c_counters],))
            k, base = counters[K], counters[BASE]
            first = int(tick[T.PUBLISHED])
            ok = tick[T.EVENTS] == tick[T.EVENTS_PUBLISHED] and base <= first <= k and k - base <= z[c_log]
        if ok:
            steps = k - first
            total = 0
            for q in range(j, e):
                value_bytes, stride, n_cols, _ = head_layout(carray(u8(jobs[q, _HEAD]), (jobs[q, _HEAD_N],)))
                total += jobs[q, _HEAD_N] + kept_of(first, steps, stride) * n_cols * value_bytes + jobs[q, _META_N]
            ok = used + total <= buffer.shape[0]
        if ok:
            tick = carray(f64(a[c_tick]), (T.SIZE,))
            dt = carray(f64(a[c_p]), (z[c_p],))[Lo.P_DT]
            nums = numbers[row]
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
            for q in range(j, e):
                head = carray(u8(jobs[q, _HEAD]), (jobs[q, _HEAD_N],))
                meta = carray(u8(jobs[q, _META]), (jobs[q, _META_N],))
                value_bytes, stride, n_cols, _ = head_layout(head)
                n = kept_of(first, steps, stride)
                length = jobs[q, _HEAD_N] + n * n_cols * value_bytes + jobs[q, _META_N]
                _fill(buffer[used : used + length], head, rows, first, n, meta, status)
                placed[q, 0] = used
                placed[q, 1] = length
                placed[q, 2] = steps
                used += length
        j = e
    for j in range(n_jobs):  # (last: a call that raised has marked nothing, every session flushes itself)
        if placed[j, 1] >= 0 and (j == 0 or jobs[j - 1, _ROW] != jobs[j, _ROW]):
            a = address[jobs[j, _SLOT]]
            tick = carray(f64(a[c_tick]), (T.SIZE,))
            tick[T.PUBLISHED] = tick[T.PUBLISHED] + placed[j, 2]
            tick[T.DIRTY] = 0.0
    return used


def warm() -> None:
    """Compile the call, or load it from numba's cache, before the first tick needs it."""
    table = np.zeros((0, 1), dtype=np.int64)  # (the lockstep's table: only its type matters here)
    jobs, placed = np.zeros((0, _N_JOB), dtype=np.int64), np.zeros((0, 3), dtype=np.int64)
    cols = np.zeros(6, dtype=np.int64)
    _write_all(
        table, table, cols, jobs, 0, np.zeros((0, _N_NUMBERS)), np.zeros(0, np.uint8), placed, np.zeros(N_STATUS)
    )


@lru_cache(maxsize=256)  # bounded: the states times the reasons seen lately (as strings_trailer)
def _trailer(state: str, reason: str | None) -> tuple[int, int, np.ndarray]:
    """(address, bytes, array) of :func:`strings_trailer`'s bytes, kept alive here."""
    array = np.frombuffer(strings_trailer(state, reason), dtype=np.uint8)
    return array.ctypes.data, array.shape[0], array


class FrameWriter:
    """The buffers of the third call and the Python around it (module docstring)."""

    def __init__(self, cols: tuple[int, ...]) -> None:
        self._cols = np.asarray(cols, dtype=np.int64)  # the lockstep table's columns (see _write_all)
        self._buffer = np.empty(BUFFER_BYTES, dtype=np.uint8)
        self._view = self._buffer.data
        self._status = np.empty(N_STATUS)
        self._grow(64)

    def _grow(self, n_jobs: int) -> None:
        self._jobs = np.zeros((n_jobs, _N_JOB), dtype=np.int64)
        self._numbers = np.zeros((n_jobs, _N_NUMBERS))
        self._placed = np.zeros((n_jobs, 3), dtype=np.int64)

    def write(self, sessions: list[Session], due: list[int], address: np.ndarray, size: np.ndarray) -> list[int]:
        """Queue the due batches of the slots ``due`` (their sessions' locks held, their slots
        filled this tick) to their clients; returns the slots left to ``Session._flush``."""
        jobs: list[tuple[int, int, int, int, int, int]] = []
        numbers: list[tuple[float, float, float, int, int]] = []
        groups: list[tuple[int, list[list[Subscriber]], np.ndarray]] = []  # (and the trailer, held till the call)
        left: list[int] = []
        for i in due:
            session = sessions[i]
            subs = session.subscribers
            if not subs:  # (no batch: its flush only marks the rows sent)
                left.append(i)
                continue
            sim = session.sim
            dt = sim.dt
            by_codec: dict[ViewCodec, list[Subscriber]] = {}
            for sub in subs:
                codec = codec_for(sub.view, dt)
                if not codec.binary:
                    break
                same = by_codec.get(codec)
                if same is None:
                    by_codec[codec] = [sub]
                else:
                    same.append(sub)
            else:
                fallen = session.fallen
                row = len(numbers)
                meta, meta_n, trailer = _trailer(session.state, session.reason)
                for codec in by_codec:
                    jobs.append((i, row, codec.head_address, codec.header_bytes, meta, meta_n))
                diverged_t, fallen_t = sim.diverged_t, fallen.fallen_t
                numbers.append(
                    (
                        math.nan if diverged_t is None else diverged_t,
                        1.0 if fallen.fallen else 0.0,
                        math.nan if fallen_t is None else fallen_t,
                        len(subs),
                        session.metrics.dwell_n,
                    )
                )
                groups.append((i, list(by_codec.values()), trailer))
                continue
            left.append(i)
        n_jobs = len(jobs)
        if not n_jobs:
            return left
        if n_jobs > self._jobs.shape[0]:  # (bounded by the clients: one job per view in use)
            self._grow(2 * n_jobs)
        self._jobs[:n_jobs] = jobs
        self._numbers[: len(numbers)] = numbers
        _write_all(
            address, size, self._cols, self._jobs, n_jobs, self._numbers, self._buffer, self._placed, self._status
        )
        placed = self._placed[:n_jobs].tolist()
        view = self._view
        q = 0
        for i, views, _ in groups:
            if placed[q][1] < 0:  # refused: untouched, the session's own flush
                left.append(i)
                q += len(views)
                continue
            for subs_of_view in views:
                offset, length, steps = placed[q]
                frame = Frame(steps, bytes(view[offset : offset + length]))
                for sub in subs_of_view:
                    sub.offer(frame)
                q += 1
        return left

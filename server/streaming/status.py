"""A session's status at one moment as the binary frames' status block, without a dict.

:func:`session_block` writes the block (``STATUS_FIELDS`` of ``server/streaming/view.py``:
float64, NaN for null) in one compiled call straight from the arrays where the numbers live:
the running metrics' state vector (its metrics summed up there:
``server/sessions/live_metrics.py``) plus the numbers the caller passes (step, speed, the
real-time factor, re-syncs, lag, jitter, times, flags, clients). It is the one status writer: every Status a client or a
request sees is made from such a block. A batch carries it as a
:class:`StatusSnapshot`; the frame writer copies the block into each binary frame
(``server/streaming/codec.py``), and the Status dict (JSON frames, hello, reset,
``Session.status()``) is made from the same block only when asked, by
:func:`server.streaming.view.status_from_block`, so both say the same. The binary trailer
(events, state, reason) is the same bytes for every batch without events of the same state
and reason, made once (:func:`strings_trailer`).
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache
from typing import Any

import numpy as np
from numba import njit

from server.sessions.live_metrics import LAST_SATURATED, METRIC_KEYS, STATE_SIZE, summary_block
from server.streaming.messages import batch_trailer
from server.streaming.view import STATUS_FIELDS, STATUS_NUMBERS, status_from_block

N_STATUS = len(STATUS_FIELDS)
N_NUMBERS = len(STATUS_NUMBERS)
assert N_STATUS == N_NUMBERS + len(METRIC_KEYS)
# where session_block writes each number: looked up by name, so the order has one source (stream_view.py)
_NAMES = "t step speed rtf lag jitter resyncs saturated diverged_t fallen fallen_t clients"  # (the names below)
_WRITTEN = tuple(STATUS_NUMBERS.index(name) for name in _NAMES.split())
_T, _STEP, _SPEED, _RTF, _LAG, _JITTER, _RESYNCS, _SATURATED, _DIVERGED_T, _FALLEN, _FALLEN_T, _CLIENTS = _WRITTEN
assert sorted(_WRITTEN) == list(range(N_NUMBERS)), "session_block writes every number of STATUS_NUMBERS once"


@njit(cache=True, nogil=True, inline="always")
def _metrics_and_nulls(out: Any, metrics: Any, dt: float, dwell_n: int) -> None:
    """The block's metrics from state vector ``metrics``, then every non-finite value as the one NaN."""
    if out.shape[0] != N_STATUS or metrics.shape[0] != STATE_SIZE:
        raise ValueError("a status block or a metrics state of the wrong size")
    summary_block(metrics, dt, dwell_n, out[N_NUMBERS:])
    for i in range(N_STATUS):  # null: one NaN (a diverged run's infinities and NaN of either sign)
        if not np.isfinite(out[i]):
            out[i] = np.nan


@njit(
    "void(float64[::1], float64[::1], int64, float64, float64, float64, int64, float64, float64, boolean, float64, "
    "boolean, float64, int64, int64)",
    cache=True,
    nogil=True,
)  # eager (compiled or loaded from the cache at import): no tick compiles
def session_block(
    out: Any,
    metrics: Any,
    k: int,
    dt: float,
    speed: float,
    rtf: float,
    resyncs: int,
    lag: float,
    jitter: float,
    running: bool,
    diverged_t: float,
    fallen: bool,
    fallen_t: float,
    clients: int,
    dwell_n: int,
) -> None:
    """A session's status block into ``out``: ``metrics`` its running metrics' state; ``k``
    the step reached, ``dt`` s, ``speed``, ``rtf`` (its pacer's), ``resyncs``, ``lag`` and
    ``jitter`` (wall s), ``running``, ``diverged_t`` and ``fallen_t`` (s, NaN: null),
    ``fallen``, ``clients``, ``dwell_n`` samples."""
    out[_T] = k * dt  # s (as Simulation.t)
    out[_STEP] = k
    out[_SPEED] = speed
    out[_RTF] = rtf if running else 0.0
    out[_LAG] = lag
    out[_JITTER] = jitter
    out[_RESYNCS] = resyncs
    out[_SATURATED] = 1.0 if metrics[LAST_SATURATED] != 0.0 else 0.0  # the newest row's saturation
    out[_DIVERGED_T] = diverged_t
    out[_FALLEN] = 1.0 if fallen else 0.0
    out[_FALLEN_T] = fallen_t
    out[_CLIENTS] = clients
    _metrics_and_nulls(out, metrics, dt, dwell_n)


@njit("void(float64[::1], float64[::1], float64[::1], float64, int64)", cache=True, nogil=True)
def numbers_block(out: Any, numbers: Any, metrics: Any, dt: float, dwell_n: int) -> None:
    """A status block from given ``numbers`` (``STATUS_NUMBERS``' order) and a metrics state."""
    if numbers.shape[0] != N_NUMBERS:
        raise ValueError("not the status's numbers")
    out[:N_NUMBERS] = numbers
    _metrics_and_nulls(out, metrics, dt, dwell_n)


class StatusSnapshot:
    """The status at one moment: its ``block`` (``STATUS_FIELDS``' values, NaN for null; not
    written again), ``state`` and ``reason``; :meth:`to_dict` is the Status object."""

    __slots__ = ("_dict", "block", "reason", "state")

    def __init__(self, block: np.ndarray, state: str, reason: str | None) -> None:
        self.block = block
        self.state = state
        self.reason = reason
        self._dict: dict[str, Any] | None = None

    @classmethod
    def of(
        cls, numbers: Sequence[float], metrics: np.ndarray, *, dt: float, dwell_n: int, state: str, reason: str | None
    ) -> StatusSnapshot:
        """A snapshot of given ``numbers`` (``STATUS_NUMBERS``' order) and metrics state vector
        ``metrics`` (dt s, ``dwell_n`` samples): for tools and tests without a session."""
        block = np.empty(N_STATUS)
        numbers_block(block, np.asarray(numbers, dtype=np.float64), metrics, dt, dwell_n)
        return cls(block, state, reason)

    def to_dict(self) -> dict[str, Any]:
        """The Status object (``docs/api.md``); made once, shared (callers must not change it)."""
        if self._dict is None:
            self._dict = status_from_block(self.block.tolist(), self.state, self.reason)
        return self._dict


@lru_cache(maxsize=256)  # bounded: the states times the reasons seen lately
def strings_trailer(state: str, reason: str | None) -> bytes:
    """The trailer of a batch without events (the same bytes while state and reason stay)."""
    return batch_trailer([], state, reason)

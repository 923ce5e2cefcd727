"""A session's status at one moment, taken without building the Status object.

A batch carries a :class:`StatusSnapshot`: the status's own numbers (``STATUS_NUMBERS`` of
``server/stream_view.py``, floats, NaN for null), a copy of the running metrics' state
vector (25 floats) and the status's strings. The binary frame writer turns it into the
frame's status block in its one compiled pass (``server/frame_codec.py``); the Status dict
(JSON frames, hello, reset, ``Session.status()``) is made from the same numbers only when
asked, by :func:`server.stream_view.status_from_block`, so both say the same. The binary
trailer (events, state, reason) is the same bytes for every batch without events of the
same state and reason, made once (:func:`strings_trailer`).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np
import orjson

from .live_metrics import METRIC_KEYS, summary_block
from .stream_view import STATUS_FIELDS, STATUS_NUMBERS, status_from_block


class StatusSnapshot:
    """The status at one moment (see the module docstring): ``numbers`` in ``STATUS_NUMBERS``'
    order (floats; NaN: null), ``metrics`` the running metrics' state vector (not written
    again: a copy), ``dt`` (s) and ``dwell_n`` (samples) for its summary, ``state``, ``reason``."""

    __slots__ = ("_dict", "dt", "dwell_n", "metrics", "numbers", "reason", "state")

    def __init__(
        self,
        numbers: tuple[float, ...],
        metrics: np.ndarray,
        dt: float,
        dwell_n: int,
        state: str,
        reason: str | None,
    ) -> None:
        self.numbers = numbers
        self.metrics = metrics
        self.dt = dt
        self.dwell_n = dwell_n
        self.state = state
        self.reason = reason
        self._dict: dict[str, Any] | None = None

    def block(self) -> list[float]:
        """The status block's values (``STATUS_FIELDS``' order, NaN for null), as the frame holds them."""
        metrics = np.empty(len(METRIC_KEYS))
        summary_block(self.metrics, self.dt, self.dwell_n, metrics)
        return [*self.numbers, *metrics.tolist()]

    def to_dict(self) -> dict[str, Any]:
        """The Status object (``docs/api.md``); made once, shared (callers must not change it)."""
        if self._dict is None:
            self._dict = status_from_block(self.block(), self.state, self.reason)
        return self._dict


@lru_cache(maxsize=256)  # bounded: the states times the reasons seen lately
def strings_trailer(state: str, reason: str | None) -> bytes:
    """The trailer of a batch without events (the same bytes while state and reason stay)."""
    return b'{"events":[],"state":' + orjson.dumps(state) + b',"reason":' + orjson.dumps(reason) + b"}"


assert len(STATUS_FIELDS) == len(STATUS_NUMBERS) + len(METRIC_KEYS)

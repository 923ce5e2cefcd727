"""The pacer's real-time factor over its bounded history (server/realtime/pacing.py)."""

from __future__ import annotations

import random
from collections import deque

import pytest

from server.realtime import pacing
from server.realtime.pacing import Pacer


def _deque_rtf(records: list[tuple[float, int]], window: float, dt: float) -> float:
    """The real-time factor as the pacer kept it before the ring: an unbounded deque."""
    history: deque[tuple[float, int]] = deque()
    for now, step in records:
        history.append((now, step))
        while len(history) > 2 and now - history[1][0] >= window:
            history.popleft()
    (w0, k0), (w1, k1) = history[0], history[-1]
    return (k1 - k0) * dt / (w1 - w0) if w1 > w0 else 0.0


def test_the_ring_gives_the_windowed_rtf_of_uneven_ticks() -> None:
    rng = random.Random(7)
    p = Pacer(dt=1e-3, rtf_window=1.0)
    p.anchor(0.0, 0)
    now, step, records = 0.0, 0, []
    for _ in range(600):  # 60 Hz ticks with jitter, the run at about 0.9x with stalls
        now += rng.uniform(0.5, 1.5) / 60
        step += rng.randint(10, 20)
        records.append((now, step))
        p.record(now, step)
        assert p.rtf() == pytest.approx(_deque_rtf(records, 1.0, 1e-3), rel=1e-12)


def test_the_ring_is_bounded_and_keeps_the_newest_records() -> None:
    p = Pacer(dt=1e-3, rtf_window=1.0)
    p.anchor(0.0, 0)
    hz = 4 * pacing.RING_SIZE  # four times the records the ring holds in a window
    for j in range(1, 2 * hz):
        p.record(j / hz, 3 * j)  # 3 steps a record: 3 x 1 ms per 1/hz s
    assert len(p.history) == pacing.RING_SIZE
    oldest = p.history[0][0]
    assert oldest == pytest.approx((2 * hz - pacing.RING_SIZE) / hz)  # the window shortened to the ring
    assert p.rtf() == pytest.approx(3 * 1e-3 * hz)

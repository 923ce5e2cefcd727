"""Pieces of the non-blocking loop on their own: wall-time re-syncs, the job cap, the chunk driver."""

from __future__ import annotations

import time

import pytest

from server.jobs.pool import BusyError, JobPool, StoppingError
from server.realtime.schedule import tick_all
from server.sessions.chunked import step_in_chunks
from server.sessions.errors import SessionError
from server.sessions.manager import SessionManager

from .helpers import lab_settings


class FakeClock:
    """A monotonic clock the test moves by hand (s)."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


@pytest.mark.parametrize(("speed", "stall", "resyncs"), [(10.0, 0.05, 0), (10.0, 0.2, 1), (1.0, 0.2, 1), (0.1, 0.2, 1)])
def test_the_resync_threshold_is_in_wall_seconds_at_any_speed(speed: float, stall: float, resyncs: int) -> None:
    clock = FakeClock()
    manager = SessionManager(lab_settings(tick_hz=50.0, resync_threshold=0.1), clock=clock)
    s = manager.create("a", start=True, speed=speed)
    for _ in range(10):
        tick_all(manager)
        clock.now += 0.02
    clock.now += stall  # the process was held up
    tick_all(manager)
    # 50 ms of wall clock at 10x is 0.5 s of simulation: no re-sync (it was one before)
    assert s.pacer.resyncs == resyncs
    if resyncs:
        assert s.pacer.skipped == pytest.approx(stall * speed, abs=0.03 * speed)


def test_the_job_pool_caps_jobs_globally_and_per_session() -> None:
    pool = JobPool(max_jobs=2, workers=1, default_retry=3.0)
    a = pool.acquire("compare", "s1")
    with pytest.raises(SessionError) as again:
        pool.acquire("compare", "s1")
    assert again.value.status_code == 409
    b = pool.acquire("tune", "s1")  # another kind for the same session is fine
    with pytest.raises(BusyError) as busy:
        pool.acquire("compare", None)
    assert busy.value.status_code == 429 and busy.value.headers == {"Retry-After": "3"}
    assert pool.refused == 1
    pool.release(a)
    pool.release(a)  # idempotent
    c = pool.acquire("compare", "s2")
    assert sorted(pool.active()) == [("compare", "s2"), ("tune", "s1")]
    stopped: list[str] = []
    b.on_stop = lambda: stopped.append("tune")
    pool.shutdown()
    assert stopped == ["tune"]
    with pytest.raises(StoppingError):
        pool.acquire("compare", None)
    pool.release(b)
    pool.release(c)
    assert pool.active() == []


class FakeSession:
    """Records the chunk sizes asked for; each step costs ``per_step`` s of wall clock."""

    def __init__(self, per_step: float, stop_after: int | None = None, diverge_at: int | None = None) -> None:
        self.per_step = per_step
        self.sizes: list[int] = []
        self.k = 0
        self.stop_after = stop_after
        self.diverge_at = diverge_at

    def step_chunk(self, n: int, token: int) -> int | None:
        if self.stop_after is not None and len(self.sizes) >= self.stop_after:
            return None
        self.sizes.append(n)
        if self.diverge_at is not None and self.k + n > self.diverge_at:
            n = self.diverge_at - self.k
        time.sleep(n * self.per_step)
        self.k += n
        return n


def test_chunks_follow_the_cost_per_step_and_stop_when_told() -> None:
    s = FakeSession(per_step=1e-5)  # 10 us a step: 0.02 s chunks are about 2000 steps
    assert step_in_chunks(s, 20_000, token=1, chunk_time=0.02) == 20_000
    assert s.sizes[0] == 256 and sum(s.sizes) == 20_000
    assert all(size <= 3000 for size in s.sizes[1:])  # never the whole request at once
    stopped = FakeSession(per_step=1e-5, stop_after=3)
    assert step_in_chunks(stopped, 1_000_000, token=1, chunk_time=0.02) == sum(stopped.sizes)
    assert len(stopped.sizes) == 3
    diverging = FakeSession(per_step=1e-6, diverge_at=1000)
    assert step_in_chunks(diverging, 1_000_000, token=1, chunk_time=0.02) == 1000

"""``iwip-lab bench --encode``: what one stream flush costs in a tight loop, per batch.

The page's view (binary float64 frames of its plotted columns, ``max_rate`` 1000 Hz: every row
at 1 ms) of batches of 33 log rows (a 30 Hz flush at 1 kHz control) with a live session's
status: the status (``Session.status_snapshot``: the status block from the session's state
vectors in one compiled call, no dict),
``Batch.build`` + ``batch.encode(view)`` (made once per view, shared by its clients), and
``Subscriber.render`` (one client's frame: the shared one with its seq and missed). Then the
encoding's parts: the trailer (events, state, reason), the frame itself with its status block
(``server/streaming/codec.py``), and for comparison the Status dict a JSON client needs. Medians of 5 runs of ``--encode-batches`` batches, in us of
this thread's CPU time (so time the machine gives other processes is not counted).
"""

from __future__ import annotations

import asyncio
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from bench.page import page_view
from server.realtime.schedule import tick_all

ROWS = 33  # control steps per batch: 1 kHz control, 30 Hz stream


def _live_session() -> Any:
    """A running session (a few ticks of a real session of the default preset)."""
    from server.sessions.manager import SessionManager
    from server.settings import Settings

    manager = SessionManager(Settings(default_session=False))
    session = manager.create(preset="sim-s1-case1", start=True)
    for _ in range(20):
        tick_all(manager)
        time.sleep(1 / 60)
    session.running = False  # no more ticks: its status stays put (the manager is dropped)
    return session


def _median_us(run: Callable[[], None], n: int) -> tuple[float, list[float]]:
    runs = []
    for _ in range(5):
        t0 = time.thread_time_ns()
        run()
        runs.append((time.thread_time_ns() - t0) / n / 1e3)
    return statistics.median(runs), runs


def main(n: int) -> int:
    """Print the medians (module docstring)."""
    from server.streaming.codec import codec_for, write_log_frame
    from server.streaming.queue import Batch, Subscriber
    from sim_core.engine import layout as Lo

    view = page_view()
    session = _live_session()
    status = session.status_snapshot()
    log = np.random.default_rng(1).standard_normal((4000, Lo.N_L))
    starts = [(ROWS * i) % (log.shape[0] - ROWS) for i in range(n)]
    windows = [log[a : a + ROWS] for a in starts]
    loop = asyncio.new_event_loop()
    sub = Subscriber(8, loop, view=view)
    last = Batch.build(0, windows[0], [], status, dt=1e-3)

    def snapshot() -> None:
        for _ in range(n):
            session.status_snapshot()

    def encode() -> None:
        for i, rows in enumerate(windows):
            Batch.build(ROWS * i, rows, [], session.status_snapshot(), dt=1e-3).encode(view)

    def render() -> None:
        for _ in range(n):
            sub.render(last)

    def build() -> None:
        for i, rows in enumerate(windows):
            Batch.build(ROWS * i, rows, [], status, dt=1e-3)

    meta = b""

    def trailer() -> None:
        nonlocal meta
        for i in range(n):
            meta = Batch.build(ROWS * i, windows[0], [], status, dt=1e-3).binary_trailer()

    codec = codec_for(view, 1e-3)

    def frame() -> None:
        for i, rows in enumerate(windows):
            write_log_frame(codec, ROWS * i, rows, meta, status.block)

    def status_dict() -> None:
        for _ in range(n):
            session.status_snapshot().to_dict()

    encode_us, encode_runs = _median_us(encode, n)
    render_us, render_runs = _median_us(render, n)
    snapshot_us, _ = _median_us(snapshot, n)
    trailer_us, _ = _median_us(trailer, n)
    build_us, _ = _median_us(build, n)
    frame_us, _ = _median_us(frame, n)
    dict_us, _ = _median_us(status_dict, n)
    loop.close()
    size = len(last.encode(view).body)
    print(
        f"iwip-lab bench --encode: the page's view ({len(view.column_ids)} columns, binary float64), "
        f"batches of {ROWS} rows, {size} B frames with the status block, {n} batches a run (median of 5 runs)"
    )
    print(f"  status + Batch.build + encode {encode_us:6.2f} us  (runs {' '.join(f'{x:.2f}' for x in encode_runs)})")
    print(
        f"    of which the status         {snapshot_us:6.2f} us  (Session.status_snapshot: the block, one compiled call)"
    )
    print(f"    Batch.build                 {build_us:6.2f} us")
    print(f"    the trailer                 {max(0.0, trailer_us - build_us):6.2f} us  (events, state, reason)")
    print(f"    the frame (one kernel)      {frame_us:6.2f} us  (write_log_frame: header, the block, values, bytes)")
    print(f"  Subscriber.render             {render_us:6.2f} us  (runs {' '.join(f'{x:.2f}' for x in render_runs)})")
    print(f"  (a JSON client's Status dict  {dict_us:6.2f} us: Session.status(), not made for binary clients)")
    return 0

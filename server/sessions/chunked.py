"""Long step requests in chunks of bounded wall time, so the loop and other requests interleave."""

from __future__ import annotations

import time
from typing import Protocol

FIRST_CHUNK = 256  # steps of the first chunk, before the cost per step is known
YIELD = 0.001  # s the lock stays free between chunks (other requests, the loop's tick)


class Steppable(Protocol):
    """What :func:`step_in_chunks` drives: ``Session.step_chunk``."""

    def step_chunk(self, n: int, token: int) -> int | None: ...


def step_in_chunks(session: Steppable, n: int, token: int, chunk_time: float) -> int:
    """Step ``session`` ``n`` control steps, each chunk under its lock for about ``chunk_time``
    s of wall clock (stepping plus sending the rows); returns the steps done.

    The chunk size follows the measured cost per step (kernel and encoding), so a chunk holds
    the lock about ``chunk_time`` whatever ``sim.substeps`` or the number of clients. Ends
    early on divergence, when a later control request supersedes ``token`` or the server
    stops (``step_chunk`` answers None).
    """
    done = 0
    cost: float | None = None  # wall s per step, smoothed
    while done < n:
        left = n - done
        size = min(left, FIRST_CHUNK) if cost is None else max(1, min(left, int(chunk_time / cost)))
        t0 = time.perf_counter()
        got = session.step_chunk(size, token)
        elapsed = time.perf_counter() - t0
        if not got:
            break
        done += got
        per = max(elapsed / got, 1e-9)
        cost = per if cost is None else 0.5 * cost + 0.5 * per
        if got < size:
            break  # diverged
        time.sleep(YIELD)
    return done

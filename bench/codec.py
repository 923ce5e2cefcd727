"""``iwip-lab bench --codec``: what the run library's writer spends compressing one checkpoint.

A checkpoint of one session at 1 ms (2 s: 2,000 log rows of a balancing run of the default
preset) encoded as the library stores it (``sim_core/runlib/codec.py``: each column
delta-coded, byte-shuffled, then compressed), with Zstandard level 1 (the codec's) and with
zlib level 1 (what the library wrote before: ``IWC2`` blobs), and decoded back. Medians of 7
runs of 20 blocks, ms of this thread's CPU time per block, and the size ratio (raw / stored).
"""

from __future__ import annotations

import statistics
import time
import zlib
from collections.abc import Callable

import numpy as np

BLOCK_ROWS = 2000  # a 2 s checkpoint at 1 ms
BLOCKS = 20  # blocks per run
RUNS = 7


def _median_ms(work: Callable[[], object]) -> float:
    runs = []
    for _ in range(RUNS):
        t0 = time.thread_time()
        for _ in range(BLOCKS):
            work()
        runs.append((time.thread_time() - t0) / BLOCKS * 1e3)
    return statistics.median(runs)


def main() -> int:
    """Print the figures (module docstring)."""
    from server.sessions.scenario import build_simulation
    from sim_core.runlib.codec import _shuffle, decode_block, encode_block

    sim = build_simulation("sim-s1-case1")
    sim.step(BLOCK_ROWS + 1000)
    rows = np.ascontiguousarray(sim.log[1000 : 1000 + BLOCK_ROWS])

    def zlib_block() -> bytes:
        return b"".join(zlib.compress(_shuffle(rows[:, j]), 1) for j in range(rows.shape[1]))

    blob, old = encode_block(rows), zlib_block()
    zstd_ms, zlib_ms = _median_ms(lambda: encode_block(rows)), _median_ms(zlib_block)
    decode_ms = _median_ms(lambda: decode_block(blob))
    print(f"iwip-lab bench --codec: a checkpoint of {BLOCK_ROWS} rows x {rows.shape[1]} columns ({rows.nbytes} B)")
    print(
        f"  zstd level 1 (the codec)  {zstd_ms:6.3f} ms  ratio {rows.nbytes / len(blob):4.2f}  decode {decode_ms:.3f} ms"
    )
    print(f"  zlib level 1 (before)     {zlib_ms:6.3f} ms  ratio {rows.nbytes / len(old):4.2f}")
    print(
        f"  zlib / zstd: {zlib_ms / zstd_ms:.1f}x the CPU; 30 sessions at 1 ms: {30 * zstd_ms / 20:.2f} against "
        f"{30 * zlib_ms / 20:.2f} % of a core"
    )
    return 0

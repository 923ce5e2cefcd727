"""The compiled kernel releases the GIL: Python threads keep running while it steps."""

from __future__ import annotations

import threading
import time

import pytest

from sim_core import Simulation


@pytest.mark.integration  # about 1 s of heavy steps
def test_a_long_run_in_a_thread_leaves_the_main_thread_running() -> None:
    sim = Simulation({"sim.substeps": 500})  # heavy steps: one call lasts about a second
    sim.step(10)  # compiled (or loaded from the cache) before timing
    n = 40_000
    span: dict[str, float] = {}

    def work() -> None:
        span["start"] = time.perf_counter()
        sim.step(n)
        span["end"] = time.perf_counter()

    worker = threading.Thread(target=work)
    worker.start()  # holding the GIL, the kernel would keep even this call from returning
    beats = [time.perf_counter()]
    while worker.is_alive():  # pure Python: needs the GIL at every iteration
        x = 0
        for i in range(200):
            x += i
        beats.append(time.perf_counter())
    worker.join()
    assert sim.k == 10 + n and not sim.diverged
    kernel_time = span["end"] - span["start"]
    assert kernel_time > 0.2, f"the run was too short to tell ({kernel_time:.3f} s)"
    # with the GIL held the main thread makes no progress during the run: no beat inside it;
    # released, the main thread beats all along it (in each half of it)
    mid = 0.5 * (span["start"] + span["end"])
    first = [b for b in beats if span["start"] < b < mid]
    second = [b for b in beats if mid <= b < span["end"]]
    assert first and second and len(first) + len(second) > 100, (len(first), len(second), kernel_time)

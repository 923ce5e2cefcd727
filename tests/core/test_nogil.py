"""The compiled kernel releases the GIL: Python threads keep running while it steps."""

from __future__ import annotations

import itertools
import threading
import time

from sim_core import Simulation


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
    inside = [span["start"], *(b for b in beats if span["start"] < b < span["end"]), span["end"]]
    gaps = [b - a for a, b in itertools.pairwise(inside)]
    # with the GIL held the main thread makes no progress during the run: one gap = kernel_time
    assert max(gaps) < 0.5 * kernel_time, f"main thread froze {max(gaps):.3f} s of a {kernel_time:.3f} s run"
    assert len(inside) > 100

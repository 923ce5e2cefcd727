"""``iwip-lab bench``: speed of the simulation core, in simulated seconds per wall second.

Three figures, each the median of several repetitions (this machine has 2 noisy cores):

1. one run of the testbed ASTW preset (testbed sensors, 6 ms control, plant step 1 ms),
   compilation excluded;
2. a batch of 1,000 runs of 10 s each on all local cores (process pool), wall time
   including the pool's start-up;
3. the same model as a plain Python loop (numba's JIT disabled in a subprocess), for the
   ratio.

Targets (issue 2): one run >= 5,000x real time; the batch <= 10 s.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor

from sim_core import Simulation
from sim_core.config.presets import load_preset

PRESET = "exp1-astw"


def _one_run(duration: float, seed: int = 1) -> float:
    sim = Simulation({**load_preset(PRESET).overrides, "sim.seed": seed, "sim.duration": duration}, preset=PRESET)
    t0 = time.perf_counter()
    sim.run()
    return time.perf_counter() - t0


def single_run_speed(duration: float = 60.0, repeats: int = 7) -> tuple[float, list[float]]:
    """Median simulated s per wall s of one ``duration``-second run, and all samples."""
    _one_run(1.0)  # compile / load the cache
    samples = [duration / _one_run(duration, seed=i + 1) for i in range(repeats)]
    return statistics.median(samples), samples


def _batch_chunk(seeds: list[int]) -> float:
    base = load_preset(PRESET).overrides
    total = 0.0
    for seed in seeds:
        sim = Simulation({**base, "sim.seed": seed, "sim.duration": 10.0}, preset=PRESET)
        sim.run()
        total += sim.t
    return total


def batch_speed(n_runs: int = 1000, workers: int | None = None) -> tuple[float, float]:
    """(wall seconds, simulated seconds) of ``n_runs`` 10-s runs on ``workers`` processes."""
    workers = workers or os.cpu_count() or 1
    seeds = list(range(n_runs))
    chunks = [seeds[i::workers] for i in range(workers)]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers) as pool:
        simulated = sum(pool.map(_batch_chunk, chunks))
    return time.perf_counter() - t0, simulated


def python_loop_speed(duration: float = 1.0) -> float:
    """Simulated s per wall s of the same model with numba disabled (plain Python)."""
    code = f"import time; from bench.sim import _one_run; _one_run(0.05); print({duration} / _one_run({duration}))"
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def main(quick: bool = False) -> int:
    """Print the benchmark's figures; returns 0."""
    repeats = 3 if quick else 7
    print(f"IWIP Lab core benchmark: preset {PRESET} (testbed sensors, dt 6 ms, 6 RK4 substeps of 1 ms)")
    median, samples = single_run_speed(repeats=repeats)
    print(
        f"  one 60 s run:        median {median:,.0f}x real time  (samples: {', '.join(f'{s:,.0f}' for s in samples)}; target >= 5,000x)"
    )
    batch_runs: list[tuple[float, float]] = [batch_speed() for _ in range(1 if quick else 3)]
    walls = [w for w, _ in batch_runs]
    wall = statistics.median(walls)
    simulated = batch_runs[0][1]
    print(
        f"  batch 1,000 x 10 s:  median {wall:.2f} s wall on {os.cpu_count()} processes = {simulated / wall:,.0f}x real time (target <= 10 s)"
    )
    py = python_loop_speed()
    print(f"  plain Python loop:   {py:,.1f}x real time (numba disabled, same code)")
    print(f"  compiled / Python:   {median / py:,.0f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""``./lab bench sweep``: the bare compiled loop, one run, the batch path and the 10,000-run Monte Carlo, side by side.

All on sim-s2 (ASTW, ideal sensors and actuator, 1 ms control, 1 RK4 substep of 1 ms), each the
median of ``--repeats`` measurements in this one process (the machine is shared, so CPU-time
figures are given beside wall-time ones: a loaded machine moves the wall far more):

1. the bare loop: the plant (22), the ASTW law and RK4 only (no sensors, no log, no checks), a
   small compiled function here calling the lab's own law and integrator;
2. one :class:`~sim_core.Simulation` of ``--duration`` s (its log written, its checks done): the median
   of the runs after the process's first, whose log goes to the first's recycled buffer, and that first
   run alone (its log on fresh pages);
3. the sweep's batch path (:func:`iwip_lab.studies.sweep.run_batch`) on one core, in this process;
4. the same on every core (local processes), steps per wall s and per core;
5. ``iwip-lab sweep --preset sim-s2 --monte-carlo N --uniform uncertainty.dI=0,300 --set
   sim.duration=10 --no-plots --quiet`` in a fresh process: wall time and peak RSS, and a
   ``--rss-runs`` study of 1 s runs for the memory of a large study.

Targets (issue 31): the Monte Carlo <= 10 s on 2 cores; the batch >= 0.6 and one run >= 0.9 of
the bare loop's steps per s per core.
"""

from __future__ import annotations

import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numba import njit

from iwip_lab.studies import sweep
from sim_core import Simulation
from sim_core.config.readings import DEFAULT_READING
from sim_core.config.scenario import Scenario
from sim_core.controllers import astw
from sim_core.engine import layout as Lo
from sim_core.model.plant import rk4_interval

PRESET = "sim-s2"


@njit(cache=True, nogil=True, error_model="numpy")
def bare_loop(p: Any, x: Any, c: Any, n: int) -> float:
    """``n`` control steps of the plant under the ASTW with RK4, in place on ``x`` and ``c``: nothing else."""
    dt = p[Lo.P_DT]
    n_sub = int(p[Lo.P_SUBSTEPS])
    m = np.empty(4)
    d = np.empty(Lo.N_D)
    for i in range(n):
        t = i * dt
        for j in range(4):
            m[j] = x[j]
        u = astw.output(p, c, m, d)
        astw.update(p, c, d, 0.0, dt)
        rk4_interval(p, x, t, dt, n_sub, u)
    return x[0]


def _config(duration: float) -> dict[str, Any]:
    return {**Scenario(PRESET, None, DEFAULT_READING).overrides(), "sim.duration": duration}


def _timed(fn: Callable[[], int]) -> tuple[float, float]:
    """(steps per CPU s of this thread, steps per wall s) of ``fn()`` returning its steps."""
    c0, w0 = time.thread_time(), time.perf_counter()
    steps = fn()
    return steps / max(time.thread_time() - c0, 1e-9), steps / (time.perf_counter() - w0)


def bare_speed(duration: float) -> tuple[float, float]:
    """Steps/s (CPU, wall) of the bare loop over ``duration`` s of sim-s2."""
    sim = Simulation(_config(duration))
    n = round(duration / sim.dt)

    def go() -> int:
        bare_loop(sim.kernel_arrays()[0], sim.x.copy(), sim.c.copy(), n)
        return n

    return _timed(go)


def one_run_speed(duration: float) -> tuple[float, float]:
    """Steps/s (CPU, wall) of one :class:`Simulation` run of ``duration`` s (construction excluded)."""
    sim = Simulation(_config(duration))

    def go() -> int:
        sim.run()
        return sim.k

    return _timed(go)


def _study(n_runs: int, duration: float) -> sweep.Study:
    points = sweep.monte_carlo_points(n_runs, sweep.parse_uniform(["uncertainty.dI=0,300"]), seed=1)
    return sweep.build_study(PRESET, points, fixed={"sim.duration": duration})


def batch_speed(n_runs: int, workers: int, duration: float = 10.0) -> tuple[float, float]:
    """Steps/s (CPU of this thread, wall) of the sweep's batch path over ``n_runs`` runs."""
    specs = _study(n_runs, duration)
    return _timed(lambda: sum(round(o.t_end / o.dt) for o in sweep.run_batch(specs, workers=workers)))


def _peak_rss_mib(argv: list[str]) -> tuple[float, float]:
    """(wall s, peak RSS MiB of the process and the workers it waited for) of a command."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} exited with {proc.returncode}")
    return wall, usage.ru_maxrss / 1024.0


def monte_carlo(n_runs: int, duration: float = 10.0, workers: int | None = None) -> tuple[float, float]:
    """(wall s, peak RSS MiB) of the CLI's ``n_runs``-run Monte Carlo of sim-s2 in a fresh process."""
    with tempfile.TemporaryDirectory() as out:
        argv = [sys.executable, "-m", "iwip_lab.entry", "sweep", "--preset", PRESET, "--monte-carlo", str(n_runs)]
        argv += ["--uniform", "uncertainty.dI=0,300", "--set", f"sim.duration={duration}", "--no-plots", "--quiet"]
        argv += ["--out", out] + ([] if workers is None else ["--workers", str(workers)])
        return _peak_rss_mib(argv)


def _median(samples: Sequence[tuple[float, ...]], i: int) -> float:
    return statistics.median(s[i] for s in samples)


def _load() -> str:
    """The 1-minute load average now (``uptime``'s first figure)."""
    return f"{os.getloadavg()[0]:.2f}"


def main(repeats: int = 3, duration: float = 60.0, runs: int = 10_000, rss_runs: int = 100_000) -> int:
    """Print the figures side by side, each with the load average after it was measured; returns 0."""
    cores = os.cpu_count() or 1
    print(f"IWIP Lab sweep benchmark: {PRESET} (ASTW, ideal sensors, dt 1 ms, 1 RK4 substep), {cores} cores")
    print(f"  load average before: {', '.join(f'{v:.2f}' for v in os.getloadavg())}")
    bare_speed(0.1), one_run_speed(0.1), batch_speed(4, 1, 0.1)  # compile / load the caches
    bare = [bare_speed(duration) for _ in range(repeats)]
    loads = [_load()]
    # the process's first run writes its log to fresh pages; the next ones to the recycled buffer
    first, *one = [one_run_speed(duration) for _ in range(repeats + 1)]
    loads.append(_load())
    batch1 = [batch_speed(200, 1) for _ in range(repeats)]
    loads.append(_load())
    batch_all = [batch_speed(2000, cores) for _ in range(repeats)]
    loads.append(_load())
    ref = _median(bare, 0)  # (all cores: no CPU figure, the workers' CPU is not this thread's)
    rows = [
        ("bare loop (plant + law + RK4), 1 core", _median(bare, 0), _median(bare, 1), loads[0]),
        (f"one Simulation run of {duration:g} s", _median(one, 0), _median(one, 1), loads[1]),
        ("  the process's first (fresh log pages)", first[0], first[1], loads[1]),
        ("batch path, 1 core (200 runs x 10 s)", _median(batch1, 0), _median(batch1, 1), loads[2]),
        (f"batch path, {cores} cores (2,000 x 10 s), per core", math.nan, _median(batch_all, 1) / cores, loads[3]),
    ]
    head = f"{'steps/CPU s':>12s} {'steps/wall s':>13s} {'/ bare (CPU)':>13s} {'/ bare (wall)':>13s} {'load':>6s}"
    print(f"  {'':46s} {head}")
    for name, cpu, wall, load in rows:
        ratios = f"{cpu / ref:13.2f} {wall / _median(bare, 1):13.2f}"
        print(f"  {name:46s} {cpu / 1e6:10.2f} M {wall / 1e6:11.2f} M {ratios} {load:>6s}")
    print(f"    (batch path on {cores} cores: {_median(batch_all, 1) / 1e6:.2f} M steps per wall s in all)")
    mc, mc_loads = [], []
    for _ in range(repeats):
        mc.append(monte_carlo(runs))
        mc_loads.append(_load())
    walls = ", ".join(f"{w:.1f} (load {ld})" for (w, _), ld in zip(mc, mc_loads, strict=True))
    print(f"  Monte Carlo {runs:,} x 10 s (CLI, {cores} processes): median {_median(mc, 0):.1f} s wall: {walls};")
    print(f"    peak RSS {_median(mc, 1):.0f} MiB; target <= 10 s")
    if rss_runs:
        big = monte_carlo(rss_runs, duration=1.0)
        print(
            f"  {rss_runs:,} x 1 s (CLI): {big[0]:.1f} s wall, peak RSS {big[1]:.0f} MiB (flat memory: about the above),"
            f" load {_load()}"
        )
    print(f"  load average after: {', '.join(f'{v:.2f}' for v in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

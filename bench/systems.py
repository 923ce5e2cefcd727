"""``./lab bench systems``: ns per RK4 step of each system's compiled dynamics, against today's plant's.

Each system's ``rk4_interval`` (``sim_core/systems/``) advances a state near its upright by
``--steps`` RK4 steps of 1e-4 s in one call (short, so that a loaded machine seldom preempts one) (no friction, a small constant torque); today's
IWIP step is ``sim_core.model.plant.rk4_interval`` on the kernel's parameter vector (the fast
path: no friction, push or D). Prints the median and the minimum of ``--repeats`` timings per
system in ns per step (on a loaded machine the minimum is the steadier) and their ratios to today's plant.

Then the lab's kernel per control step (the ASTW, ideal sensors, the log: the whole tick of
``sim_core/engine/kernel.py``) on each system's preset (``sim-s1-case1`` for the IWIP, one RK4
substep each), ``--repeats``/10 runs of 60 s at 1 ms: ns per step and the ratio to the IWIP's
(issue 27: within 10 %).
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import numpy as np


def _timings_ns(step: Callable[[np.ndarray], None], x0: np.ndarray, steps: int, repeats: int) -> tuple[float, float]:
    """(median, minimum) wall time per RK4 step (ns) of ``step`` applied to a copy of ``x0``."""
    step(x0.copy())  # compile or load from the cache
    times = []
    for _ in range(repeats):
        x = x0.copy()
        t0 = time.perf_counter_ns()
        step(x)
        times.append((time.perf_counter_ns() - t0) / steps)
    return statistics.median(times), min(times)


def main(steps: int = 20_000, repeats: int = 101) -> int:
    """Print the medians (module docstring)."""
    from sim_core.config.values import pack, resolve
    from sim_core.model import plant
    from sim_core.systems import SYSTEM_NAMES, get_system
    from sim_core.systems.base import ClassISystem

    p_lab = pack(resolve({}))
    x0 = np.array([0.01, 0.0, 0.0, 0.0])
    h = 1e-4
    today, today_min = _timings_ns(
        lambda x: plant.rk4_interval(p_lab, x, 0.0, steps * h, steps, 1e-4), x0, steps, repeats
    )
    print(f"RK4 step, {repeats} timings of {steps:,} steps of {h:g} s: ns per step, median (minimum), ratio to today's")
    print(f"  {'today (sim_core.model.plant)':<30} {today:7.1f} ({today_min:6.1f})   1.00 (1.00)")
    for name in SYSTEM_NAMES:
        system = get_system(name)
        p = system.packed()

        def advance(x: np.ndarray, system: ClassISystem = system, p: np.ndarray = p) -> None:
            system.compiled_rk4(p, x, steps * h, steps, 1e-4, 0.0)

        ns, ns_min = _timings_ns(advance, x0, steps, repeats)
        print(f"  {name:<30} {ns:7.1f} ({ns_min:6.1f})   {ns / today:4.2f} ({ns_min / today_min:4.2f})")
    _kernel_per_system(max(3, repeats // 10))
    return 0


def _kernel_per_system(repeats: int, seconds: float = 60.0) -> None:
    """Print the kernel's ns per control step on each system's preset and the ratio to the IWIP's."""
    from sim_core.config.presets import load_preset
    from sim_core.engine.simulation import Simulation

    presets = {"iwip": "sim-s1-case1", "tora": "tora-rtac", "acrobot": "acrobot-spong"}
    print(
        f"lab kernel (ASTW, ideal sensors, log), {repeats} runs of {seconds:g} s at 1 ms: ns per step, median (minimum)"
    )
    base = 0.0
    for name, preset in presets.items():
        cfg = load_preset(preset).config({"sim.substeps": 1, "sim.dt": 1e-3})
        Simulation(cfg).run(0.01)  # compile or load from the cache
        times = []
        for _ in range(repeats):
            sim = Simulation(cfg)
            t0 = time.perf_counter_ns()
            sim.run(seconds)
            times.append((time.perf_counter_ns() - t0) / sim.k)
        ns = statistics.median(times)
        base = base or ns
        print(f"  {name:<30} {ns:7.1f} ({min(times):6.1f})   {ns / base:4.2f}")

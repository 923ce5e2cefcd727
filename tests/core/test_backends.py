"""The engine's backend injection point: a backend steps the run until the next reset."""

from __future__ import annotations

from typing import Any

import numpy as np

from sim_core import Simulation, pack
from sim_core.engine import backends
from sim_core.engine.kernel import run_steps


class CountingKernel:
    """A backend that delegates to the kernel and counts the steps it was asked for."""

    def __init__(self) -> None:
        self.steps = 0
        self.params: list[np.ndarray] = []

    def load_params(self, p: np.ndarray) -> None:
        self.params.append(p.copy())

    def run_steps(
        self, p: np.ndarray, x: np.ndarray, c: np.ndarray, s: np.ndarray, rng: np.ndarray, k0: int, n: int, log: Any
    ) -> tuple[int, int]:
        self.steps += n
        return run_steps(p, x, c, s, rng, k0, n, log)


def test_an_injected_backend_steps_the_run_until_the_reset() -> None:
    checked: list[float] = []
    backends.register(
        "counting", lambda cfg: checked.append(cfg["controller.astw.km"]), lambda cfg, p: CountingKernel()
    )
    plain, injected = Simulation({"sim.seed": 4}), Simulation({"sim.seed": 4})
    backend = CountingKernel()
    injected.use_backend("counting", backend)
    assert not injected.compiled
    plain.step(250)
    injected.step(250)
    assert backend.steps == 250 and np.array_equal(plain.log, injected.log, equal_nan=True)
    injected.set({"controller.astw.km": 2.0})  # checked by the backend's kind, then handed to it
    assert checked == [2.0]
    assert len(backend.params) == 1 and np.array_equal(backend.params[0], pack(injected.config))
    injected.reset()
    assert injected.compiled and backend.steps == 250


def test_the_c_backend_is_loaded_when_first_asked_for() -> None:
    assert backends.make({"controller.backend": "kernel"}, np.zeros(1)) is None
    sim = Simulation({"controller.backend": "c"})  # sim_core.codegen.sil, named in backends.PROVIDERS
    assert not sim.compiled

"""Software in the loop: ``controller.backend = c`` runs the same experiment as the kernel."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from sim_core import ConfigError, Simulation, replay
from sim_core import metrics as metrics_mod
from sim_core.codegen.export import DOUBLE_RTOL, relative_errors
from sim_core.config.presets import load_preset
from sim_core.engine import layout as Lo

pytestmark = pytest.mark.integration  # builds C with the system compiler


def pair(preset: str, **extra: Any) -> tuple[Simulation, Simulation]:
    cfg = {**load_preset(preset).overrides, **extra}
    return Simulation(cfg, preset=preset), Simulation({**cfg, "controller.backend": "c"}, preset=preset)


def commands(sim: Simulation) -> np.ndarray:
    return sim.log[:, Lo.L_VOLT] if sim.config["actuator.motor"] else sim.log[:, Lo.L_TAU]


def assert_same_experiment(kernel: Simulation, c: Simulation) -> None:
    assert c.status == kernel.status and c.k == kernel.k
    # commands on the same measurements: the sensors sampled the same states
    np.testing.assert_array_equal(c.log[:, Lo.L_M_TH1 : Lo.L_M_TH2D + 1], kernel.log[:, Lo.L_M_TH1 : Lo.L_M_TH2D + 1])
    assert relative_errors(commands(c), commands(kernel)).max() <= DOUBLE_RTOL
    mk = metrics_mod.compute(kernel.log, kernel.dt)
    mc = metrics_mod.compute(c.log, c.dt)
    for key, value in mk.items():
        if isinstance(value, float) and np.isfinite(value):
            assert mc[key] == pytest.approx(value, rel=1e-6, abs=1e-300), key
        else:
            assert mc[key] == value or (np.isnan(mc[key]) and np.isnan(value)), key


@pytest.mark.parametrize("preset", ["exp2-astw", "exp1-smc", "sim-s1-case1", "sim-s3-stw"])
def test_c_backend_runs_the_same_experiment(preset: str) -> None:
    kernel, c = pair(preset)
    kernel.run()
    c.run()
    assert_same_experiment(kernel, c)
    # the diagnostics (sigma, k1, ...) come from the C module's struct and match too
    np.testing.assert_allclose(c.log[:, Lo.L_SIGMA], kernel.log[:, Lo.L_SIGMA], rtol=1e-12, atol=0)


def test_live_changes_and_controller_switch_reach_the_c_module() -> None:
    kernel, c = pair("exp2-stw")
    for sim in (kernel, c):
        sim.step(500)
        sim.set({"controller.stw.k1": 3.0, "controller.stw.Theta": 0.5})
        sim.step(500)
        sim.set({"controller.name": "rise"})
        sim.step(500)
        sim.push(force=6.0)
        sim.step(800)
    assert_same_experiment(kernel, c)
    assert np.any(kernel.log[500:1000, Lo.L_K1] == 3.0)
    # the replay document repeats the C run
    again = replay(c.replay_document())
    assert again.config["controller.backend"] == "c"
    np.testing.assert_array_equal(again.log, c.log)


def test_backend_c_refuses_a_law_without_export() -> None:
    sim = Simulation({**load_preset("exp2-astw").overrides, "controller.backend": "c"})
    sim.step(10)
    before = sim.log.copy()
    with pytest.raises(ConfigError, match=r"controller\.backend"):
        sim.set({"controller.name": "none"})
    assert sim.config["controller.name"] == "astw"
    np.testing.assert_array_equal(sim.log, before)
    with pytest.raises(ConfigError, match=r"controller\.backend"):
        Simulation({"controller.name": "none", "controller.backend": "c"})
    with pytest.raises(ConfigError, match=r"controller\.backend"):
        Simulation({"controller.backend": "fortran"})

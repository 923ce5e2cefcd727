"""One compiled loop per law (``sim_core/engine/kernel.py``): each law's run is the contract's steps
with the law chosen at every step, number for number.

The reference steps the contract from Python, one step at a time, with the kernel's per-step law
dispatch (``_controller_output`` / ``_controller_update``, the functions the loop used before it was
specialised per law, and which the linear analysis still calls), the sensor model, the actuator and
RK4: the plant state, the torque and the command of every step must equal the log's bit for bit,
for every law, with ideal sensors (sim-s2) and the testbed's noisy sensors and motor (exp1).
"""

from __future__ import annotations

import numpy as np
import pytest

from sim_core import Simulation
from sim_core.config.readings import DEFAULT_READING
from sim_core.config.scenario import Scenario
from sim_core.controllers import CONTROLLERS
from sim_core.engine import layout as Lo
from sim_core.engine.kernel import _controller_output, _controller_update
from sim_core.model.actuator import actuate
from sim_core.model.plant import rk4_interval
from sim_core.model.sensors import measure

STEPS = 300


def _reference(sim: Simulation) -> np.ndarray:
    """(t, theta1, theta1_dot, theta2, theta2_dot, tau, u_cmd) of each step, stepped from Python."""
    p, x, c, s, rng, _ = (a.copy() for a in sim.kernel_arrays())
    dt, n_sub, cid = float(p[Lo.P_DT]), int(p[Lo.P_SUBSTEPS]), float(p[Lo.P_CTRL])
    m, d = np.empty(4), np.empty(Lo.N_D)
    rows = []
    for k in range(STEPS):
        t = k * dt
        if p[Lo.P_SENSOR_MODE] == 0.0:
            m[:] = x
        else:
            measure(p, x, s, rng, dt, m)
        u_cmd = _controller_output(cid, p, c, m, d)
        tau, _volt, sat = actuate(p, u_cmd, x[Lo.X_TH2D], m[3])
        rows.append([t, *x, tau, u_cmd])
        _controller_update(cid, p, c, d, sat, dt)
        rk4_interval(p, x, t, dt, n_sub, tau)
    return np.array(rows)


@pytest.mark.integration  # a compiled loop per law: several s in all
@pytest.mark.parametrize("preset", ["sim-s2", "exp1-astw"])
@pytest.mark.parametrize("law", sorted(CONTROLLERS))
def test_each_laws_loop_is_the_contract_with_the_law_chosen_at_every_step(preset: str, law: str) -> None:
    config = Scenario(preset, None, DEFAULT_READING).overrides()
    sim = Simulation({**config, "controller.name": law, "sim.duration": STEPS * 1e-3, "sim.dt": 1e-3})
    want = _reference(sim)
    sim.run()
    assert not sim.diverged and sim.k == STEPS
    cols = [Lo.L_T, Lo.L_TH1, Lo.L_TH1D, Lo.L_TH2, Lo.L_TH2D, Lo.L_TAU, Lo.L_U_CMD]
    np.testing.assert_array_equal(sim.log[:, cols], want)

"""The log's disturbance columns are the model's disturbances at each step's time and angle, bit for bit.

The kernel writes them as constants over a call in which no push, held push or D(z2, t) acts
(``kernel.quiet_span``) instead of evaluating them again at every step; the expectation here is
the model's own functions (``sim_core/model/disturbances.py``) evaluated on each logged row, for
runs stepped in calls of odd lengths whose edges fall inside and around the pushes and D's window.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from sim_core import Simulation
from sim_core.engine import layout as Lo
from sim_core.model.disturbances import matched_disturbance, pendulum_disturbance, total_push_force

BASE: dict[str, Any] = {"controller.name": "astw", "init.theta1": 0.05, "sim.dt": 1e-3}
CASES: dict[str, dict[str, Any]] = {
    "nothing": {},
    "negative zero torque, D on the pendulum": {"disturbance.ext_torque": -0.0, "disturbance.d_channel": "pendulum"},
    "constant torque": {"disturbance.ext_torque": 0.02},
    "push": {"push.t": 0.1234, "push.force": 3.0, "push.duration": 0.05, "push.shape": "triangle"},
    "rectangle push from t = 0": {"push.t": 0.0, "push.force": -2.0, "push.duration": 0.011, "push.shape": "rectangle"},
    "D in a window, wheel": {"disturbance.d_on": True, "disturbance.d_t0": 0.101, "disturbance.d_t1": 0.2999},
    "D in a window, pendulum": {
        "disturbance.d_on": True,
        "disturbance.d_t0": 0.05,
        "disturbance.d_t1": 0.25,
        "disturbance.d_channel": "pendulum",
        "disturbance.ext_torque": -0.01,
    },
}


def _expected(sim: Simulation) -> np.ndarray:
    """(disturbance, push_force, d_matched) of each row from the model's functions."""
    p = sim.kernel_arrays()[0]
    rows = [
        (pendulum_disturbance(p, t, th1), total_push_force(p, t), matched_disturbance(p, t, th1))
        for t, th1 in sim.log[:, [Lo.L_T, Lo.L_TH1]]
    ]
    return np.array(rows)


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a).view(np.uint64)


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("call", [1, 37, 400])
def test_the_disturbance_columns_are_the_models_at_every_step(case: str, call: int) -> None:
    sim = Simulation({**BASE, **CASES[case]})
    while sim.k < 400:
        sim.step(call)
    assert not sim.diverged
    got = sim.log[:, [Lo.L_DIST, Lo.L_PUSH, Lo.L_DM]]
    np.testing.assert_array_equal(_bits(got), _bits(_expected(sim)))  # (bits: 0.0 is not -0.0 here)


def test_a_held_push_set_live_is_logged_from_its_step_on() -> None:
    sim = Simulation(BASE)
    sim.step(123)
    sim.hold_push(-1.5, height=0.2)
    sim.step(100)
    sim.hold_push(0.0)
    sim.step(77)
    push = sim.log[:, Lo.L_PUSH]
    assert np.all(push[:123] == 0.0) and np.all(push[123:223] == -1.5) and np.all(push[223:] == 0.0)
    dist = sim.log[:, Lo.L_DIST]
    np.testing.assert_allclose(dist[123:223], -1.5 * 0.2 * np.cos(sim.log[123:223, Lo.L_TH1]), rtol=1e-14)
    assert not math.isnan(dist[-1]) and dist[-1] == 0.0

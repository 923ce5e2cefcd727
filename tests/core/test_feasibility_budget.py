"""Unsimulatable configurations refused in the core, and the log's memory estimate."""

from __future__ import annotations

import numpy as np
import pytest

from sim_core import COLUMNS, ConfigError, Simulation
from sim_core.config.values import validate
from sim_core.engine import budget as B


@pytest.mark.parametrize(
    ("changes", "key", "word"),
    [
        ({"plant.i1": 0.0, "plant.l": 0.0, "plant.L1": 0.0}, "plant.i1", "inertia"),
        ({"controller.name": "lqr", "controller.lqr.q_wheel": 0.0}, "controller.lqr.q_wheel", "Riccati"),
        ({"plant.I": 1e-9, "uncertainty.dI": -90.0, "plant.m0": 1e4}, None, None),  # tiny but simulatable
    ],
)
def test_unsimulatable_configurations_are_refused_and_nothing_changes(
    changes: dict[str, float], key: str | None, word: str | None
) -> None:
    if key is None:
        Simulation(changes).step(3)  # no refusal: a positive inertia however small
        return
    assert word is not None  # a refused configuration names its word
    with pytest.raises(ConfigError) as err:
        Simulation(changes)
    assert err.value.key == key and word in err.value.message
    sim = Simulation()
    sim.step(10)
    config, log = dict(sim.config), sim.log.copy()
    with pytest.raises(ConfigError):
        sim.set(changes)
    assert sim.config == config and sim.events == [] and sim.pending == {}
    sim.step(10)
    twin = Simulation()
    twin.step(20)
    assert np.array_equal(sim.log[:10], log, equal_nan=True)
    assert np.array_equal(sim.log, twin.log, equal_nan=True)


def test_json_edge_values_are_refused_naming_the_key() -> None:
    with pytest.raises(ConfigError, match="largest float") as err:
        validate("plant.m", 10**400)
    assert err.value.key == "plant.m"
    for value in (0, 1):
        with pytest.raises(ConfigError, match="true or false"):
            validate("actuator.motor", value)
    assert validate("actuator.motor", True) is True
    assert validate("actuator.motor", "false") is False  # the CLI's --set text


def test_the_log_estimate() -> None:
    row = 8 * len(COLUMNS)  # one float64 per column
    assert B.ROW_BYTES == row
    assert B.rows_for(1e6, 1e-3) == 10**9
    assert f"{10**9 * row / 2**30:.3g} GiB" in B.describe(10**9) and f"1,000,000,000 rows x {row} B" in B.describe(
        10**9
    )
    assert B.rows_within(2**30) == 2**30 // row
    assert B.parse_size("4GiB") == 4 * 2**30 and B.parse_size("1.5 MB") == 1_500_000 and B.parse_size("99") == 99
    for bad in ("lots", "4 GiBs", "-1MB", ""):
        with pytest.raises(ValueError):
            B.parse_size(bad)
    B.check(100, 100 * row, "k", "a run")
    with pytest.raises(B.BudgetError) as err:
        B.check(101, 100 * row, "k", "a run")
    assert err.value.estimate() == {"rows": 101, "bytes": 101 * row, "budget": 100 * row, "row_bytes": row}


def test_max_rows_keeps_the_allocation_within_the_budget() -> None:
    sim = Simulation()
    sim.max_rows = 3000
    sim.step(2000)
    sim.step(1000)  # doubling would allocate 4096 rows
    assert sim._log.shape[0] == 3000 and sim.k == 3000
    free = Simulation()
    free.step(2000)
    free.step(1000)
    assert free._log.shape[0] == 4096
    assert np.array_equal(sim.log, free.log, equal_nan=True)

"""A task's runs resolved with their fixed keys shared (``study_specs.ChunkResolver``): each the dict
``resolve`` makes of the run's whole configuration (the expectation), whatever the other runs are."""

from __future__ import annotations

import math

import pytest

from iwip_lab.studies import sweep
from iwip_lab.studies.study_specs import ChunkResolver, RunSpec
from sim_core.config.schema import ConfigError
from sim_core.config.values import resolve


def _specs() -> list[RunSpec]:
    mc = sweep.monte_carlo_points(6, sweep.parse_uniform(["uncertainty.dI=0,300", "init.theta1=-1,1"]), seed=5)
    specs = list(sweep.build_study("sim-s2", mc, ["astw", "stw"], {"sim.duration": 1.0}))
    # a varied key the preset also sets (uncertainty.dI = 200 in sim-s2), another preset, a grid of laws
    specs += sweep.build_study("sim-s2", sweep.grid_points([("uncertainty.dI", [0.0, 50.0])]))
    specs += sweep.build_study("exp1-astw", sweep.grid_points([("controller.name", ["smc", "lqr"])]))
    specs.append(RunSpec(99, "no values", {"sim.duration": 0.5, "controller.name": "rise"}))
    specs.append(RunSpec(100, "values not in the config", {"sim.duration": 0.5}, values={"label": "x"}))
    return specs


def test_each_run_is_resolved_as_resolve_of_its_whole_configuration() -> None:
    specs = _specs()
    resolved = ChunkResolver()
    for spec in specs + specs[::-1]:  # (bases made by earlier runs reused, in either order)
        got, want = resolved(spec), resolve(spec.config)
        assert list(got) == list(want)  # the same keys in the same order
        for key, value in want.items():
            same = isinstance(value, float) and math.isnan(value) and math.isnan(got[key])
            assert same or (type(got[key]) is type(value) and got[key] == value), key


def test_a_varied_value_out_of_bounds_is_refused_naming_its_key() -> None:
    good = RunSpec(0, "ok", {"sim.duration": 0.5, "uncertainty.dI": 10.0}, values={"uncertainty.dI": 10.0})
    bad = RunSpec(1, "bad", {"sim.duration": 0.5, "uncertainty.dI": -1e9}, values={"uncertainty.dI": -1e9})
    resolved = ChunkResolver()
    resolved(good)
    with pytest.raises(ConfigError) as err:
        resolved(bad)
    assert "uncertainty.dI" in str(err.value)

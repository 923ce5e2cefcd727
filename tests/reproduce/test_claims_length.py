"""Every claim's run-length check (issue 29: a verdict that flips within a factor 2 of the run's length
is fragile): the long plan, the merge, and one long run's figure against a run of its own."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from iwip_lab.studies.claim_criteria import Claim, Verdict
from iwip_lab.studies.claims_length import LENGTH_GROUPS, RUN_LENGTH_FACTOR, with_length
from iwip_lab.studies.reproduce import plan
from sim_core import Simulation
from sim_core.config.scenario import scenario_overrides
from sim_core.config.values import resolve
from sim_core.engine import layout as Lo


def test_the_long_plan_is_the_plan_at_twice_each_runs_length() -> None:
    short = plan(reading="lab-choices", groups=LENGTH_GROUPS)
    long = plan(reading="lab-choices", groups=LENGTH_GROUPS, long=True)
    assert [s.group for s in long] == [s.group for s in short] and {s.group for s in long} == set(LENGTH_GROUPS)
    for a, b in zip(short, long, strict=True):
        ca, cb = resolve(a.config), resolve(b.config)
        assert cb["sim.duration"] == RUN_LENGTH_FACTOR * ca["sim.duration"]
        assert {k: v for k, v in cb.items() if k != "sim.duration"} == {
            k: v for k, v in ca.items() if k != "sim.duration"
        }
        assert b.label == f"{a.label} (x2 length)"
    # quick: twice the quick length (experiment 2 still passes its push at 20 s)
    quick = {s.group: resolve(s.config)["sim.duration"] for s in plan(quick=True, groups=("exp2",), long=True)}
    assert quick == {"exp2": 44.0}


def claim(verdict: Verdict, margin: float, value: float) -> Claim:
    return Claim(
        "k",
        "a statement",
        "a source",
        "a criterion",
        verdict,
        f"value {value}",
        {"value": value},
        (),
        {"holds": margin},
    )


def test_a_verdict_that_changes_with_the_length_keeps_its_own_and_is_fragile() -> None:
    (out,) = with_length([claim("partly", -0.5, 1.0)], [claim("reproduced", 0.4, 2.0)])
    assert out.verdict == "partly"
    assert out.fragile[0] == (
        "changes with run length (x1 vs x2 length): partly at the run's length, reproduced at x2 length"
    )
    assert out.numbers == {"value": 1.0, "x2 length: value": 2.0}
    assert out.margins == {"holds": -0.5, "x2 length: holds": 0.4}
    assert out.evidence == "value 1.0. At x2 length: reproduced"
    # the same verdict and margins of the same sign at both lengths: no flag
    (same,) = with_length([claim("partly", -0.5, 1.0)], [claim("partly", -0.4, 2.0)])
    assert same.fragile == ()
    # a claim the long runs cannot check (scenario 2's: its length check is its own) is left as it is
    unchecked = Claim("k", "a statement", "a source", "a criterion", "not checked", "the presets lack it")
    assert with_length([claim("partly", -0.5, 1.0)], [unchecked]) == [claim("partly", -0.5, 1.0)]
    with pytest.raises(ValueError, match="same claims"):
        with_length([claim("partly", -0.5, 1.0)], [])


@pytest.mark.integration
def test_the_reports_long_figures_are_those_of_a_run_twice_as_long(quick_reproduction: tuple[Path, str]) -> None:
    """Claim 1's max |theta1| over the last 2 s at twice the quick length, against its own Simulation."""
    out, _ = quick_reproduction  # iwip-lab reproduce --quick --workers 2 (tests/reproduce/conftest.py)
    stabilises = next(c for c in json.loads((out / "claims.json").read_text()) if c["key"] == "s1-stabilises")
    (numbers,) = [r["numbers"] for r in stabilises["readings"]]
    sim = Simulation(scenario_overrides("sim-s1-case1", variant=0, overrides={"sim.duration": 12.0}))
    sim.run()
    assert sim.t == pytest.approx(12.0)  # twice the quick 6 s
    last_2_s = sim.log[-round(2.0 / sim.dt) :, Lo.L_TH1]
    assert numbers["x2 length: tail_max_abs_theta1"] == pytest.approx(np.abs(last_2_s).max(), rel=1e-12)
    assert numbers["tail_max_abs_theta1"] != numbers["x2 length: tail_max_abs_theta1"]

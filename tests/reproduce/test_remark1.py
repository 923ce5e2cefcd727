"""The Remark 1 claims of ``reproduce``: verdicts computed from their runs, the 200 % runs agree with the
zero-dynamics analysis, the TORA's margin runs fall on the sides the formula alpha1/c puts them, and the
Acrobot's region is read off its sweep."""

from __future__ import annotations

import numpy as np
import pytest

from iwip_lab.studies import remark1
from sim_core.systems.tora import Tora

pytestmark = pytest.mark.integration  # a few dozen 20-30 s compiled runs


@pytest.mark.parametrize("case", remark1.CASES, ids=lambda c: c.name)
def test_each_systems_claim_follows_from_its_runs(case: remark1.Case) -> None:
    claim = remark1.system_claim(case)
    n = claim.numbers
    assert claim.key == f"r1-{case.name}"
    assert list(claim.conditions) == ["nominal", "uncertainty", "disturbance", "astw_beats_stw"]
    assert claim.conditions["nominal"].holds == n["nominal_converged"]
    assert claim.conditions["disturbance"].holds == n["disturbed_converged"]
    # the 200 % run agrees with the linearised zero dynamics on the model's sigma = 0 (no gain changes them)
    assert n["analysis_predicts_stable"] == n["uncertain_converged"]
    assert n["analysis_predicts_stable"] == (n["uncertain_zero_dynamics_max_real"] <= 1e-9)
    beats = n["disturbed_converged"] and (
        not n["stw_disturbed_converged"]
        or (n["disturbed_ise"] < n["stw_disturbed_ise"] and n["disturbed_iae"] < n["stw_disturbed_iae"])
    )
    assert claim.conditions["astw_beats_stw"].holds == beats
    held = [c.holds for c in claim.conditions.values()]
    assert claim.verdict == ("reproduced" if all(held) else "partly" if any(held) else "not reproduced")


def test_the_toras_margin_claim_matches_the_closed_form() -> None:
    """alpha1/c from the design; the 0.8 run's zero-dynamics pole in the left half-plane, the 1.2 run's in the right."""
    claim = remark1.tora_margin_claim()
    assert claim.numbers["margin_kg_m"] == pytest.approx(Tora().me_margin(), rel=1e-15)
    assert claim.numbers["pole_0_8"] < 0.0 < claim.numbers["pole_1_2"]
    assert claim.verdict == "reproduced"


def test_the_acrobots_region_is_its_sweep() -> None:
    """A 5x5 sweep: the origin converges, the fraction is the grid's mean, the claim fails unless all converge."""
    region = remark1.acrobot_region(5)
    for label, grid in region.by_limit.items():
        assert grid.shape == (5, 5) and grid[2, 2]  # the upright itself
        assert region.fraction(label) == pytest.approx(float(np.mean(grid)))
    claim = remark1.acrobot_region_claim(region)
    all_in = all(g.all() for g in region.by_limit.values())
    assert (claim.verdict == "reproduced") == all_in

"""The experiment claims over ten noise seeds: spread, counts and the fragile flag (issue 29, item 8)."""

from __future__ import annotations

import statistics

import numpy as np
import pytest

from iwip_lab.studies import claim_criteria as criteria
from iwip_lab.studies import claims_experiments as experiments
from iwip_lab.studies import claims_seeds as seeds
from iwip_lab.studies.reproduce import plan
from iwip_lab.studies.sweep import execute
from sim_core.config.readings import DEFAULT_READING
from tests.reproduce.test_claim_preconditions import results, run, settles

# the ASTW's push response per seed: larger than the STW's 0.02 rad on seeds 4, 7 and 9
ASTW_BUMP = (0.010, 0.012, 0.015, 0.030, 0.011, 0.013, 0.025, 0.014, 0.035, 0.016)
STW_BUMP = 0.02


def duel_on_seed(i: int) -> criteria.Claim:
    """check_exp2_astw_vs_stw on seed i's synthetic experiment 2."""
    exp2 = {
        "astw": run("astw", settles(0.1, bump=ASTW_BUMP[i])),
        "stw": run("stw", settles(0.1, bump=STW_BUMP)),
        "rise": run("rise", settles(0.1, bump=0.05)),
        "smc": run("smc", settles(0.1, bump=0.04)),
    }
    return experiments.check_exp2_astw_vs_stw(results(exp2=exp2))


def test_the_seed_list_is_the_labs_seed_and_nine_others_fixed() -> None:
    assert seeds.SEEDS[0] == seeds.LAB_SEED == 1 and len(set(seeds.SEEDS)) == 10
    from sim_core.config.values import REGISTRY

    assert REGISTRY["sim.seed"].default == seeds.LAB_SEED  # the seed every other run uses


def test_spread_over_seeds_keeps_the_lab_verdict_and_counts_the_seeds_that_hold() -> None:
    per_seed = [duel_on_seed(i) for i in range(10)]
    lab = per_seed[0]
    assert lab.verdict == "reproduced"
    out = seeds.with_seeds(lab, per_seed)
    assert out.verdict == "reproduced"  # the lab's seed decides the verdict
    # the bump lasts 1 s: corrected ISE = bump^2 * 1 s (the run is flat before the push)
    ise = [b * b for b in ASTW_BUMP]
    name = "ASTW corrected push ISE below STW's"
    assert out.numbers[f"seeds holds {name}"] == sum(b < STW_BUMP for b in ASTW_BUMP) == 7
    assert out.numbers["seeds push_ise_corrected astw median"] == pytest.approx(statistics.median(ise), rel=1e-6)
    assert out.numbers["seeds push_ise_corrected astw min"] == pytest.approx(min(ise), rel=1e-6)
    assert out.numbers["seeds push_ise_corrected astw max"] == pytest.approx(max(ise), rel=1e-6)
    assert out.numbers["seeds push_ise_corrected stw max"] == pytest.approx(STW_BUMP**2, rel=1e-6)
    assert out.numbers["seeds same verdict"] == 7
    assert "flips across seeds: 3 of 10 give another verdict (not reproduced x3)" in out.fragile
    # median: (0.014^2 + 0.015^2) / 2 = 2.105e-4 rad^2 s (2.10499...e-4 as integrated: "0.00021")
    assert f"{name}: 7/10 (astw 0.00021 [0.0001, 0.00123]; stw 0.0004 [0.0004, 0.0004])" in out.evidence
    assert "over 10 noise seeds (sim.seed 1-10)" in out.evidence
    # the same result on every seed: robust, no flip
    steady = seeds.with_seeds(lab, [lab] * 10)
    assert not any(f.startswith("flips across seeds") for f in steady.fragile)
    assert steady.numbers[f"seeds holds {name}"] == 10


def test_merge_touches_only_the_experiment_claims() -> None:
    other = criteria.Claim("s1-stabilises", "s", "src", "crit", "reproduced", "ev")
    per_seed = [[duel_on_seed(i)] for i in range(10)]
    merged = seeds.merge_seeds([other, per_seed[0][0]], per_seed)
    assert merged[0] is other and merged[1].numbers["seeds"] == 10
    with pytest.raises(ValueError):
        seeds.with_seeds(per_seed[0][0], [p[0] for p in per_seed[:9]])


def test_the_seed_plan_reruns_both_experiments_with_the_noise_seed_changed() -> None:
    base = plan(quick=True, reading=DEFAULT_READING)
    seeded = plan(quick=True, reading=DEFAULT_READING, seed=7, groups=seeds.SEED_GROUPS)
    assert [s.group for s in seeded] == ["exp1"] * 4 + ["exp2"] * 4
    assert all(s.config["sim.seed"] == 7 and s.label.endswith("(seed 7)") for s in seeded)
    twin = next(s for s in base if s.label == "exp1-rise")
    assert {k: v for k, v in seeded[2].config.items() if k != "sim.seed"} == twin.config
    # the seed changes the sensor noise, hence the run; the same seed gives the same run
    a, b = execute(twin), execute(seeded[2])
    assert a.log is not None and b.log is not None
    assert not np.array_equal(a.log, b.log) and a.metrics["ise"] != b.metrics["ise"]
    again = execute(seeded[2])
    assert again.log is not None and np.array_equal(again.log, b.log)

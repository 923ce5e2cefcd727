"""The 8-step tuning algorithm: steps and locks, criteria on real runs, the wizard's state,
the preset export, the automatic tuner (determinism, exp2 stabilisation) and the CLI."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from iwip_lab.cli.main import main
from sim_core import Simulation
from sim_core import metrics as metrics_mod
from sim_core.config.presets import load_preset
from sim_core.config.schema import ConfigError
from sim_core.config.values import resolve
from sim_core.engine.layout import L
from sim_core.tuning import autotune as AT
from sim_core.tuning import criteria as C
from sim_core.tuning import steps as T

A = "controller.astw."
PAPER = Path(__file__).resolve().parent / "paper_tuning_steps.md"  # the paper's 8 steps, quoted with their source
# Read off the paper's "Parameters' Tuning Algorithm": what each step sets or raises.
PAPER_UNLOCKS = {
    1: {A + "Theta", A + "Upsilon"},
    2: {A + "k1_0", A + "km"},
    3: {A + "omega1", A + "gamma1", A + "eps", A + "eta"},
    4: {A + "Theta"},
    5: {A + "omega1"},
    6: {A + "gamma1"},
    7: {A + "eps", A + "eta"},
    8: {A + "km"},
}
# The testbed scenario after steps 1-3 with Theta raised (step 4): the tries' starting point.
EXP2 = load_preset("exp2-astw").overrides
STEP3 = {**EXP2, A + "Upsilon": None, A + "km": 1.0, A + "k1_0": 2.0}
STEP3.update({A + "omega1": 1.0, A + "gamma1": 1.0, A + "eps": 1e-3, A + "eta": 1e-3})


def metrics_of(cfg: dict[str, Any], duration: float | None = None, seed: int = 0) -> dict[str, Any]:
    sim = Simulation({**cfg, "sim.seed": seed})
    sim.run(duration)
    return T.run_metrics(sim.log, sim.dt, sim.config, sim.diverged)


@pytest.fixture(scope="module")
def quick() -> AT.TuneResult:
    return AT.autotune("exp2-astw", seed=3, budget="quick")


# ---------------------------------------------------------------- the steps
def test_steps_follow_the_paper_in_order_and_unlock_what_it_names() -> None:
    assert [s.number for s in T.STEPS] == list(range(1, 9))
    assert {s.number: set(s.unlocks) for s in T.STEPS} == PAPER_UNLOCKS
    assert [s.number for s in T.STEPS if s.derived] == [8] and T.step(8).derived == (A + "k1_0",)
    paper = PAPER.read_text()
    found = dict(re.findall(r"Step (\d):\*?\*?\s+(.+?)\s*\n", paper))
    assert sorted(found) == [str(n) for n in range(1, 9)]
    for s in T.STEPS[:7]:  # verbatim, math markup included
        assert found[str(s.number)] == s.instruction_tex
    assert found["8"].endswith("until obtaining a satisfactory behavior.")  # the extraction garbles k_m there
    assert T.step(8).instruction == "Increase the value of kₘ until obtaining a satisfactory behavior."


def test_the_wizard_locks_every_tuned_key_but_the_steps_own() -> None:
    w = T.WizardState.for_preset("exp2-astw")
    for n in range(1, 9):
        assert w.current == n
        assert set(w.locked()) == set(T.TUNED_KEYS) - PAPER_UNLOCKS[n]
        other = next(iter(set(T.TUNED_KEYS) - PAPER_UNLOCKS[n] - set(T.step(n).derived)))
        with pytest.raises(ConfigError, match="locked at step"):
            w.choose({other: 1.0})
        w.next()
    assert w.current == 8 and w.back() == 7


@pytest.mark.integration  # a tuning, every try watched
def test_each_try_of_the_tuner_changes_only_its_steps_keys(monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[dict[str, Any]] = []
    real = AT.run_with_seed

    def spy(config: dict[str, Any], seed: int) -> dict[str, Any]:
        seen.append(dict(config))
        return real(config, seed)

    monkeypatch.setattr(AT, "run_with_seed", spy)
    by_step: list[tuple[int, dict[str, Any]]] = []

    def progress(p: AT.Progress) -> None:
        by_step.extend((p.step, c) for c in seen)
        seen.clear()

    r = AT.autotune("exp2-astw", budget=AT.Budget("t", 1, 2.0, 12, 1), progress=progress, compare=False)
    assert [n for n, _ in by_step] == sorted(n for n, _ in by_step)  # steps run in the paper's order
    assert {n for n, _ in by_step} == set(range(1, 9))
    for i, (n, cfg) in enumerate(by_step):
        before = r.state.config(upto=n - 1)
        changed = {k for k in cfg if cfg[k] != before[k]} - {"sim.seed"}
        allowed = PAPER_UNLOCKS[n] | set(T.step(n).derived)
        assert changed <= allowed, (n, changed)
        if n >= 4 and by_step[i - 1][0] == n:
            assert changed, n  # a searched step's tries after its first (the baseline) change something
    assert set(r.tuned) <= set(T.TUNED_KEYS)


# ---------------------------------------------------------------- criteria on real runs
def test_step1_computes_lemma1_from_the_plant() -> None:
    # By hand from _testbed.toml: I = m l^2 + M L1^2 + i1, i2 = M (r_o^2 + r_i^2)/2, m0 = m l + M L1
    inertia = 0.35 * 0.1**2 + 0.25 * 0.18**2 + 0.0012
    i2 = 0.5 * 0.25 * (0.08**2 + 0.06**2)
    m0g = (0.35 * 0.1 + 0.25 * 0.18) * 9.81
    theta, ups = i2 * inertia / (inertia + i2), i2 * m0g / (inertia + i2)
    ro = T.judge(1, resolve(EXP2), None)  # the preset's Theta = 0.795 is not Lemma 1's
    assert not ro.met and ro.values["Theta"] == pytest.approx(theta, rel=1e-12)
    assert ro.values["Upsilon"] == pytest.approx(ups, rel=1e-12) and ro.values["Theta_set"] == 0.795
    cfg = resolve(EXP2, T.prescribed_values(1, resolve(EXP2)))
    assert T.judge(1, cfg, None).met and cfg[A + "Theta"] == pytest.approx(theta, rel=1e-12)
    assert T.judge(1, resolve(EXP2, {A + "Theta": None, A + "Upsilon": None}), None).met  # null: derived


def test_steps2_and_3_read_the_configuration() -> None:
    assert T.judge(2, resolve(STEP3), None).met
    assert not T.judge(2, resolve(EXP2), None).met  # km = 17.5
    assert not T.judge(2, resolve(STEP3, {A + "k1_0": 1.0}), None).met  # k1(0) must exceed 1
    assert T.judge(3, resolve(STEP3), None).met
    not_small = T.judge(3, resolve(EXP2), None)  # omega1 = 20, gamma1 = 5, eps = 0.1506
    assert not not_small.met and "omega1 = 20" in not_small.explanation


def test_step4_is_met_only_when_the_pendulum_comes_up_and_stays() -> None:
    lemma1 = metrics_of({**STEP3, A + "Theta": None}, 10.0)  # 0.00114: far too weak, it falls
    lifted = metrics_of({**STEP3, A + "Theta": 0.1458}, 10.0)  # comes up, then falls over
    held = metrics_of({**STEP3, A + "Theta": 0.2915}, 10.0)
    assert lemma1["max_abs_theta1_before_push"] > 1.0 and lifted["min_abs_theta1_before_push"] < 0.05
    assert not T.judge(4, resolve(STEP3), lemma1).met
    ro = T.judge(4, resolve(STEP3, {A + "Theta": 0.1458}), lifted)
    assert not ro.met and "falls over" in ro.explanation
    ro = T.judge(4, resolve(STEP3, {A + "Theta": 0.2915}), held)
    assert ro.met and held["max_abs_theta1_before_push"] <= 0.2 + 1e-12


def _cost_by_hand(cfg: dict[str, Any], first: dict[str, Any]) -> float:
    """J of steps 5-7 from sim_core.metrics directly (ISE, IAE, settling in a 0.02 rad band)."""

    def parts(c: dict[str, Any]) -> tuple[float, float, float]:
        sim = Simulation({**c, "sim.seed": 0})
        sim.run()
        whole = metrics_mod.compute(sim.log, sim.dt)
        before = metrics_mod.compute(sim.log, sim.dt, (0.0, 20.0), settling_band=0.02)["settling_time"]
        after = metrics_mod.compute(sim.log, sim.dt, (20.0, 30.0), settling_band=0.02)["settling_time"]
        conv = (20.0 if before is None else before) + (10.0 if after is None else after - 20.0)
        return whole["ise"], whole["iae"], conv

    a, b = parts(cfg), parts(first)
    return sum(x / y for x, y in zip(a, b, strict=True))


def test_steps5_to_7_report_whether_raising_still_pays() -> None:
    base = {**STEP3, A + "Theta": 0.2915}
    w = T.WizardState(base=base, current=5)
    first = w.record(resolve(base), metrics_of(base), "omega1 = 1").readout
    assert first is not None and not first.met and "First try" in first.explanation
    raised = {**base, A + "omega1": 4.0}
    ro = w.record(resolve(raised), metrics_of(raised), "omega1 = 4").readout
    assert ro is not None and not ro.met and "it pays" in ro.explanation
    assert ro.values["cost"] == pytest.approx(_cost_by_hand(raised, base), rel=1e-9)
    assert ro.values["cost"] < 3 * (1 - T.MIN_IMPROVEMENT)
    assert [row["omega1"] for row in ro.values["trend"]] == [1.0, 4.0]  # the earlier try is kept
    # step 6: a raise that pays, then one that changes (almost) nothing
    w.current = 6
    base6 = {**base, A + "omega1": 4.0}
    w.record(resolve(base6), metrics_of(base6))
    for gamma1, met in ((64.0, False), (65.0, True)):
        cfg = {**base6, A + "gamma1": gamma1}
        ro = w.record(resolve(cfg), metrics_of(cfg)).readout
        assert ro is not None
        assert ro.met is met, ro.explanation
    assert ro.values["keep"] == {A + "gamma1": 64.0}
    # step 7: a raise of eps that unbalances the pendulum stops the sweep
    w.current = 7
    w.record(resolve(base), metrics_of(base))
    wild = {**base, A + "eps": 30.0}
    m = metrics_of(wild)
    ro = w.record(resolve(wild), m).readout
    assert m["tail_max_abs_theta1"] >= T.BALANCED
    assert ro is not None and ro.met and "not admissible" in ro.explanation
    assert ro.values["keep"] == {A + "eps": 1e-3, A + "eta": 1e-3}


def test_a_sweep_that_never_pays_stops_after_patience_raises_of_the_same_key() -> None:
    # Pure logic, on hand-made metrics: every try measures the same (an admissible run).
    same = {"ise": 0.01, "iae": 0.2, "convergence_time": 3.0, "chattering": 10.0, "saturated_fraction": 0.0}
    same |= {"balanced": True, "diverged": False, "tail_max_abs_theta1": 0.001}
    w = T.WizardState(base=dict(STEP3), current=7)
    cfg = resolve(STEP3)
    w.record(cfg, same)
    verdicts = []
    for k in range(1, T.PATIENCE + 1):
        ro = w.record({**cfg, A + "eps": 1e-3 * 2**k}, same).readout
        assert ro is not None
        verdicts.append(ro.met)
    assert verdicts == [False] * (T.PATIENCE - 1) + [True]
    ro = w.record({**cfg, A + "eta": 2e-3}, same).readout  # a new key: its own count starts
    assert ro is not None and not ro.met and "no raise has paid yet" in ro.explanation


@pytest.mark.integration  # the quick tuning (module fixture)
def test_step8_is_not_met_by_the_papers_gains_and_met_by_the_tuned_ones(quick: AT.TuneResult) -> None:
    sim = Simulation(EXP2)
    sim.run()
    m = T.run_metrics(sim.log, sim.dt, sim.config, sim.diverged)
    ro = T.judge(8, sim.config, m)
    saturated = float(np.mean(sim.log[:, L["saturated"]]))
    assert saturated > 0.5  # the 12 V motor is saturated most of the run
    assert not ro.met and not ro.values["checks"]["saturated_fraction"]["ok"]
    assert not ro.values["checks"]["chattering"]["ok"]
    tuned_cfg = quick.state.config()
    sim = Simulation(tuned_cfg)
    sim.run()
    assert T.judge(8, sim.config, T.run_metrics(sim.log, sim.dt, sim.config, sim.diverged)).met


@pytest.mark.integration  # a second quick tuning
# ---------------------------------------------------------------- the tuner
def test_the_tuner_is_deterministic_for_a_seed(quick: AT.TuneResult) -> None:
    again = AT.autotune("exp2-astw", seed=3, budget="quick")
    assert again.preset_toml() == quick.preset_toml()
    assert again.report_json() == quick.report_json()
    assert again.report_markdown() == quick.report_markdown()
    other = AT.autotune("exp2-astw", seed=4, budget="quick", compare=False)
    assert other.report_json() != quick.report_json()  # the seed drives the noise of every try


@pytest.mark.integration  # the quick tuning (module fixture)
def test_the_tuned_preset_loads_with_a_source_for_every_key(quick: AT.TuneResult, tmp_path: Path) -> None:
    (tmp_path / "exp2-tuned.toml").write_text(quick.preset_toml())
    p = load_preset("exp2-tuned", tmp_path)
    assert set(p.sources) == set(p.overrides) and all(s.strip() for s in p.sources.values())
    for key, value in quick.tuned.items():
        assert p.overrides[key] == value
        assert p.sources[key].startswith("tuned by the 8-step wizard, step ")
    original = load_preset("exp2-astw")
    for key in set(original.overrides) - set(quick.tuned):
        assert p.overrides[key] == original.overrides[key] and p.sources[key] == original.sources[key]


@pytest.mark.integration  # the quick tuning and 30 s runs
def test_the_tuned_preset_stabilises_the_pendulum_under_the_experiment2_push(
    quick: AT.TuneResult, tmp_path: Path
) -> None:
    (tmp_path / "exp2-tuned.toml").write_text(quick.preset_toml())
    cfg = load_preset("exp2-tuned", tmp_path).overrides
    assert cfg["push.t"] == 20.0 and cfg["sim.duration"] == 30.0
    for seed in (7, 8, 9):  # not seeds the tuner used
        sim = Simulation({**cfg, "sim.seed": seed})
        sim.run()
        t, th = sim.log[:, L["t"]], np.abs(sim.log[:, L["theta1"]])
        assert not sim.diverged and sim.t == pytest.approx(30.0)
        assert np.max(th[t >= 27.0]) < 0.05  # balanced over the last 3 s
        assert np.max(sim.log[:, L["push_force"]]) > 7.0  # the push happened
        hit = np.max(th[(t >= 20.0) & (t < 21.0)])
        assert hit > 0.05  # ... and knocked the pendulum well away from the upright
        assert np.max(th[t >= 23.0]) < min(0.5 * hit, 0.03)  # back near the upright within 3 s


@pytest.mark.integration  # the quick tuning (module fixture)
def test_the_comparison_uses_the_same_runs_for_both_gain_sets(quick: AT.TuneResult) -> None:
    c = quick.comparison
    assert c is not None and c["seeds"] == [3 + AT.COMPARE_SEED_OFFSET + i for i in range(5)]
    ises = []
    for s in c["seeds"]:
        sim = Simulation({**EXP2, "sim.seed": s})
        sim.run()
        ises.append(metrics_mod.compute(sim.log, sim.dt)["ise"])
    assert c["preset"]["median"]["ise"] == pytest.approx(float(np.median(ises)), rel=1e-12)
    assert [r["seed"] for r in c["tuned"]["runs"]] == c["seeds"]
    lower = "tuned" if c["tuned"]["median"]["ise"] < c["preset"]["median"]["ise"] else "preset"
    assert c["lower"]["ise"] == lower and "median ISE" in c["summary"]


@pytest.mark.integration  # the quick tuning (module fixture)
def test_the_report_says_what_each_step_tried_measured_and_kept(quick: AT.TuneResult) -> None:
    doc = json.loads(quick.report_json())
    assert [s["number"] for s in doc["steps"]] == list(range(1, 9))
    for s in doc["steps"]:
        assert s["tries"] and s["met_means"] and "kept" in s
        assert all(t["metrics"] is not None and t["readout"]["explanation"] for t in s["tries"])
    assert doc["tuned"][A + "Theta"] == doc["steps"][3]["kept"][A + "Theta"]
    md = quick.report_markdown()
    assert md.count("\n## Step ") == 8 and "Tuned gains vs the preset's own gains" in md


@pytest.mark.integration  # a tuning of a changed scenario
def test_overrides_tune_a_changed_scenario_and_are_exported_with_their_source(tmp_path: Path) -> None:
    r = AT.autotune("exp2-astw", seed=3, budget=AT.Budget("t", 1, 2.0, 12, 1), overrides={"push.force": 6.0})
    assert r.comparison is not None
    sim = Simulation({**EXP2, "push.force": 6.0, "sim.seed": r.comparison["seeds"][0]})
    sim.run()
    assert 5.0 < float(np.max(sim.log[:, L["push_force"]])) <= 6.0  # sampled half-sine of 6 N (preset: 8 N)
    after = metrics_mod.compute(sim.log, sim.dt, (20.0, 30.0))["ise"]
    first = r.comparison["preset"]["runs"][0]["ise_after_push"]
    assert first == pytest.approx(after, rel=1e-12)  # the comparison ran the 6 N push too
    (tmp_path / "soft.toml").write_text(r.preset_toml())
    p = load_preset("soft", tmp_path)
    assert p.overrides["push.force"] == 6.0 and "overrides" in p.sources["push.force"]


# ---------------------------------------------------------------- the wizard's state
def test_the_wizard_state_survives_json_and_exports_a_preset(tmp_path: Path) -> None:
    w = T.WizardState.for_preset("exp2-astw")
    w.choose(T.prescribed_values(1, w.config()))
    w.record(w.config(), None)
    w.next()
    w.choose({A + "k1_0": 2.0, A + "km": 1.0})
    w.next()
    w.choose(T.prescribed_values(3, w.config()))
    w.next()
    w.choose({A + "Theta": 0.2915})
    sim = Simulation(w.config())
    sim.run(8.0)
    rec = w.evaluate(sim.config, sim.log, sim.dt, sim.diverged, "Theta = 0.2915")
    assert rec.readout is not None and rec.readout.met
    text = json.dumps(w.to_json())
    back = T.WizardState.from_json(json.loads(text))
    assert back.to_json() == w.to_json() and back.config() == w.config() and back.current == 4
    assert back.history[-1].readout == rec.readout
    (tmp_path / "mine.toml").write_text(back.preset_toml("my tuning"))
    p = load_preset("mine", tmp_path)
    assert p.overrides[A + "Theta"] == 0.2915 and p.sources[A + "Theta"] == "tuned by the 8-step wizard, step 4"
    assert p.sources[A + "km"] == "tuned by the 8-step wizard, step 2"
    assert set(p.sources) == set(p.overrides)
    for _ in range(4):
        back.next()
    assert back.choose({A + "km": 4.0}) == {A + "km": 4.0, A + "k1_0": 5.0}  # k1(0) = km + step 2's margin
    with pytest.raises(ConfigError):
        T.WizardState.from_json({**w.to_json(), "chosen": {"5": {A + "omega1": -1.0}}})


@pytest.mark.integration  # a tuning through the CLI
# ---------------------------------------------------------------- the command line
def test_cli_tune_writes_the_preset_and_both_reports(
    quick: AT.TuneResult, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out, report = tmp_path / "t.toml", tmp_path / "r.md"
    args = ["--budget", "quick", "--seed", "3", "--out", str(out), "--report", str(report), "--no-compare"]
    rc = main(["tune", "--preset", "exp2-astw", "--reading", "lab-choices", *args])  # as `quick`: the preset as it is
    captured = capsys.readouterr()
    assert rc == 0 and "satisfactory" in captured.out
    assert "step 4/8" in captured.err and "step 8/8" in captured.err  # progress on stderr
    assert out.read_text() == quick.preset_toml()  # --no-compare changes only the report
    assert json.loads((tmp_path / "r.json").read_text())["satisfactory"] is True
    assert report.read_text().startswith("# 8-step tuning of the ASTW on preset `exp2-astw`")
    assert load_preset("t", tmp_path).overrides[A + "km"] == quick.tuned[A + "km"]
    assert main(["tune", "--preset", "no-such-preset"]) == 2


@pytest.mark.parametrize("key", ["ise", "iae", "chattering", "saturated_fraction", "settling_time"])
def test_step8_says_which_criterion_is_not_known_yet_instead_of_failing(key: str) -> None:
    """A live run that has just begun has metrics without a value (None): step 8's readout names
    the criterion as not known yet (the served wizard answered 500 on it)."""
    sim = Simulation({**EXP2, "sim.duration": 1.0})
    sim.run()
    m = {**T.run_metrics(sim.log, sim.dt, sim.config, sim.diverged), key: None}
    ro = T.judge(8, sim.config, m)
    assert not ro.met and not ro.values["checks"][key]["ok"]
    name = "motor's limit" if key == "saturated_fraction" else C.STEP8_NAMES[key]
    assert name in ro.explanation
    expected = "never within" if key == "settling_time" else "not known for this run yet"
    assert expected in ro.explanation

"""Readings: the files load and validate, their overrides layer between preset and user, the
default follows the README's rule, and ``uncertainty.target`` moves Delta_I, Delta_m0 between
the plant and the controller's model."""

from __future__ import annotations

import fnmatch
import json
from pathlib import Path
from typing import Any

import pytest

from iwip_lab.cli.main import main
from iwip_lab.studies.sweep import build_study
from sim_core import Simulation
from sim_core.config.presets import list_presets, load_preset, presets_dir
from sim_core.config.readings import (
    BASELINE_READING,
    COUNTING_RULES,
    DEFAULT_COUNTING,
    DEFAULT_READING,
    ReadingError,
    default_by_rule,
    inertia_of,
    invented_numbers,
    invented_per_preset,
    invents_inertia,
    load_reading,
    pick_by,
    reading_names,
    reading_overrides,
    remark7_consistent,
)
from sim_core.config.values import pack, resolve
from sim_core.engine import layout as Lo

REQUIRED = {
    "lab-choices",
    "paper-alpha1",
    "remark7-plant",
    "voltage-command",
    "astw-theta-remark7",
    "model-uncertainty",
}


def cli(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    """``iwip-lab ARGS`` in this process: its exit status (argparse's ``SystemExit`` too), stdout, stderr."""
    capsys.readouterr()
    try:
        status = main(list(args))
    except SystemExit as exc:  # argparse
        status = exc.code if isinstance(exc.code, int) else 2
    out, err = capsys.readouterr()
    return status, out, err


def test_every_reading_loads_quotes_the_paper_and_targets_real_presets() -> None:
    names = reading_names()
    assert REQUIRED <= set(names)
    presets = list_presets()
    for name in names:
        r = load_reading(name)
        assert r.name == name and r.title and '"' in r.rationale, name  # a quotation of the paper
        for rule in r.rules:
            assert any(fnmatch.fnmatchcase(p, pat) for p in presets for pat in rule.presets), (name, rule.presets)
            assert set(rule.sources) == set(rule.overrides)
        for preset in presets:  # every combination is a valid configuration
            load_preset(preset).config(reading_overrides(name, preset))
    assert all(reading_overrides(BASELINE_READING, p) == {} for p in presets)


def test_each_reading_sets_what_its_title_says() -> None:
    assert reading_overrides("paper-alpha1", "sim-s2")["controller.astw.alpha1"] == 0.4
    assert reading_overrides("paper-alpha1", "exp1-astw") == {}
    assert reading_overrides("voltage-command", "exp2-smc") == {"actuator.command": "voltage"}
    assert reading_overrides("voltage-command", "sim-s1-case1") == {}
    assert reading_overrides("astw-theta-remark7", "exp1-astw") == {"controller.astw.Theta": 0.0092}
    assert reading_overrides("model-uncertainty", "sim-s2") == {"uncertainty.target": "model"}
    # one plant of Theta = 0.0092 (Remark 7) for simulations and testbed; the plain body keeps its own
    thetas = []
    for preset in ("sim-s1-case1", "sim-s2", "exp1-astw", "exp2-stw"):
        sim = Simulation(load_preset(preset).config(reading_overrides("remark7-plant", preset)))
        thetas.append(sim.model.Theta)
        assert sim.model.Theta == pytest.approx(0.0092, rel=0.01)
    assert max(thetas) == min(thetas)
    assert reading_overrides("remark7-plant", "sim-s1-plain-body") == {}
    assert Simulation(load_preset("exp1-astw").overrides).model.Theta == pytest.approx(0.00114, rel=0.01)


def test_unknown_or_malformed_readings_are_refused_naming_file_and_key(tmp_path: Path) -> None:
    for bad in ("nope", "../presets/sim-s2", "", ".hidden"):
        with pytest.raises(ReadingError) as exc:
            load_reading(bad)
        assert exc.value.key == "reading"

    def write(name: str, text: str) -> Path:
        (tmp_path / f"{name}.toml").write_text(text)
        return tmp_path

    head = 'title = "t"\nrationale = "r \\"quote\\""\n'
    rule = '[[rules]]\npresets = ["sim-*"]\n[rules.set]\n'
    cases = {
        "badkey": (
            head + rule + '"controller.astw.alhpa1" = 0.4\n[rules.source]\n"controller.astw.alhpa1" = "x"\n',
            "controller.astw.alhpa1",
        ),
        "badval": (
            head + rule + '"controller.astw.alpha1" = "big"\n[rules.source]\n"controller.astw.alpha1" = "x"\n',
            "controller.astw.alpha1",
        ),
        "nosrc": (head + rule + '"controller.astw.alpha1" = 0.4\n', "controller.astw.alpha1"),
        "extra": (head + 'colour = "red"\n', "colour"),
        "nopat": (
            head + '[[rules]]\npresets = []\n[rules.set]\n"sim.dt" = 0.001\n[rules.source]\n"sim.dt" = "x"\n',
            "presets",
        ),
    }
    for name, (text, key) in cases.items():
        directory = write(name, f'name = "{name}"\n' + text)
        with pytest.raises(ReadingError) as exc:
            load_reading(name, directory)
        assert f"{name}.toml" in exc.value.key and key in exc.value.key, exc.value.key
    directory = write("mismatch", 'name = "other"\n' + head)
    with pytest.raises(ReadingError, match="name"):
        load_reading("mismatch", directory)


def test_the_default_reading_is_the_readmes_rule() -> None:
    assert DEFAULT_READING == default_by_rule()
    for preset in ("sim-s2", "exp1-astw"):
        assert reading_overrides(None, preset) == reading_overrides(DEFAULT_READING, preset)
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    assert f"`{DEFAULT_READING}`" in readme and "fewest invented numbers" in readme


def _synthetic_lab(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Three presets and three readings whose invented numbers are counted by hand in the test."""
    presets, readings = tmp_path / "presets", tmp_path / "readings"
    presets.mkdir()
    readings.mkdir()
    (presets / "p-a.toml").write_text(
        '[set]\n"plant.m" = 1.0\n"plant.l" = 0.1\n"sim.dt" = 0.001\n'
        '[source]\n"plant.m" = "assumption: a"\n"plant.l" = "assumption: b"\n"sim.dt" = "paper, c"\n'
    )
    (presets / "p-b.toml").write_text(
        '[set]\n"plant.m" = 1.0\n"plant.l" = 0.2\n[source]\n"plant.m" = "assumption"\n"plant.l" = "Assumption: e"\n'
    )
    (presets / "p-c.toml").write_text('[set]\n"plant.I" = 0.02\n[source]\n"plant.I" = "paper, Table 9"\n')
    head = 'title = "t"\nrationale = "r \\"q\\""\n'
    (readings / "lab-choices.toml").write_text('name = "lab-choices"\n' + head)
    (readings / "share.toml").write_text(  # p-b takes p-a's l: one pair fewer, no key fewer
        'name = "share"\n' + head + '[[rules]]\npresets = ["p-b"]\n[rules.set]\n"plant.l" = 0.1\n'
        '[rules.source]\n"plant.l" = "assumption: as p-a"\n'
    )
    (readings / "cite.toml").write_text(  # p-a's m cited: one key fewer, no pair fewer (p-b keeps m = 1.0)
        'name = "cite"\n' + head + '[[rules]]\npresets = ["p-a"]\n[rules.set]\n"plant.m" = 1.0\n'
        '[rules.source]\n"plant.m" = "paper, Remark 9"\n'
    )
    monkeypatch.setenv("IWIP_PRESETS_DIR", str(presets))
    monkeypatch.setenv("IWIP_READINGS_DIR", str(readings))
    monkeypatch.setenv("IWIP_DATA_DIR", str(tmp_path / "data"))


def test_the_two_counting_rules_count_as_counted_by_hand(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    _synthetic_lab(tmp_path, monkeypatch)
    # by hand: lab-choices invents p-a {m=1, l=0.1} and p-b {m=1, l=0.2}: pairs {m=1, l=0.1, l=0.2}
    assert [invented_numbers(n) for n in ("lab-choices", "share", "cite")] == [3, 2, 3]
    assert [invented_per_preset(n) for n in ("lab-choices", "share", "cite")] == [4, 4, 3]
    assert pick_by(COUNTING_RULES["distinct pairs"]) == "share" == default_by_rule()
    assert pick_by(COUNTING_RULES["per preset"]) == "cite"
    assert pick_by(lambda n: 0) == "lab-choices"  # a tie goes to the presets as they are
    # I = m l^2 + M L1^2 + i1 from assumptions and schema defaults; a cited plant.I is not invented
    inertia, sources = inertia_of("lab-choices", "p-a")
    assert sources["plant.m"] == "assumption: a" and sources["plant.i1"] == "schema default"
    assert inertia == pytest.approx(
        1.0 * 0.1**2 + resolve({})["plant.M"] * resolve({})["plant.L1"] ** 2 + resolve({})["plant.i1"]
    )
    assert invents_inertia("cite", "p-a") and invents_inertia("share", "p-b")
    assert inertia_of("cite", "p-c") == (0.02, {"plant.I": "paper, Table 9"}) and not invents_inertia("cite", "p-c")


@pytest.mark.integration  # every reading's study: about 1 s
def test_the_real_readings_pick_differently_under_the_two_counts() -> None:
    """The issue's finding: counting per preset picks astw-theta-remark7, distinct pairs remark7-plant."""
    per = {n: invented_per_preset(n) for n in reading_names()}
    pairs = {n: invented_numbers(n) for n in reading_names()}
    # astw-theta-remark7 cites the ASTW's Theta on every exp* preset that gave it by assumption
    exp_astw_theta = sum(
        1
        for p in list_presets(presets_dir())
        if fnmatch.fnmatchcase(p, "exp*")
        and load_preset(p).sources.get("controller.astw.Theta", "").lower().startswith("assumption")
    )
    assert per["lab-choices"] - per["astw-theta-remark7"] == exp_astw_theta > 0
    assert pick_by(COUNTING_RULES["per preset"]) == "astw-theta-remark7"
    assert pick_by(COUNTING_RULES["distinct pairs"]) == "remark7-plant" == DEFAULT_READING
    assert pairs["remark7-plant"] < min(v for n, v in pairs.items() if n != "remark7-plant")
    concepts = " ".join((Path(__file__).resolve().parents[2] / "docs" / "concepts.md").read_text().split())
    others = sorted(v for n, v in pairs.items() if n != "remark7-plant")
    assert f"`remark7-plant` ({pairs['remark7-plant']} invented numbers against {others[0]}-{others[-1]}" in concepts
    assert (
        f"`astw-theta-remark7` ({per['astw-theta-remark7']}, tied with `voltage-command`, against "
        f"{per['remark7-plant']} for `remark7-plant`)" in concepts
    ) and per["voltage-command"] == per["astw-theta-remark7"]
    # I is invented under every reading on scenario 2's plant: the paper gives only Theta
    assert all(invents_inertia(n, "sim-s2") for n in reading_names())
    assert inertia_of("remark7-plant", "sim-s2")[0] == pytest.approx(0.0212, rel=0.01)


def test_uncertainty_target_moves_the_error_between_plant_and_model() -> None:
    base = load_preset("sim-s2").overrides  # 200 % on I and m0
    physical = resolve(base)
    # independent: I = m l^2 + M L1^2 + i1, m0 = m l + M L1, i2 = M (r_o^2 + r_i^2)/2
    inertia = (
        physical["plant.m"] * physical["plant.l"] ** 2
        + physical["plant.M"] * physical["plant.L1"] ** 2
        + physical["plant.i1"]
    )
    m0 = physical["plant.m"] * physical["plant.l"] + physical["plant.M"] * physical["plant.L1"]
    i2 = 0.5 * physical["plant.M"] * (physical["plant.wheel_r_outer"] ** 2 + physical["plant.wheel_r_inner"] ** 2)
    on_plant = Simulation({**base, "uncertainty.target": "plant"})
    on_model = Simulation({**base, "uncertainty.target": "model"})
    assert on_plant.plant.I == pytest.approx(3 * inertia) and on_plant.plant.m0 == pytest.approx(3 * m0)
    assert on_plant.model.I == pytest.approx(inertia) and on_plant.model.m0 == pytest.approx(m0)
    assert on_model.plant.I == pytest.approx(inertia) and on_model.plant.m0 == pytest.approx(m0)
    assert on_model.model.I == pytest.approx(3 * inertia) and on_model.model.m0 == pytest.approx(3 * m0)
    assert on_model.plant.i2 == on_model.model.i2 == pytest.approx(i2)
    # what the kernel gets: the plant's I in the dynamics, the model's in the controller (Theta of Lemma 1)
    p = pack(on_model.config)
    assert p[Lo.P_I] == pytest.approx(inertia) and p[Lo.P_MI] == pytest.approx(3 * inertia)
    assert p[Lo.P_THETA] == pytest.approx(i2 * 3 * inertia / (3 * inertia + i2))
    assert Simulation(load_preset("sim-s2").overrides).plant.I == on_plant.plant.I  # the default target: plant


def test_cli_layers_preset_then_reading_then_set(capsys: pytest.CaptureFixture[str]) -> None:
    def cfg(*args: str) -> dict[str, Any]:
        status, out, err = cli(capsys, "simulate", "--preset", "sim-s1-case1", "--print-config", *args)
        assert status == 0, err
        return dict(json.loads(out))

    doc = cfg("--reading", "paper-alpha1")
    assert doc["reading"] == "paper-alpha1" and doc["config"]["controller.astw.alpha1"] == 0.4
    assert cfg("--reading", "lab-choices")["config"]["controller.astw.alpha1"] == 0.05
    user = cfg("--reading", "paper-alpha1", "--set", "controller.astw.alpha1=0.2")
    assert user["config"]["controller.astw.alpha1"] == 0.2
    assert cfg()["reading"] == DEFAULT_READING
    status, _, err = cli(capsys, "simulate", "--preset", "sim-s2", "--reading", "nope", "--duration", "0.1")
    assert status == 2 and "reading" in err and "nope" in err
    status, out, _ = cli(capsys, "readings", "--json")
    items = json.loads(out)
    assert status == 0
    assert [i["name"] for i in items] == reading_names()
    assert [i["name"] for i in items if i["default"]] == [DEFAULT_READING]


def test_sweep_applies_the_reading_under_the_fixed_values() -> None:
    specs = build_study("sim-s2", [{}], fixed={"sim.duration": 1.0}, reading="model-uncertainty")
    assert specs[0].config["uncertainty.target"] == "model" and specs[0].reading == "model-uncertainty"
    specs = build_study("sim-s2", [{}], fixed={"uncertainty.target": "plant"}, reading="model-uncertainty")
    assert specs[0].config["uncertainty.target"] == "plant"
    with pytest.raises(ReadingError):
        build_study("sim-s2", [{}], reading="nope")


@pytest.mark.integration  # every reading's study: about 1 s
def test_a_users_imported_presets_never_move_the_counts_or_the_default(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The rule counts the shipped presets: an import full of assumptions changes nothing."""
    before = {n: (invented_numbers(n), invented_per_preset(n), remark7_consistent(n)) for n in reading_names()}
    folder = tmp_path / "presets"
    folder.mkdir()
    text = (presets_dir() / "sim-s2.toml").read_text()
    for i in range(3):
        (folder / f"exp-mine-{i}.toml").write_text(text)  # matches the readings' exp* rules, too
    monkeypatch.setenv("IWIP_DATA_DIR", str(tmp_path))
    assert "exp-mine-0" in list_presets()  # the user's presets are listed ...
    after = {n: (invented_numbers(n), invented_per_preset(n), remark7_consistent(n)) for n in reading_names()}
    assert after == before  # ... but not counted
    assert pick_by(COUNTING_RULES[DEFAULT_COUNTING]) == DEFAULT_READING

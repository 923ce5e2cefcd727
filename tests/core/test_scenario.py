"""The one layering rule (sim_core.config.scenario): its order, and every entry point using it.

The presets are a copy of the lab's in a temporary folder (``IWIP_PRESETS_DIR``) where the
simulation presets' ``[gains.stw]`` table differs from the schema's defaults, plus a preset
``sim-layering`` whose own controller is the STW and whose ``[gains.astw]`` table differs
from both its ``set`` and the schema. An entry point that skips the gains step (the sweep,
the tuner before the rule was shared) then runs another configuration than the lab.
"""

from __future__ import annotations

import csv
import json
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from iwip_lab.cli.main import main
from iwip_lab.studies import reproduce, sweep
from server.app import create_app
from server.sessions import scenario as server_scenario
from server.settings import Settings
from sim_core.config import scenario as core
from sim_core.config.presets import PresetError, load_preset
from sim_core.config.readings import DEFAULT_READING
from sim_core.config.values import REGISTRY, resolve, to_json
from sim_core.tuning import autotune as AT
from sim_core.tuning import steps as T

REPO_PRESETS = Path(__file__).resolve().parents[2] / "presets"
STW_TABLE = {"controller.stw.k1": 150.0, "controller.stw.k2": 3.1}  # the schema's: 195, 2.43
ASTW_TABLE = {"controller.astw.k1_0": 40.0, "controller.astw.omega1": 80.0}  # the preset's set: 50, 105

LAYERING_PRESET = """
title = "Layering test"
description = "The STW's preset with another ASTW gains table (tests/core/test_scenario.py)."
extends = "_sim-astw"
[set]
"controller.name" = "stw"
[source]
"controller.name" = "assumption: a test preset"
[gains.astw]
set = { "controller.astw.k1_0" = 40.0, "controller.astw.omega1" = 80.0 }
[gains.astw.source]
"controller.astw.k1_0" = "assumption: a test table"
"controller.astw.omega1" = "assumption: a test table"
[[variants]]
label = "k1_0 = 20"
set = { "controller.astw.k1_0" = 20.0 }
source = "assumption: a test variant"
"""

LAYERING_READING = """
name = "layering-test"
title = "A reading for the layering test"
rationale = "assumption: sets the key every other layer sets"
[[rules]]
presets = ["sim-layering"]
[rules.set]
"controller.astw.k1_0" = 30.0
[rules.source]
"controller.astw.k1_0" = "assumption: a test reading"
"""


@pytest.fixture
def presets(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    """The lab's presets and readings, the simulations' STW table changed, ``sim-layering`` added."""
    folder = tmp_path / "presets"
    shutil.copytree(REPO_PRESETS, folder)
    base = folder / "_sim-astw.toml"
    text = base.read_text()
    old = '"controller.stw.k1" = 195.0, "controller.stw.k2" = 2.43'
    assert old in text  # the table this test changes
    base.write_text(text.replace(old, '"controller.stw.k1" = 150.0, "controller.stw.k2" = 3.1'))
    (folder / "sim-layering.toml").write_text(LAYERING_PRESET)
    (folder / "readings" / "layering-test.toml").write_text(LAYERING_READING)
    monkeypatch.setenv("IWIP_PRESETS_DIR", str(folder))
    monkeypatch.delenv("IWIP_READINGS_DIR", raising=False)
    server_scenario.clear_cache()
    yield folder
    server_scenario.clear_cache()


def test_the_tables_differ_from_the_schema_defaults(presets: Path) -> None:
    for key, value in {**STW_TABLE, **ASTW_TABLE}.items():
        assert REGISTRY.spec(key).default != value, key


def test_each_layer_overrides_the_ones_before_it(presets: Path) -> None:
    key = "controller.astw.k1_0"

    def value(**kw: Any) -> float:
        return float(core.scenario_config("sim-layering", **kw)[key])

    assert value(reading="lab-choices") == 50.0  # the preset's set (from _sim-astw); its own law is the STW
    assert value(controller="astw", reading="lab-choices") == 40.0  # then the [gains.astw] table
    assert value(controller="astw", reading="layering-test") == 30.0  # then the reading
    assert value(controller="astw", reading="layering-test", variant=0) == 20.0  # then the variant
    assert value(controller="astw", reading="layering-test", variant=0, overrides={key: 10.0}) == 10.0
    assert value(reading="layering-test", variant=0) == 20.0  # without a switch: no gains table
    cfg = core.scenario_config("sim-layering", controller="astw", reading="lab-choices")
    assert cfg["controller.name"] == "astw" and cfg["controller.astw.omega1"] == 80.0
    assert core.scenario_config("sim-layering", reading="lab-choices")["controller.astw.omega1"] == 105.0
    with pytest.raises(PresetError, match="1 variants"):
        core.scenario_config("sim-layering", variant=1)


def _server(preset: str, controller: str, seconds: float) -> tuple[dict[str, Any], dict[str, Any]]:
    """The configuration of a session the server creates (POST /api/sessions), and the
    metrics of ``POST /api/compare`` running ``controller`` on the preset for ``seconds`` s."""
    settings = Settings(default_autostart=False, allowed_hosts=["testserver"], default_session=False)
    with TestClient(create_app(settings)) as client:
        body = {"preset": preset, "controller": controller, "reading": DEFAULT_READING}
        made = client.post("/api/sessions", json=body)
        assert made.status_code == 201, made.text
        config: dict[str, Any] = client.get(f"/api/sessions/{made.json()['id']}").json()["config"]
        asked = {"preset": preset, "controllers": [controller], "duration": seconds, "reading": DEFAULT_READING}
        compared = client.post("/api/compare", json={**asked, "params": {"sim.duration": seconds}})
        assert compared.status_code == 200, compared.text
        return config, compared.json()["runs"][0]["metrics"]


def _simulate(capsys: pytest.CaptureFixture[str], *args: str) -> dict[str, Any]:
    """The JSON ``iwip-lab simulate ARGS`` prints."""
    assert main(["simulate", "--reading", DEFAULT_READING, *args]) == 0
    doc: dict[str, Any] = json.loads(capsys.readouterr().out)
    return doc


@pytest.mark.integration  # the lab's app and its pool
@pytest.mark.parametrize(("preset", "controller"), [("sim-s1-case1", "stw"), ("sim-layering", "astw")])
def test_the_server_simulate_sweep_compare_and_tuner_run_the_same_scenario(
    presets: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], preset: str, controller: str
) -> None:
    lab, compared = _server(preset, controller, 0.3)
    table = STW_TABLE if controller == "stw" else ASTW_TABLE
    assert {k: lab[k] for k in table} == table  # the session loads the preset's gains table

    flags = ["--preset", preset, "--controller", controller]
    assert _simulate(capsys, *flags, "--print-config")["config"] == lab

    (spec,) = sweep.build_study(preset, [], [controller], reading=DEFAULT_READING)
    assert to_json(resolve(spec.config)) == lab
    # a one-run `iwip-lab sweep` measures what `simulate` measures on the lab's configuration
    short = ["--set", "sim.duration=0.3"]
    out = tmp_path / "sweep"
    argv = ["sweep", *flags, "--reading", DEFAULT_READING, *short, "--workers", "1", "--no-plots", "--out", str(out)]
    assert main(argv) == 0
    capsys.readouterr()
    with open(out / "runs.csv", newline="") as fh:
        (row,) = list(csv.DictReader(fh))
    (tmp_path / "lab.json").write_text(json.dumps({"preset": preset, "reading": DEFAULT_READING, "config": lab}))
    alone = _simulate_config(capsys, tmp_path / "lab.json", short)
    for key, value in alone["metrics"].items():
        assert row[key] == sweep.csv_cell(value), key
    assert compared == alone["metrics"]  # the comparison runs the same scenario

    if controller == "astw":  # the tuner tunes the ASTW: it starts from the lab's scenario
        start = T.WizardState.for_preset(preset, reading=DEFAULT_READING).config()
        assert to_json(start) == lab


def _simulate_config(capsys: pytest.CaptureFixture[str], path: Path, extra: list[str]) -> dict[str, Any]:
    assert main(["simulate", "--config", str(path), *extra, "--json"]) == 0
    doc: dict[str, Any] = json.loads(capsys.readouterr().out)
    return doc


def test_the_tuner_starts_from_the_walks_scenario_with_its_overrides(presets: Path) -> None:
    state = AT.start_state("sim-layering", DEFAULT_READING, {"push.force": 6.0})
    lab = core.scenario_config("sim-layering", controller="astw", reading=DEFAULT_READING)
    assert resolve(state.base) == {**lab, "push.force": 6.0}
    assert state.sources["controller.astw.omega1"] == "assumption: a test table"
    assert state.sources["push.force"].startswith("set for this tuning run")


def test_every_run_of_reproduce_is_simulates_scenario(presets: Path, capsys: pytest.CaptureFixture[str]) -> None:
    specs = reproduce.plan(reading=DEFAULT_READING)
    assert specs
    for spec in specs:
        assert spec.preset is not None and spec.reading == DEFAULT_READING
        args = ["--preset", spec.preset]
        variants = [v.label for v in load_preset(spec.preset).variants]
        label = spec.label.removeprefix(f"{spec.preset}: ")
        if label in variants:
            args += ["--variant", str(variants.index(label))]
        for key, value in spec.values.items():  # the run's own values (ideal sensors, dt, length, plant)
            args += ["--set", f"{key}={value if isinstance(value, str) else repr(value)}"]
        expected = _simulate(capsys, *args, "--print-config")["config"]
        assert to_json(resolve(spec.config)) == expected, spec.label

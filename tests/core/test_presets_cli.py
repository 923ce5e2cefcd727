"""Presets (every number has a source), the CLI and its errors, the schema meta-tests."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest

from iwip_lab.cli.main import main
from sim_core import CONTROLLERS, REGISTRY
from sim_core.config.presets import PresetError, list_presets, load_preset
from sim_core.engine.simulation import Simulation
from sim_core.io.logcsv import column_names

PAPER_PRESETS = {
    "sim-s1-case1",
    "sim-s1-case2",
    "sim-s2",
    "sim-s3-astw",
    "sim-s3-stw",
    "exp1-astw",
    "exp1-stw",
    "exp1-smc",
    "exp1-rise",
    "exp2-astw",
    "exp2-stw",
    "exp2-smc",
    "exp2-rise",
}


def test_every_paper_preset_exists_and_loads_with_sources() -> None:
    names = set(list_presets())
    assert PAPER_PRESETS <= names
    for name in names:
        p = load_preset(name)
        assert set(p.sources) == set(p.overrides)
        assert all(s.strip() for s in p.sources.values())


def test_simulation_and_testbed_presets_follow_the_paper() -> None:
    for name in list_presets():
        p = load_preset(name)
        sim = Simulation(p.overrides)
        if name.startswith("sim-"):
            assert sim.model.Theta == pytest.approx(0.0092, rel=0.01), name
            assert not sim.config["actuator.motor"] and sim.config["sensors.mode"] == "ideal"
            assert math.isinf(sim.config["actuator.tau_max"])
        if name.startswith("exp"):
            assert sim.config["actuator.motor"] and sim.config["actuator.v_supply"] == 12.0
            assert sim.config["sensors.mode"] == "testbed" and sim.dt == 0.006
    assert load_preset("exp2-astw").overrides["push.t"] == 20.0
    astw = load_preset("exp1-astw").overrides
    assert (astw["controller.astw.alpha1"], astw["controller.astw.km"], astw["controller.astw.mu"]) == (
        0.4,
        17.5,
        0.3382,
    )
    case2 = {v.label.split(" ")[0]: v.overrides for v in load_preset("sim-s1-case2").variants}
    assert case2["mu=5,"]["controller.astw.mu"] == 5.0


def test_preset_without_a_source_is_refused(tmp_path: Path) -> None:
    (tmp_path / "bad.toml").write_text('title = "x"\n[set]\n"plant.g" = 9.0\n')
    with pytest.raises(PresetError, match=r"plant\.g.*no source"):
        load_preset("bad", tmp_path)
    (tmp_path / "bad2.toml").write_text('[set]\n"plant.g" = -1.0\n[source]\n"plant.g" = "x"\n')
    with pytest.raises(PresetError, match=r"plant\.g"):
        load_preset("bad2", tmp_path)


def test_cli_simulate_json_and_csv(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run.csv"
    assert (
        main(
            [
                "simulate",
                "--preset",
                "exp1-stw",
                "--duration",
                "1.2",
                "--set",
                "controller.stw.k1=2.0",
                "--out",
                str(out),
                "--json",
            ]
        )
        == 0
    )
    doc = json.loads(capsys.readouterr().out)
    assert doc["status"] == "ok" and doc["steps"] == 200
    lines = out.read_text().splitlines()
    header = column_names(lines[0])
    assert lines[0].startswith("t [s],theta1 [rad],")  # the units, for a spreadsheet
    assert header[:11] == ["t", "theta1", "theta1_dot", "theta2", "theta2_dot", "tau", "u", "sigma", "k1", "k2", "w"]
    assert "disturbance" in header and "theta1_meas" in header
    assert len(lines) == 201
    assert float(lines[1].split(",")[0]) == 0.0 and float(lines[2].split(",")[0]) == pytest.approx(0.006)
    assert float(lines[1].split(",")[header.index("k1")]) == 2.0


def test_cli_print_config_round_trips(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--preset", "exp2-rise", "--set", "plant.i2=0.002", "--print-config"]) == 0
    cfg = json.loads(capsys.readouterr().out)
    for key in (
        "plant.I",
        "plant.i2",
        "plant.m0",
        "plant.g",
        "init.theta1",
        "init.theta1_dot",
        "init.theta2_dot",
        "sim.dt",
        "sim.substeps",
        "sensors.mode",
        "actuator.tau_max",
        "controller.astw.k1_0",
        "controller.stw.k2",
    ):
        assert key in cfg["config"]
    assert cfg["config"]["plant.i2"] == 0.002
    path = tmp_path / "cfg.json"
    path.write_text(json.dumps(cfg))
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    assert main(["simulate", "--config", str(path), "--duration", "2", "--out", str(a)]) == 0
    assert (
        main(["simulate", "--preset", "exp2-rise", "--set", "plant.i2=0.002", "--duration", "2", "--out", str(b)]) == 0
    )
    assert a.read_bytes() == b.read_bytes()


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--set", "plant.nope=1"], "plant.nope"),
        (["--set", "plant.I=abc"], "plant.I"),
        (["--set", "controller.astw.mu=-1"], "controller.astw.mu"),
        (["--set", "sim.dt=nan"], "sim.dt"),
        (["--preset", "no-such"], "no-such"),
        (["--set", "plant.g"], "plant.g"),
    ],
)
def test_cli_bad_input_exits_2_naming_the_key(args: list[str], needle: str, capsys: pytest.CaptureFixture[str]) -> None:
    """In this process (tests/core/test_cli_bad_input.py runs the CLI as a process too)."""
    status: str | int | None
    try:
        status = main(["simulate", *args])
    except SystemExit as exc:  # argparse
        status = exc.code
    err = capsys.readouterr().err
    assert status == 2
    assert needle in err and err.startswith("error:")


def test_cli_reports_divergence(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--controller", "none", "--set", "sim.theta1_limit=2", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["status"] == "diverged" and doc["message"].startswith("diverged at t = ")


def test_every_parameter_is_documented() -> None:
    # Meta-test, after python-control's: every key has a description; numbers a unit and bounds.
    for spec in REGISTRY.specs.values():
        assert spec.description.strip(), spec.key
        if spec.kind == "float":
            assert spec.unit, spec.key
            assert spec.minimum is not None and spec.maximum is not None, spec.key
        if spec.kind == "choice":
            assert spec.default in spec.choices
    for info in CONTROLLERS.values():
        for spec in info.specs:
            assert spec.key.startswith(f"controller.{info.name}.")
            assert spec.symbol or spec.kind == "bool", spec.key
    astw_steps = {s.key.split(".")[-1]: s.tuning_steps for s in CONTROLLERS["astw"].specs}
    assert 5 in astw_steps["omega1"] and 6 in astw_steps["gamma1"] and 7 in astw_steps["eps"] and 8 in astw_steps["km"]


def test_every_public_function_has_a_docstring() -> None:
    import importlib
    import inspect
    import pkgutil

    import sim_core

    for info in pkgutil.walk_packages(sim_core.__path__, "sim_core."):  # every module, whatever ran before
        if ".preset_files" not in info.name:
            importlib.import_module(info.name)
    modules = [m for name, m in sys.modules.items() if name.startswith("sim_core") and m is not None]
    assert sim_core in modules
    for mod in modules:
        for name, obj in vars(mod).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != mod.__name__:
                continue
            if inspect.isfunction(obj) or inspect.isclass(obj) or hasattr(obj, "py_func"):
                assert (getattr(obj, "__doc__", None) or "").strip(), f"{mod.__name__}.{name}"

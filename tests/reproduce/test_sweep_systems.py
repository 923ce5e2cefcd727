"""``iwip-lab sweep`` on the TORA and the Acrobot (issue 27): a Monte Carlo of the model's error
runs through the batch path with every run's metrics equal to a direct run's."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from iwip_lab.cli.main import main
from iwip_lab.studies.sweep import METRIC_KEYS
from sim_core import Simulation
from sim_core import metrics as metrics_mod
from sim_core.config.presets import load_preset

CASES = {"tora-rtac": "tora.e", "acrobot-spong": "acrobot.m1"}


@pytest.mark.parametrize("preset", sorted(CASES))
def test_monte_carlo_on_each_system_equals_direct_runs(tmp_path: Path, preset: str) -> None:
    key = CASES[preset]
    args = ["sweep", "--preset", preset, "--monte-carlo", "40", "--uniform", "uncertainty.dparam=-40,40"]
    args += ["--set", f"uncertainty.param={key}", "--set", "uncertainty.target=model", "--set", "sim.duration=3"]
    assert main([*args, "--workers", "1", "--no-plots", "--quiet", "--out", str(tmp_path)]) == 0
    with open(tmp_path / "runs.csv", newline="") as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == 40
    values = [float(r["uncertainty.dparam"]) for r in table]
    assert min(values) >= -40.0 and max(values) <= 40.0 and len(set(values)) == 40
    base = load_preset(preset).overrides
    for r in table[::13]:
        sim = Simulation(
            {
                **base,
                "sim.duration": 3.0,
                "uncertainty.param": key,
                "uncertainty.target": "model",
                "uncertainty.dparam": float(r["uncertainty.dparam"]),
            }
        )
        sim.run()
        ref = metrics_mod.compute(sim.log, sim.dt)
        for metric in METRIC_KEYS:
            cell = r[metric]
            assert (None if cell == "" else float(cell)) == ref[metric], (metric, r)

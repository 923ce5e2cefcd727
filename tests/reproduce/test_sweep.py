"""``iwip-lab sweep``: grids and Monte Carlo, exact metrics, determinism, Dask = local, bad input."""

from __future__ import annotations

import csv
import itertools
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import matplotlib.image
import pytest

from iwip_lab.cli.main import main
from iwip_lab.studies.sweep import METRIC_KEYS
from sim_core import Simulation
from sim_core import metrics as metrics_mod
from sim_core.config.presets import load_preset

GRID = [
    "--preset",
    "exp2-astw",
    "--controller",
    "stw,astw",
    "--grid",
    "push.force=0,8",
    "--grid",
    "push.height=0.2,0.3",
    "--set",
    "sim.duration=21",
    "--reading",
    "lab-choices",  # the presets as they are: compared below with runs of the preset's own overrides
]
MONTE_CARLO = [
    "--preset",
    "sim-s2",
    "--controller",
    "astw,stw",
    "--monte-carlo",
    "5",
    "--uniform",
    "uncertainty.dI=0,100",
    "--uniform",
    "uncertainty.dm0=0,100",
    "--set",
    "sim.duration=3",
    "--reading",
    "lab-choices",
]


def sweep(out: Path, *args: str) -> int:
    return main(["sweep", *args, "--out", str(out)])


def rows(path: Path) -> list[dict[str, str]]:
    with open(path / "runs.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def num(cell: str) -> float | None:
    return None if cell == "" else float(cell)


def test_grid_runs_each_point_for_each_controller_with_the_metrics_of_a_direct_run(tmp_path: Path) -> None:
    assert sweep(tmp_path, *GRID, "--workers", "1", "--no-plots") == 0
    table = rows(tmp_path)
    header = list(table[0])
    assert header[:5] == ["run", "push.force", "push.height", "controller", "status"]
    assert set(METRIC_KEYS) <= set(header) and "success" in header
    points = list(itertools.product((0.0, 8.0), (0.2, 0.3), ("stw", "astw")))
    assert [(float(r["push.force"]), float(r["push.height"]), r["controller"]) for r in table] == points
    base = load_preset("exp2-astw").overrides
    for r, (force, height, ctrl) in zip(table, points, strict=True):
        sim = Simulation(
            {**base, "sim.duration": 21.0, "push.force": force, "push.height": height, "controller.name": ctrl}
        )
        sim.run()
        ref = metrics_mod.compute(sim.log, sim.dt)
        for key in METRIC_KEYS:
            assert num(r[key]) == ref[key], (key, r)  # exact: floats written as their shortest repr
        tail = max(abs(x) for x in sim.log[-round(2.0 / sim.dt) :, 1])
        assert r["status"] == ("diverged" if sim.diverged else "ok")
        assert r["success"] == str(int(not sim.diverged and tail < 0.05))
    # the push is felt: with force 8 N the ISE is larger than without
    ise = {(float(r["push.force"]), float(r["push.height"]), r["controller"]): float(r["ise"]) for r in table}
    assert all(ise[(8.0, h, c)] > ise[(0.0, h, c)] for h in (0.2, 0.3) for c in ("stw", "astw"))


@pytest.mark.integration  # a process pool
def test_pool_and_serial_runs_write_identical_tables(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert sweep(tmp_path / "pool", *GRID, "--workers", "2", "--no-plots") == 0
    err = capsys.readouterr().err
    assert not [ln for ln in err.splitlines() if "run/s" in ln]  # stderr is not a terminal: no bar
    assert sweep(tmp_path / "serial", *GRID, "--workers", "1", "--no-plots") == 0
    assert (tmp_path / "pool" / "runs.csv").read_bytes() == (tmp_path / "serial" / "runs.csv").read_bytes()


def test_monte_carlo_is_reproducible_within_bounds_and_shared_by_the_controllers(tmp_path: Path) -> None:
    assert sweep(tmp_path / "a", *MONTE_CARLO, "--seed", "7", "--workers", "1", "--no-plots") == 0
    assert sweep(tmp_path / "b", *MONTE_CARLO, "--seed", "7", "--workers", "1", "--no-plots") == 0
    assert sweep(tmp_path / "c", *MONTE_CARLO, "--seed", "8", "--workers", "1", "--no-plots") == 0
    assert (tmp_path / "a" / "runs.csv").read_bytes() == (tmp_path / "b" / "runs.csv").read_bytes()
    a, c = rows(tmp_path / "a"), rows(tmp_path / "c")
    assert len(a) == 10 and [r["controller"] for r in a] == ["astw", "stw"] * 5
    draws = [(float(r["uncertainty.dI"]), float(r["uncertainty.dm0"])) for r in a]
    assert draws[0::2] == draws[1::2]  # the same point for both controllers
    assert len(set(draws)) == 5 and all(0.0 <= x <= 100.0 for d in draws for x in d)
    assert {(r["uncertainty.dI"], r["uncertainty.dm0"]) for r in c}.isdisjoint(
        {(r["uncertainty.dI"], r["uncertainty.dm0"]) for r in a}
    )
    # the sampled uncertainty reaches the plant: I of the simulated plant is (1 + dI/100) I_model
    first = a[0]
    sim = Simulation({**load_preset("sim-s2").overrides, "uncertainty.dI": float(first["uncertainty.dI"])})
    assert sim.plant.I == pytest.approx(sim.model.I * (1.0 + float(first["uncertainty.dI"]) / 100.0))


@pytest.mark.integration  # a dask cluster
def test_dask_run_equals_the_local_run(tmp_path: Path) -> None:
    import distributed  # the dev extra installs it: a missing install fails here, not skips

    assert sweep(tmp_path / "local", *MONTE_CARLO, "--workers", "2", "--no-plots") == 0
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        assert sweep(tmp_path / "dask", *MONTE_CARLO, "--scheduler", cluster.scheduler_address, "--no-plots") == 0
    local, dask = (tmp_path / "local" / "runs.csv").read_bytes(), (tmp_path / "dask" / "runs.csv").read_bytes()
    assert local == dask and len(local.splitlines()) == 11


@pytest.mark.parametrize(
    ("args", "key"),
    [
        (["--grid", "bogus.key=1,2"], "bogus.key"),
        (["--grid", "controller.astw.mu=abc"], "controller.astw.mu"),
        (["--grid", "controller.astw.mu=-1"], "controller.astw.mu"),
        (["--grid", "sim.dt=nan"], "sim.dt"),
        (["--grid", "controller.astw.mu"], "--grid"),
        (["--grid", "plant.wheel_r_inner=0.5"], "plant.wheel_r_inner"),
        (["--monte-carlo", "3", "--uniform", "sensors.mode=0,1"], "sensors.mode"),
        (["--monte-carlo", "3", "--uniform", "uncertainty.dI=50,10"], "uncertainty.dI"),
        (["--monte-carlo", "3", "--uniform", "uncertainty.dI=-500,10"], "uncertainty.dI"),
        (["--monte-carlo", "3"], "--monte-carlo"),
        (["--uniform", "uncertainty.dI=0,1"], "--uniform"),
        (["--grid", "uncertainty.dI=1", "--monte-carlo", "2", "--uniform", "uncertainty.dm0=0,1"], "--grid"),
        (["--controller", "stw,foo"], "controller.name"),
        (["--set", "nope=1"], "nope"),
    ],
)
def test_bad_input_exits_2_naming_the_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], key: str
) -> None:
    assert sweep(tmp_path, "--preset", "sim-s2", *args) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {key}:"), err
    assert not (tmp_path / "runs.csv").exists()


@pytest.mark.integration  # the CLI in a subprocess
def test_the_command_exits_2_on_bad_input(tmp_path: Path) -> None:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "iwip_lab.cli.main",
            "sweep",
            "--preset",
            "sim-s2",
            "--grid",
            "uncertainty.dI=abc",
            "--out",
            "x",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and "uncertainty.dI" in proc.stderr
    assert not (tmp_path / "x").exists()


@pytest.mark.integration  # about 1 s of runs and plots
def test_summary_plots_and_study_description(tmp_path: Path) -> None:
    args = [
        "--preset",
        "sim-s2",
        "--controller",
        "astw,stw",
        "--grid",
        "uncertainty.dI=0,100",
        "--set",
        "sim.duration=3",
    ]
    assert sweep(tmp_path, *args, "--workers", "1") == 0
    for name in ("success_rate.png", "ise_distribution.png", "ise_vs_uncertainty.dI.png"):
        img = matplotlib.image.imread(tmp_path / name)
        assert img.shape[0] > 100 and img[..., :3].std() > 0.02, name
    import json

    study: dict[str, Any] = json.loads((tmp_path / "study.json").read_text())
    assert study["mode"] == "grid" and study["grid"] == {"uncertainty.dI": [0.0, 100.0]} and study["runs"] == 4
    assert study["controllers"] == ["astw", "stw"] and not math.isnan(float(rows(tmp_path)[0]["ise"]))

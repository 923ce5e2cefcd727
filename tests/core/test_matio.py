"""MATLAB export: a run's .mat and a sweep's runs.mat load back with scipy and equal the CSV."""

from __future__ import annotations

import csv
import re
from pathlib import Path

import numpy as np
import pytest
import scipy.io

from iwip_lab.cli.main import main
from sim_core import COLUMNS, Simulation
from sim_core.config.presets import load_preset
from sim_core.io.logcsv import FLOAT_FORMAT, Q_ALIASES, column_names
from sim_core.io.matio import matlab_name

IDENT = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,62}$")


def load(path: Path) -> dict:
    return scipy.io.loadmat(str(path), simplify_cells=True)


def read_csv(path: Path) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="") as fh:
        table = list(csv.reader(fh))
    return table[0], table[1:]


@pytest.mark.parametrize("preset", ["sim-s1-case1", "exp2-stw"])  # no motor (voltage NaN); motor, noise, push
def test_run_mat_equals_the_csv_and_the_log(tmp_path: Path, preset: str) -> None:
    duration = "21" if preset.startswith("exp2") else "1.5"
    csv_path, mat_path = tmp_path / "run.csv", tmp_path / "run.mat"
    assert (
        main(
            [
                *(
                    "simulate",
                    "--preset",
                    preset,
                    "--reading",
                    "lab-choices",
                    "--duration",
                    duration,
                ),  # the preset as is
                *("--out", str(csv_path), "--mat", str(mat_path)),
            ]
        )
        == 0
    )
    mat = load(mat_path)
    header, body = read_csv(csv_path)
    header = column_names(",".join(header))  # the log's names, without the header's units
    assert list(mat["columns"]) == header == [*COLUMNS, *Q_ALIASES]  # the IWIP's, then the Class-I names
    assert list(mat["variables"]) == header  # every column name is already a MATLAB identifier
    sim = Simulation({**load_preset(preset).overrides, "sim.duration": float(duration)})
    sim.run()
    for j, name in enumerate(header):
        col = mat[name]
        assert col.shape == (len(body),) and col.dtype == np.float64
        assert [FLOAT_FORMAT % v for v in col] == [row[j] for row in body], name  # the CSV's printed precision
        source = COLUMNS.index(Q_ALIASES.get(name, name))
        assert np.array_equal(col, sim.log[:, source], equal_nan=True), name  # exact against the in-memory log
    assert mat["meta"]["preset"] == preset
    assert mat["meta"]["controller"] == load_preset(preset).overrides["controller.name"]
    assert mat["meta"]["dt"] == sim.dt
    if preset == "sim-s1-case1":
        assert np.all(np.isnan(mat["voltage"]))
    else:
        assert np.nanmax(np.abs(mat["voltage"])) <= 12.0 and np.max(mat["push_force"]) > 0.0


def test_sweep_mat_equals_runs_csv(tmp_path: Path) -> None:
    args = ["sweep", "--preset", "exp1-lqr", "--controller", "lqr,astw", "--grid", "controller.astw.mu=0.1,0.3382"]
    assert main([*args, "--set", "sim.duration=3", "--workers", "1", "--no-plots", "--out", str(tmp_path)]) == 0
    mat = load(tmp_path / "runs.mat")
    header, body = read_csv(tmp_path / "runs.csv")
    assert list(mat["columns"]) == header
    names = list(mat["variables"])
    assert names[1] == "controller_astw_mu" and all(IDENT.match(n) for n in names) and len(set(names)) == len(names)
    for j, (col, var) in enumerate(zip(header, names, strict=True)):
        cells = [row[j] for row in body]
        values = mat[var]
        if col in ("controller", "status", "message"):
            assert [str(v) for v in values] == cells, col
        else:
            want = np.array([np.nan if c == "" else float(c) for c in cells])
            assert np.array_equal(np.asarray(values, dtype=float), want, equal_nan=True), col
    assert list(mat["controller"]) == ["lqr", "astw", "lqr", "astw"]
    assert np.all(np.isnan(mat["peak_k1"][0::2]))  # LQR has no adaptive gain: empty in the CSV, NaN in MATLAB
    assert mat["meta"]["preset"] == "exp1-lqr"


def test_matlab_names_are_valid_unique_identifiers() -> None:
    assert matlab_name("theta1_dot") == "theta1_dot"
    assert matlab_name("uncertainty.dI") == "uncertainty_dI"
    assert matlab_name("1st") == "x1st"
    assert matlab_name("columns") != "columns"  # reserved for the list of column names
    taken: set[str] = set()
    names = [matlab_name(n, taken) for n in ("a.b", "a_b", "a-b", "x" * 80, "x" * 80)]
    assert len(set(names)) == 5 and all(IDENT.match(n) for n in names)

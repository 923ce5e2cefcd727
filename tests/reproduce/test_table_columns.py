"""``runs.mat`` from the table's typed columns is what :func:`sim_core.io.matio.save_table` writes of its rows."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import scipy.io

from iwip_lab.studies.table_columns import TableColumns
from sim_core.io import matio

HEADER = ["run", "dI", "controller", "success", "settling_time", "mixed", "message"]
ROWS = [
    [0, 0.1, "astw", True, None, 3, "ran to t = 1.0000 s"],
    [1, 250.0, "stw", False, 0.25, "x", "diverged at t = 0.5000 s: |theta1| exceeded sim.theta1_limit"],
    [2, -1e-300, "astw", 1, 1.5, None, "ran to t = 1.0000 s"],
]


def test_columns_write_the_mat_file_the_rows_write(tmp_path: Path) -> None:
    table = TableColumns(len(HEADER), capacity=2)  # grown once on the way
    table.add(ROWS[:1])
    table.add(ROWS[1:])
    assert [table.column(j) for j in range(len(HEADER))] == [list(c) for c in zip(*ROWS, strict=True)]
    matio.save_table(tmp_path / "rows.mat", HEADER, ROWS, meta={"mode": "grid"})
    matio.save_columns(tmp_path / "columns.mat", HEADER, table.data(), meta={"mode": "grid"})
    want, got = scipy.io.loadmat(tmp_path / "rows.mat"), scipy.io.loadmat(tmp_path / "columns.mat")
    for name in ("run", "dI", "controller", "success", "settling_time", "mixed", "message", "columns"):
        a, b = want[name], got[name]
        assert a.dtype == b.dtype and a.shape == b.shape, name
        if a.dtype == object:
            assert [list(x.ravel()) for x in a.ravel()] == [list(x.ravel()) for x in b.ravel()], name
        else:
            assert np.array_equal(a, b, equal_nan=True), name
    assert got["mixed"][0, 0][0] == "3" and got["mixed"][2, 0].size == 0  # str(3), None as ''

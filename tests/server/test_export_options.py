"""A CSV a spreadsheet opens (server/api/export.py, sim_core/io/logcsv.py): units in the header,
a time range, one row in ``every`` and chosen columns, equal to the headless run's rows; a
file name with the preset, the controller and the date; bad options are 422 naming the field;
the reader takes the new header and the old one."""

from __future__ import annotations

import io
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from sim_core.engine import layout as Lo
from sim_core.io.logcsv import Q_ALIASES, column_names, column_units, read_csv, rows_to_csv

from .helpers import PRESET, headless

NAME = re.compile(r'filename="iwip-(?P<preset>[\w-]+)-(?P<controller>\w+)-\d{4}-\d\d-\d\d_\d{6}\.csv"')


def _export(client: TestClient, **params: object) -> tuple[list[str], np.ndarray, str]:
    r = client.get("/api/sessions/default/export.csv", params=params)
    assert r.status_code == 200, r.text
    names, rows = read_csv(io.StringIO(r.text))
    return names, rows, r.text.splitlines()[0]


def _steps(client: TestClient, n: int) -> None:
    r = client.post("/api/sessions/default/control", json={"action": "step", "steps": n})
    assert r.status_code == 200, r.text


def test_the_header_names_each_column_with_its_unit_and_the_file_its_preset_controller_and_date(
    client: TestClient,
) -> None:
    _steps(client, 300)
    r = client.get("/api/sessions/default/export.csv")
    first = r.text.splitlines()[0].split(",")
    units = column_units("N m")
    assert first[:3] == ["t [s]", "theta1 [rad]", "theta1_dot [rad/s]"]
    # the CLI's columns (simulate --out): the log's, then the Class-I names q1..q2_dot of theta1..theta2_dot
    assert first == [f"{c} [{units[c]}]" for c in Lo.COLUMNS] + [f"{q} [{units[s]}]" for q, s in Q_ALIASES.items()]
    m = NAME.search(r.headers["content-disposition"])
    assert m is not None and m["preset"] == PRESET and m["controller"] == "astw", r.headers["content-disposition"]


@pytest.mark.parametrize("window", [600.0, 0.4])  # every row in memory; most from the run library
def test_a_range_one_row_in_n_and_chosen_columns_are_the_headless_run_s_rows(
    make_client: Callable[..., TestClient], tmp_path: Path, window: float
) -> None:
    client = make_client(log_window=window, runlib_path=str(tmp_path / "runs.sqlite"))
    _steps(client, 2000)
    twin = headless()
    twin.step(2000)
    names, rows, first = _export(client, t0=0.25, t1=1.5, every=7, columns="tau,t,theta1")
    assert names == ["t", "theta1", "tau"] and first == "t [s],theta1 [rad],tau [N m]"  # the log's order
    want = twin.log[250:1501:7][:, [Lo.L["t"], Lo.L["theta1"], Lo.L["tau"]]]
    assert rows.shape == want.shape
    assert np.allclose(rows, want, rtol=1e-9, atol=1e-15)  # 10 significant digits
    names, rows, _ = _export(client, every=1000)
    want = np.hstack([twin.log, twin.log[:, [Lo.L[s] for s in Q_ALIASES.values()]]])[::1000]
    assert names == [*Lo.COLUMNS, *Q_ALIASES] and np.allclose(rows, want, rtol=1e-9, atol=1e-15, equal_nan=True)


@pytest.mark.parametrize(
    ("params", "field"),
    [
        ({"columns": "t,nope"}, "columns"),
        ({"columns": ""}, "columns"),
        ({"every": 0}, "every"),
        ({"every": 1.5}, "every"),
    ],
)
def test_bad_options_are_422_naming_the_field(client: TestClient, params: dict[str, object], field: str) -> None:
    r = client.get("/api/sessions/default/export.csv", params=params)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["query", field], r.text


def test_the_reader_takes_the_header_with_units_and_the_older_one_of_bare_names() -> None:
    sim = headless()
    sim.step(50)
    body = rows_to_csv(sim.log)
    units = column_units("N m")
    for head in (",".join(Lo.COLUMNS), ",".join(f"{c} [{units[c]}]" for c in Lo.COLUMNS)):
        names, rows = read_csv(io.StringIO(head + "\n" + body))
        assert names == list(Lo.COLUMNS) and np.allclose(rows, sim.log, rtol=1e-9, atol=1e-15, equal_nan=True)
    with pytest.raises(ValueError, match="field 2"):
        column_names("t [s],theta 1 [rad]")

"""The fast cell-array writer: its bytes are scipy.io.savemat's, byte for byte, variable and whole file."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import scipy.io

from sim_core.io import mat_cells, matio

TEXTS = [
    ["ab", "xyzé"],
    [""],
    ["", "a", "abcd", "abcde", "abcdefgh", "θ1 [rad]", "ran to t = 10.0000 s"],  # small and regular elements
    ["x" * 1000, "日本", "😀 outside the BMP"],
]


def _cell(texts: list[str]) -> np.ndarray:
    arr = np.empty((len(texts), 1), dtype=object)
    for i, t in enumerate(texts):
        arr[i, 0] = t
    return arr


def _scipy(mdict: dict) -> bytes:
    buf = io.BytesIO()
    scipy.io.savemat(buf, mdict, oned_as="column", do_compression=True)
    return buf.getvalue()


@pytest.mark.parametrize("name", ["m", "abcd", "abcde", "message", "a" * 63])
@pytest.mark.parametrize("texts", TEXTS)
def test_a_cell_variable_is_scipys_bytes(name: str, texts: list[str]) -> None:
    assert mat_cells.cell_variable(name, texts) == _scipy({name: _cell(texts)})[matio.HEADER_BYTES :]


def test_save_columns_writes_scipys_file(tmp_path: Path) -> None:
    """A table of numbers and text: the file equals scipy's of the same variables (after the header's
    creation time) and loads back to the same values."""
    rng = np.random.default_rng(3)
    status = ["ok" if v > 0.3 else "diverged" for v in rng.random(500)]
    columns = ["run", "uncertainty.dI", "status", "message"]
    data = [np.arange(500.0), rng.random(500), _cell(status), _cell([f"ran to t = {v:.4f} s" for v in rng.random(500)])]
    matio.save_columns(tmp_path / "t.mat", columns, data, meta={"preset": "sim-s2", "n": 500})
    got = (tmp_path / "t.mat").read_bytes()
    names = ["run", "uncertainty_dI", "status", "message"]
    mdict: dict[str, Any] = dict(zip(names, data, strict=True))
    mdict |= {"columns": _cell(columns), "variables": _cell(names), "meta": {"preset": "sim-s2", "n": 500}}
    want = _scipy(mdict)
    assert got[116:] == want[116:] and got[:40] == want[:40]  # (bytes 40-116: "Created on: <time>")
    back = scipy.io.loadmat(tmp_path / "t.mat", simplify_cells=True)
    assert list(back["status"]) == status and back["columns"].tolist() == columns

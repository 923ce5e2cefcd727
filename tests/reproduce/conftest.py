"""Fixtures of the reproduction tests: one quick reproduction, read by every file that checks it."""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import pytest

from iwip_lab.cli.main import main


@pytest.fixture(scope="session")
def quick_reproduction(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """``iwip-lab reproduce --quick --workers 2``'s output folder and its stderr (a StringIO:
    not a terminal). Read only: a test that changes files copies the folder first."""
    out = tmp_path_factory.mktemp("repro")
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert main(["reproduce", "--out", str(out), "--quick", "--workers", "2"]) == 0
    return out, err.getvalue()

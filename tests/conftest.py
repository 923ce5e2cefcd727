"""Every test run keeps user data (saved presets, ...) in a temporary ``IWIP_DATA_DIR``."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from iwip_lab.entry import prepare

prepare()  # numba's cache folder for this run and the processes it starts, before anything compiled is imported


@pytest.fixture(autouse=True, scope="session")
def _user_data_dir(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """Point ``IWIP_DATA_DIR`` (inherited by served labs) at a folder the run owns."""
    folder = tmp_path_factory.mktemp("iwip-data")
    old = os.environ.get("IWIP_DATA_DIR")
    os.environ["IWIP_DATA_DIR"] = str(folder)
    yield folder
    if old is None:
        os.environ.pop("IWIP_DATA_DIR", None)
    else:
        os.environ["IWIP_DATA_DIR"] = old

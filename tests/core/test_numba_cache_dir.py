"""The numba cache's folder changes with every source compiled code depends on, and only with those.

Numba tracks only the file of the function it compiles; compiled calls inline functions of
other modules and freeze their constants (the status block's order, the log's layout), so a
stale cache would run old machine code on new layouts."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from sim_core.engine.numba_cache import cache_dir

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def sources(tmp_path: Path) -> Path:
    for package in ("sim_core", "server"):
        shutil.copytree(ROOT / package, tmp_path / package, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    return tmp_path


def _numba_cache_dir(top: Path) -> str:
    return cache_dir([top / "sim_core", top / "server"])


def _edit(path: Path) -> None:
    path.write_text(path.read_text() + "\nEDITED = 1\n")


@pytest.mark.parametrize(
    "module",
    [
        "sim_core/engine/kernel.py",  # compiled itself
        "server/streaming/view.py",  # the status block's order the status writer writes
        "sim_core/engine/layout.py",  # the log's and parameters' layout
    ],
)
def test_an_edit_of_a_source_compiled_code_depends_on_moves_the_cache(sources: Path, module: str) -> None:
    before = _numba_cache_dir(sources)
    _edit(sources / module)
    assert _numba_cache_dir(sources) != before


@pytest.mark.parametrize(
    "module",
    [
        "server/api/sessions.py",
        "server/app.py",
        "server/sessions/session.py",
        "server/realtime/session_loop.py",
        "server/realtime/pacing.py",  # plain Python now: no compiled code reads its layout
        "server/sessions/core.py",
        "server/sessions/changes.py",
        "server/sessions/clients.py",
    ],
)
def test_an_edit_elsewhere_keeps_the_cache(sources: Path, module: str) -> None:
    before = _numba_cache_dir(sources)
    _edit(sources / module)
    assert _numba_cache_dir(sources) == before


def test_importing_sim_core_has_no_side_effects() -> None:
    """``import sim_core`` sets no variable, imports no numba and reads no other package's sources."""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    code = (
        "import os, sys, sim_core; "
        "print('NUMBA_CACHE_DIR' in os.environ, 'numba' in sys.modules, "
        "sorted(m for m in sys.modules if m.startswith(('sim_core', 'server'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False False ['sim_core']"


@pytest.mark.integration  # a subprocess
def test_the_entry_point_sets_the_folder_before_numba_is_imported() -> None:
    """``iwip_lab.entry.prepare`` names the folder after the sources of sim_core and server, and
    a compiled function decorated afterwards caches there."""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    code = (
        "import os; from iwip_lab.entry import prepare; folder = prepare(); "
        "import numba.core.config as c; from sim_core import Simulation; Simulation().step(1); "
        "print(folder == os.environ['NUMBA_CACHE_DIR'] == c.CACHE_DIR)"
    )
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    assert out.strip() == "True"
    assert os.environ["NUMBA_CACHE_DIR"] == _numba_cache_dir(ROOT)  # this run's, set by conftest the same way

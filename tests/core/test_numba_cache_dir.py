"""The numba cache's folder changes with every source compiled code depends on, and only with those.

Numba tracks only the file of the function it compiles; compiled calls inline functions of
other modules and freeze their constants (the status block's order, the log's layout), so a
stale cache would run old machine code on new layouts."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from sim_core import _numba_cache_dir

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def sources(tmp_path: Path) -> Path:
    for package in ("sim_core", "server"):
        shutil.copytree(ROOT / package, tmp_path / package, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    return tmp_path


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

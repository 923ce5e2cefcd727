"""Starts the wheel check (``wheel_check.py``) in the background once the run has collected
``test_wheel.py``, so it overlaps the rest of the suite."""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest

from .wheel_check import Background

_CHECK: list[Background] = []


def _start() -> Background:
    if not _CHECK:
        _CHECK.append(Background(Path(tempfile.mkdtemp(prefix="iwip-wheel-"))))
        _CHECK[0].start()
    return _CHECK[0]


def pytest_collection_finish(session: pytest.Session) -> None:
    if any(item.nodeid.startswith("tests/deploy/test_wheel.py") for item in session.items):
        _start()


@pytest.fixture(scope="session")
def wheel_check() -> Background:
    """This run's wheel check, running or finished."""
    return _start()

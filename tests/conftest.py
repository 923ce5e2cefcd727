"""Every test run keeps user data (saved presets, ...) in a temporary ``IWIP_DATA_DIR``, and
every test gets exactly one tier marker (registered in pyproject.toml):

- ``browser``: tests/browser/ (the page in Chromium), ``deploy``: tests/deploy/ (nginx);
- ``integration``: marked so in its file (``pytestmark`` or a decorator: it starts a
  subprocess, a pool or a server, or takes more than about 1 s), or uses a fixture that
  starts the lab server (``SERVER_FIXTURES``);
- ``unit``: the rest. ``./lab test -m unit`` runs them in under a minute.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from iwip_lab.entry import prepare

prepare()  # numba's cache folder for this run and the processes it starts, before anything compiled is imported

TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent
# The processes the tests start import this tree whatever their working folder: numba keys its
# cache by the absolute path of each compiled source, so a process importing another checkout
# (an editable install's, from a temporary folder) would compile a cache of its own, and test
# other code.
os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))
TIERS = ("unit", "integration", "browser", "deploy")
FOLDER_TIERS = {"browser": "browser", "deploy": "deploy"}  # first folder under tests/ -> its tier
# fixtures that start the lab server: a uvicorn on loopback, or the app (its loop thread, its
# pool) under TestClient (tests/server/conftest.py)
SERVER_FIXTURES = frozenset({"live_server", "make_client", "client", "module_client"})


def tier_of(item: pytest.Item) -> str:
    """The tier of one collected test: its folder's, else the one its file gives, else by fixtures."""
    path = Path(str(item.fspath)).resolve()
    folder = path.relative_to(TESTS).parts[0] if path.is_relative_to(TESTS) else ""
    if folder in FOLDER_TIERS:
        return FOLDER_TIERS[folder]
    marked = [tier for tier in TIERS if item.get_closest_marker(tier) is not None]
    if len(marked) > 1:
        raise pytest.UsageError(f"{item.nodeid} has the tiers {marked}: give it one")
    if marked:
        return marked[0]
    return "integration" if SERVER_FIXTURES & set(getattr(item, "fixturenames", ())) else "unit"


def pytest_configure(config: pytest.Config) -> None:
    """Fill numba's cache with the kernel once, in the process that starts the others (pytest-xdist's
    workers, servers, pools): on a cold cache they would each compile it at the same time."""
    if not hasattr(config, "workerinput"):  # (an xdist worker: its controller has done it)
        from iwip_lab.studies.sweep import warm_kernel

        warm_kernel()


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Give every test its tier marker, so that ``-m unit`` (or integration, browser, deploy) selects it."""
    for item in items:
        tier = tier_of(item)
        if item.get_closest_marker(tier) is None:
            item.add_marker(getattr(pytest.mark, tier))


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

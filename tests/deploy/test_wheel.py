"""The wheel is the product: built from the clone, installed into a fresh virtualenv outside the
repository, it lists every preset and serves the page (its code, data and vendored bundles).
The work runs in the background from the start of the run (``wheel_check.py``)."""

from __future__ import annotations

import pytest

from sim_core.config.presets import list_presets, presets_dir

from .wheel_check import PAGE_PATHS, ROOT, Background

WAIT = 1500.0  # s: the check's install and first compile, on a loaded machine
pytestmark = pytest.mark.timeout(WAIT + 60)


def test_the_installed_lab_lists_every_preset_from_its_own_code(wheel_check: Background) -> None:
    found = wheel_check.result(WAIT)
    assert found.error is None, found.error
    assert found.presets_listed == list_presets(presets_dir())  # the shipped ones (its data folder is new)
    assert str(ROOT) not in found.code_from and "site-packages" in found.code_from  # the wheel's code, not the clone's


def test_the_installed_lab_serves_the_page(wheel_check: Background) -> None:
    found = wheel_check.result(WAIT)
    assert found.error is None, found.error
    assert found.statuses == dict.fromkeys(PAGE_PATHS, 200)
    assert found.title_seen
    assert found.presets_served == list_presets(presets_dir())

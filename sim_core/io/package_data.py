"""Where the lab's data folders (``presets/``, ``web/``) are, from a clone or an installed wheel.

The wheel installs them as data-only packages (``setup.py``: ``sim_core.config.preset_files``,
``server.api.web_files``); a clone has them at the repository's top.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

REPOSITORY = Path(__file__).resolve().parents[2]
"""The folder holding the packages (a clone's root, or site-packages)."""


def package_folder(package: str, folder: str) -> Path:
    """The folder of the data package ``package`` (installed), else ``folder`` at the clone's top."""
    try:
        spec = importlib.util.find_spec(package)
    except ModuleNotFoundError:  # (its parent package is not importable)
        spec = None
    if spec is not None and spec.submodule_search_locations:
        return Path(next(iter(spec.submodule_search_locations)))
    return REPOSITORY / folder

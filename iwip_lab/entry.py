"""The lab's process entry: numba's cache folder set first, then the ``iwip-lab`` command line."""

from __future__ import annotations

import sys
from collections.abc import Sequence

COMPILED_PACKAGES = ("sim_core", "server")
"""The project's packages with compiled (numba) code: their sources name the cache folder."""


def prepare() -> str:
    """Set numba's cache folder for this process and its children (before anything compiled is imported)."""
    from sim_core.engine import numba_cache

    return numba_cache.configure(COMPILED_PACKAGES)


def main(argv: Sequence[str] | None = None) -> int:
    """``iwip-lab``: prepare the process, then run the command line; returns the exit status."""
    prepare()
    from iwip_lab.cli.main import main as run

    return run(argv)


if __name__ == "__main__":
    sys.exit(main())

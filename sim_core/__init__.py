"""IWIP Lab's simulation core: pure numerics, no server, no web.

Numba compiles the kernel on first use and caches the machine code. The cache lives in a
folder named after a hash of the sources of compiled code (every module of the project's
packages using ``njit``, this one's and the server's, whose lockstep call inlines this
kernel, and the slot layout), so an edit to any of them (numba itself only tracks the file
of the function it compiles, not what it inlines) never runs stale code.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

_COMPILING_PACKAGES = ("server",)  # the project's other packages with compiled code (read, never imported)


def _numba_cache_dir() -> str:
    here = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for package in (here, *(here.parent / name for name in _COMPILING_PACKAGES)):
        for path in sorted(package.rglob("*.py")):  # (a package not installed beside this one has none)
            source = path.read_bytes()
            if b"njit" in source or path.name == "layout.py":
                digest.update(path.relative_to(here.parent).as_posix().encode())
                digest.update(source)
    root = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "iwip-lab" / "numba"
    return str(root / digest.hexdigest()[:16])


if "NUMBA_CACHE_DIR" not in os.environ:
    os.environ["NUMBA_CACHE_DIR"] = _numba_cache_dir()
    if "numba" in sys.modules:  # imported before us: make it read the variable again
        import numba.core.config

        numba.core.config.reload_config()

from .config import REGISTRY, pack, resolve, validate  # noqa: E402
from .controllers import CONTROLLER_NAMES, CONTROLLERS  # noqa: E402
from .layout import COLUMNS  # noqa: E402
from .schema import ConfigError, ParamSpec  # noqa: E402
from .simulation import Event, Simulation, replay  # noqa: E402

__all__ = [
    "COLUMNS",
    "CONTROLLERS",
    "CONTROLLER_NAMES",
    "REGISTRY",
    "ConfigError",
    "Event",
    "ParamSpec",
    "Simulation",
    "pack",
    "replay",
    "resolve",
    "validate",
]

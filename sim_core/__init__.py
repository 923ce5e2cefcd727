"""IWIP Lab's simulation core: pure numerics, no server, no web.

Numba compiles the kernel on first use and caches the machine code. The cache lives in a
folder named after a hash of the sources compiled code may depend on: every module of the
project's packages using numba (this one's and the server's, whose lockstep calls inline
this kernel), and every project module those import directly, whose constants (layouts,
indices, sizes) numba freezes into the machine code. So an edit to any of them (numba itself only
tracks the file of the function it compiles, not what it inlines or reads) never runs stale
code.

Importing the package also registers the C export's software-in-the-loop backend
(``controller.backend = "c"``, :mod:`sim_core.codegen.sil`) with the engine.
"""

from __future__ import annotations

import hashlib
import os
import re
import sys
from pathlib import Path

_COMPILING_PACKAGES = ("server",)  # the project's other packages with compiled code (read, never imported)
# a module's own top-level ``from X import ...`` (indented ones, e.g. for type checking only, left out)
_IMPORT = re.compile(rb"^from[ \t]+([.\w]+)[ \t]+import[ \t]+(\([^)]*\)|[^\n]+)", re.MULTILINE)
_USES_NUMBA = re.compile(rb"^(?:from|import)[ \t]+numba\b", re.MULTILINE)


def _imported(path: Path, top: Path, modules: dict[str, Path]) -> set[str]:
    """The project modules (dotted names in ``modules``) that the source of ``path`` imports with ``from``."""
    package = path.relative_to(top).with_suffix("").parts[:-1]
    found = set()
    for source, names in _IMPORT.findall(path.read_bytes()):
        name = source.decode()
        dots = len(name) - len(name.lstrip("."))
        if dots:
            base = package[: len(package) - dots + 1]
            name = ".".join([*base, name[dots:]] if name[dots:] else base)
        if name in modules and modules[name].name != "__init__.py":  # (a package: its modules named below)
            found.add(name)
        for item in re.split(rb"[,()\s]+", names):
            sub = f"{name}.{item.decode()}"  # ``from package import module``
            if item and sub in modules:
                found.add(sub)
    return found


def _numba_cache_dir(top: Path | None = None) -> str:
    """The cache folder for the sources under ``top`` (the folder holding this package)."""
    top = top or Path(__file__).resolve().parent.parent
    modules = {}
    for package in (top / "sim_core", *(top / name for name in _COMPILING_PACKAGES)):
        for path in sorted(package.rglob("*.py")):  # (a package not installed beside this one has none)
            parts = path.relative_to(top).with_suffix("").parts
            modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    compiling = [name for name, path in modules.items() if _USES_NUMBA.search(path.read_bytes())]
    hashed = set(compiling)
    for name in compiling:  # and the modules they import (one level: where the constants they read live)
        hashed |= _imported(modules[name], top, modules)
    digest = hashlib.sha256()
    for name in sorted(hashed):
        digest.update(name.encode())
        digest.update(modules[name].read_bytes())
    root = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "iwip-lab" / "numba"
    return str(root / digest.hexdigest()[:16])


if "NUMBA_CACHE_DIR" not in os.environ:
    os.environ["NUMBA_CACHE_DIR"] = _numba_cache_dir()
    if "numba" in sys.modules:  # imported before us: make it read the variable again
        import numba.core.config

        numba.core.config.reload_config()

from sim_core.codegen import sil as _sil  # noqa: E402, F401  (registers controller.backend = c)
from sim_core.config.schema import ConfigError, ParamSpec  # noqa: E402
from sim_core.config.values import REGISTRY, pack, resolve, validate  # noqa: E402
from sim_core.controllers import CONTROLLER_NAMES, CONTROLLERS  # noqa: E402
from sim_core.engine.layout import COLUMNS  # noqa: E402
from sim_core.engine.simulation import Event, Simulation, replay  # noqa: E402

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

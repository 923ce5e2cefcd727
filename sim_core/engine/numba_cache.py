"""numba's cache folder, named after the sources compiled code depends on; set by the lab's entry points.

Numba compiles the kernel on first use and caches the machine code, but it only tracks the
file of the function it compiles, not what that function inlines or the constants (layouts,
indices, sizes) it freezes from other modules. So the cache lives in a folder named after a
hash of every module using numba in the given packages and of every project module those
import directly: an edit of any of them never runs stale code.

Nothing here runs on import. A process entry point (``iwip_lab.entry``, the benchmarks, the
tests' conftest) calls :func:`configure` before anything compiled is imported, because numba
picks its cache folder when a function is decorated.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import re
import sys
from collections.abc import Sequence
from pathlib import Path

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


def cache_dir(packages: Sequence[Path]) -> str:
    """The cache folder for the package folders ``packages`` (each a folder holding an ``__init__.py``)."""
    modules: dict[str, Path] = {}
    tops: dict[str, Path] = {}
    for package in packages:
        for path in sorted(package.rglob("*.py")):
            parts = path.relative_to(package.parent).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            modules[name], tops[name] = path, package.parent
    compiling = [name for name, path in modules.items() if _USES_NUMBA.search(path.read_bytes())]
    hashed = set(compiling)
    for name in compiling:  # and the modules they import (one level: where the constants they read live)
        hashed |= _imported(modules[name], tops[name], modules)
    digest = hashlib.sha256()
    for name in sorted(hashed):
        digest.update(name.encode())
        digest.update(modules[name].read_bytes())
    root = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "iwip-lab" / "numba"
    return str(root / digest.hexdigest()[:16])


def package_folders(names: Sequence[str]) -> list[Path]:
    """The folders of the importable top-level packages ``names``, found without importing them."""
    folders = []
    for name in names:
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.submodule_search_locations:
            folders.append(Path(next(iter(spec.submodule_search_locations))))
    return folders


def configure(names: Sequence[str]) -> str:
    """Set ``NUMBA_CACHE_DIR`` for the packages ``names`` unless it is set; returns the folder.

    Call it before any compiled function is imported; a numba imported earlier is told to read
    the variable again."""
    if "NUMBA_CACHE_DIR" not in os.environ:
        os.environ["NUMBA_CACHE_DIR"] = cache_dir(package_folders(names))
        if "numba" in sys.modules:
            import numba.core.config

            numba.core.config.reload_config()
    return os.environ["NUMBA_CACHE_DIR"]

"""IWIP Lab's real-time lab server: sessions, the paced loop, live changes, streaming, export."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("iwip-lab")
except PackageNotFoundError:  # running from a source tree without installing
    __version__ = "0+unknown"

"""Where the lab keeps a user's data: ``IWIP_DATA_DIR``, else the XDG data folder.

Nothing under the repository or the current directory is ever written unasked; every module
that stores user files (saved presets, ...) asks :func:`data_dir` for its folder.
"""

from __future__ import annotations

import os
from pathlib import Path


def data_dir() -> Path:
    """The user's data folder: ``IWIP_DATA_DIR``, else ``$XDG_DATA_HOME/iwip-lab``
    (``~/.local/share/iwip-lab``). Not created here: writers create what they need."""
    env = os.environ.get("IWIP_DATA_DIR")
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_DATA_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".local" / "share"
    return base / "iwip-lab"

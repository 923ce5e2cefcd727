"""A private folder (mode 0700) for the lab's Unix sockets, short enough for AF_UNIX paths."""

from __future__ import annotations

import os
import shutil
import tempfile

LONGEST = 100  # bytes of a socket's path at most (AF_UNIX holds 107)


def private_dir(prefix: str, longest_name: str) -> str:
    """A fresh folder from :func:`tempfile.mkdtemp` (0700) where ``longest_name`` fits in a
    socket path; under ``/tmp`` when ``TMPDIR`` is too long for it."""
    directory = tempfile.mkdtemp(prefix=prefix)
    if len(os.path.join(directory, longest_name)) > LONGEST:
        shutil.rmtree(directory, ignore_errors=True)
        directory = tempfile.mkdtemp(prefix=prefix, dir="/tmp")
    return directory

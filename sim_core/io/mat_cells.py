"""MAT-file (format 5) bytes of a cell array of text, as ``scipy.io.savemat`` writes them, at a tenth of its cost.

scipy writes a cell array element by element through its general writer, about 45 us a string:
1.3 s of a 10,000-run study's ``runs.mat`` (three text columns). :func:`cell_variable` builds the
same bytes (a compressed ``miMATRIX`` of class cell holding one char row per string, UTF-8) in
a few struct calls a string. A test checks them byte for byte against scipy's.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Sequence

# data types and classes of the MAT-file format 5 (MathWorks, "MAT-File Format", chapter 1)
MI_INT8 = 1
MI_INT32 = 5
MI_UINT32 = 6
MI_MATRIX = 14
MI_COMPRESSED = 15
MI_UTF8 = 16
MX_CELL_CLASS = 1
MX_CHAR_CLASS = 4


def _element(mdtype: int, data: bytes) -> bytes:
    """One data element: small (tag and up to 4 bytes in 8) or regular (8-byte tag, data padded to 8)."""
    n = len(data)
    if n <= 4:
        return struct.pack("=HH", mdtype, n) + data.ljust(4, b"\0")
    return struct.pack("=II", mdtype, n) + data + b"\0" * (-n % 8)


def _matrix(mclass: int, rows: int, cols: int, name: bytes, body: bytes) -> bytes:
    """An ``miMATRIX`` element: array flags, dimensions, name, then ``body`` (the data)."""
    inner = struct.pack("=IIII", MI_UINT32, 8, mclass, 0)
    inner += _element(MI_INT32, struct.pack("=ii", rows, cols)) + _element(MI_INT8, name) + body
    return struct.pack("=II", MI_MATRIX, len(inner)) + inner


def _char_row(text: str) -> bytes:
    """A 1 x len(text) char array (0 x 0 when empty), unnamed, its characters in UTF-8."""
    if not text:
        return _matrix(MX_CHAR_CLASS, 0, 0, b"", _element(MI_UTF8, b""))
    return _matrix(MX_CHAR_CLASS, 1, len(text), b"", _element(MI_UTF8, text.encode("utf-8")))


def cell_variable(name: str, texts: Sequence[str]) -> bytes:
    """The compressed top-level variable ``name``: a len(texts) x 1 cell array of char rows."""
    body = b"".join(_char_row(t) for t in texts)
    raw = _matrix(MX_CELL_CLASS, len(texts), 1, name.encode("ascii"), body)
    packed = zlib.compress(raw)
    return struct.pack("=II", MI_COMPRESSED, len(packed)) + packed

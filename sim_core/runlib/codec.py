"""Compressed columns: a block of log rows stored as one blob, each column compressed on its own.

A block of ``n`` rows x ``m`` float64 columns is stored column by column: each column's
64-bit patterns are delta-coded (each minus the previous, modulo 2^64: neighbouring samples
share sign, exponent and leading mantissa bits, so the differences are small), the deltas'
little-endian bytes byte-shuffled (all first bytes, then all second bytes, ...) and
compressed with Zstandard at level 1 (with its checksum): about 2.2x smaller than the raw log
of a balancing run, as zlib's level 1 was (the ``IWC2`` blobs of earlier versions, still
read), for under a quarter of its CPU (``iwip-lab bench --codec``: 0.72-0.76 against 3.3-3.4
ms a 2 s checkpoint at 1 ms, shuffle included; the writer had been the largest part of a busy
lab process's CPU).
The blob is a header (magic, ``n``, ``m``, then ``m`` compressed lengths) and the
compressed columns in order, so a reader decompresses only the columns it asks for.
Lossless: :func:`decode_block` gives back the exact float64 values (NaN payloads included).
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable, Sequence

import numpy as np
import zstandard

MAGIC = b"IWC3"  # columns compressed with Zstandard
MAGIC_ZLIB = b"IWC2"  # the same layout with zlib (read only)
_HEAD = struct.Struct("<4sII")  # magic, rows, columns
LEVEL = 1  # Zstandard level: 1 compresses a log about as well as 3 and zlib's 1 here (2.24 against 2.26)


class CodecError(ValueError):
    """A stored block that is not what this codec writes (corrupt or foreign)."""


def _shuffle(col: np.ndarray) -> bytes:
    bits = np.ascontiguousarray(col, dtype="<f8").view("<u8")
    delta = np.empty_like(bits)
    delta[:1] = bits[:1]
    np.subtract(bits[1:], bits[:-1], out=delta[1:])  # wraps modulo 2^64: exactly invertible
    return delta.view(np.uint8).reshape(-1, 8).T.tobytes()


def _unshuffle(data: bytes, n: int) -> np.ndarray:
    delta = np.frombuffer(data, dtype=np.uint8).reshape(8, n).T.copy().view("<u8").reshape(n)
    return np.cumsum(delta, dtype="<u8").view("<f8")


def encode_block(rows: np.ndarray, level: int = LEVEL) -> bytes:
    """The blob of ``rows`` (n x m float64)."""
    if rows.ndim != 2:
        raise ValueError(f"rows must be 2-D, got shape {rows.shape}")
    n, m = rows.shape
    # one per call (not shared between threads); the checksum makes a corrupt column an error, as zlib's did
    compress = zstandard.ZstdCompressor(level=level, write_checksum=True).compress
    parts = [compress(_shuffle(rows[:, j])) for j in range(m)]
    head = _HEAD.pack(MAGIC, n, m) + struct.pack(f"<{m}I", *(len(p) for p in parts))
    return head + b"".join(parts)


def block_shape(blob: bytes) -> tuple[int, int]:
    """(rows, columns) of a blob, from its header."""
    magic, n, m = _HEAD.unpack_from(blob, 0)
    if magic not in (MAGIC, MAGIC_ZLIB):
        raise CodecError("not a compressed column block")
    return n, m


def decode_block(blob: bytes, columns: Sequence[int] | None = None) -> np.ndarray:
    """The rows of a blob (n x len(columns), float64); ``columns``: indices of the stored columns (all)."""
    n, m = block_shape(blob)
    lengths = struct.unpack_from(f"<{m}I", blob, _HEAD.size)
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(int) + _HEAD.size + 4 * m
    wanted = range(m) if columns is None else columns
    out = np.empty((n, len(wanted)))
    decompress = _decompressor(blob[:4], 8 * n)
    for i, j in enumerate(wanted):
        if not 0 <= j < m:
            raise CodecError(f"column {j} not in a block of {m} columns")
        try:
            data = decompress(blob[offsets[j] : offsets[j + 1]])
        except (zlib.error, zstandard.ZstdError) as exc:
            raise CodecError(f"column {j} does not decompress: {exc}") from None
        if len(data) != 8 * n:
            raise CodecError(f"column {j} holds {len(data)} bytes, expected {8 * n}")
        out[:, i] = _unshuffle(data, n)
    return out


def _decompressor(magic: bytes, size: int) -> Callable[[bytes], bytes]:
    """Decompression of one column of ``size`` bytes in a blob with ``magic``."""
    if magic == MAGIC_ZLIB:
        return zlib.decompress
    zstd = zstandard.ZstdDecompressor()

    def decompress(data: bytes) -> bytes:
        return zstd.decompress(data, max_output_size=size)  # bounded: a corrupt length inflates no further

    return decompress

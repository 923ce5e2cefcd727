"""gzip for the lab's HTTP answers (Starlette's GZipMiddleware), so that a first page load is small.

Compressed: answers of at least :data:`MIN_BYTES` to a client that accepts gzip, the page's
modules, uPlot, the JSON API and CSV exports (streamed chunk by chunk: each chunk is flushed
as it comes, and chunks of 128 KiB or more are compressed in a worker thread, off the event
loop). Not touched: WebSockets (the stream, the 3D view's socket), answers that carry their
own encoding (the 3D frame page is stored compressed, :mod:`server.view3d.viser_page`), and the
excluded content types: Starlette's (images, archives, event streams) and binary row frames
(``application/octet-stream``: float arrays barely compress and must not cost the server CPU).
"""

from __future__ import annotations

from fastapi import FastAPI
from starlette.middleware.gzip import DEFAULT_EXCLUDED_CONTENT_TYPES, GZipMiddleware

MIN_BYTES = 1024  # smaller answers go as they are
LEVEL = 5  # zlib level: most of level 9's ratio on CSV and JSON at a fraction of its CPU
EXCLUDED = (*DEFAULT_EXCLUDED_CONTENT_TYPES, "application/octet-stream")


def install(app: FastAPI) -> None:
    """Add the gzip middleware to ``app`` (innermost: only answers the guards let through)."""
    app.add_middleware(GZipMiddleware, minimum_size=MIN_BYTES, compresslevel=LEVEL, exclude_content_types=EXCLUDED)

"""The 3D view's frame page: viser's built client page with the lab's frame script and style.

The lab serves viser's one-file client (:func:`server.view3d.viser_proxy.client_page`) at
``/viser/<session>/`` with, inlined at the top of its ``<head>`` so that they apply before
viser's bundle runs:

- ``web/css/view3d_frame.css``: viser's control panel and its notices (the "software
  WebGL" toast) hidden; the page's own controls drive the lab;
- ``web/js/view3d_frame.js`` with its settings (:class:`FrameSettings`): the frame's render
  rate capped at the stream's rate, its device pixel ratio capped, and key presses handed to
  the lab's page (its shortcuts keep working after a click in the 3D view).
"""

from __future__ import annotations

import gzip
import json
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path

from server.view3d.viser_proxy import client_page

HEAD = b"<head>"


@dataclass(frozen=True)
class FrameSettings:
    """How the 3D frame renders: at most ``fps`` frames per second (Hz) after a scene message,
    ``idle_fps`` otherwise, at a device pixel ratio of ``min(devicePixelRatio, max_dpr) * scale``
    (unless the URL gives ``fixedDpr``).

    With software WebGL each frame the 3D draws stalls the page's main thread on reading the
    canvas back (Chromium's trace: ``GLES2::ReadPixels`` in the commit), in proportion to its
    pixels: one frame per scene message (a message keeps the rate up for one frame slot,
    :attr:`active_ms`), and 0.6 of the CSS pixel size (0.36 of the pixels)."""

    fps: float = 30.0
    max_dpr: float = 1.0
    scale: float = 0.6
    idle_fps: float = 2.0

    @property
    def active_ms(self) -> float:
        """ms after a scene message during which frames may come at ``fps``: one frame slot and 8 ms of slack."""
        return 1000.0 / self.fps + 8.0

    def script_config(self) -> dict[str, float]:
        """The settings as the frame script reads them (``window.IWIP_VIEW3D``)."""
        d = asdict(self)
        return {
            "fps": d["fps"],
            "maxDpr": d["max_dpr"],
            "scale": d["scale"],
            "idleFps": d["idle_fps"],
            "activeMs": round(self.active_ms, 1),
        }


def inject(page: bytes, css: str, js: str, settings: FrameSettings) -> bytes:
    """``page`` with ``css``, the settings and ``js`` inlined right after its ``<head>``."""
    at = page.find(HEAD)
    if at < 0:
        raise ValueError("viser's client page has no <head>: pin viser==1.1.1")
    # "</" must not end the inline elements early
    config = json.dumps(settings.script_config()).replace("</", "<\\/")
    if "</" in css or "</script" in js.lower():
        raise ValueError("the frame's style and script must not contain '</' / '</script'")
    block = f"<style>{css}</style><script>window.IWIP_VIEW3D = {config};\n{js}</script>".encode()
    cut = at + len(HEAD)
    return page[:cut] + block + page[cut:]


@lru_cache(maxsize=4)
def frame_page(web_dir: Path, settings: FrameSettings) -> tuple[bytes, bytes]:
    """The frame page, plain and gzip-compressed (built once per settings)."""
    raw, _ = client_page()
    css = (web_dir / "css" / "view3d_frame.css").read_text(encoding="utf-8")
    js = (web_dir / "js" / "view3d_frame.js").read_text(encoding="utf-8")
    page = inject(raw, css, js, settings)
    return page, gzip.compress(page, compresslevel=6)

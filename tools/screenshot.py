"""The README's picture (``docs/screenshot.png``): the real page in Debian's Chromium, made by
``./lab screenshot`` from a lab started for it (the ``default`` session running exp2-astw)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from playwright import sync_api as playwright_sync

from bench.web import CHROMIUM_ARGS, chromium_path, start_server, wait_3d
from iwip_lab.entry import prepare

OUT = Path(__file__).resolve().parents[1] / "docs" / "screenshot.png"
WIDTH, HEIGHT = 1440, 900  # px, the page's three-column layout
PRESET = "exp2-astw"  # the paper's experiment 2: a push at t = 20 s
SETTLE = 8.0  # s of wall time the run plays before the picture, so the plots have traces


def main(out: Path = OUT) -> int:
    """Start a lab, open its page, let the run play, and save the page as a PNG at ``out``."""
    prepare()
    lab = start_server()
    try:
        with lab.client() as client:
            control = "/api/sessions/default/control"
            client.post(control, json={"action": "reset", "preset": PRESET}).raise_for_status()
            client.post(control, json={"action": "start"}).raise_for_status()
        with playwright_sync.sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium_path(), args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": WIDTH, "height": HEIGHT})
            page.goto(lab.base + "/")
            page.wait_for_selector("body[data-ready='1']", timeout=60_000)
            wait_3d(page, timeout=180_000)  # (software WebGL on a busy machine is slow to start)
            time.sleep(SETTLE)
            page.screenshot(path=str(out))
            browser.close()
    finally:
        lab.stop()
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1]) if len(sys.argv) > 1 else OUT))

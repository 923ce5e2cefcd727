"""Speed of the browser lab, measured in headless Chromium (issues 4 and 11).

    iwip-lab bench --web [--quick] [--duration S]
    .venv/bin/python -m bench.web [--minutes 10] [--samples 30] [--quick] [--preset exp1-stw]

Starts the lab server (what ``iwip-lab serve --port 0`` runs) and Debian's Chromium (software
WebGL, the flags below) with a 1440x900 window, then measures, inside the page
(``performance.now()``, milliseconds):

- slider -> gain effective in the stream: from a slider's ``input`` event to the stream
  batch carrying the ``set`` event with the slider's value (from then on the log's rows use
  it); target median < 50 ms;
- push button -> push in the stream: from the button's click to the first stream batch that
  covers the control step of the ``push`` event (the first row pushed); target median < 50 ms;
- plot frame rate with all plots live (frames redrawn per second), with the 3D view shown
  and hidden (this machine renders WebGL in software); target >= 30 fps with the 3D shown;
- typed gain -> visible in the plots, 3D shown and hidden: from a value typed into a gain's
  field (Enter) to the first plot frame drawn with a row computed with it (the stream's
  ``set`` event gives its time); target median <= 300 ms with the 3D shown;
- first-load bytes: everything a fresh page with the 3D view transfers over HTTP (encoded
  sizes as Chromium counts them, headers included) until its plots hold the window's past
  and the 3D view is drawn; the streams' WebSocket frames are not counted; target < 1.5 MB;
- the page's memory over a run of ``--minutes`` (JS heap after a forced garbage collection,
  and DOM nodes, every 30 s): flat means no growth beyond noise.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx

from server.auth.privacy import OWNER_COOKIE, new_secret

ROOT = Path(__file__).resolve().parent.parent
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--enable-precise-memory-info",
]
URL_LINE = re.compile(r"http://127\.0\.0\.1:(\d+)/")
VIEWPORT = {"width": 1440, "height": 900}
FPS_TARGET = 30.0  # plot frames per second, 3D shown
EDIT_TARGET_MS = 300.0  # typed gain -> visible in the plots, median, 3D shown
FIRST_LOAD_TARGET = 1.5e6  # bytes
ROUNDS = 3  # turns of 3D shown / hidden


def chromium_path() -> str:
    """Debian's Chromium binary (``IWIP_CHROMIUM`` overrides); never a downloaded browser."""
    return os.environ.get("IWIP_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"


@dataclass
class LabProcess:
    """A lab server in a subprocess on 127.0.0.1."""

    proc: subprocess.Popen[str]
    base: str
    token: str | None = None
    output: list[str] = field(default_factory=list)
    owner: str = field(default_factory=new_secret)  # one browser identity for the clients and pages
    scratch: str | None = None  # its own data folder (no IWIP_DATA_DIR given), removed by :meth:`stop`

    def client(self) -> httpx.Client:
        """An HTTP client on the server (with the token when there is one), as the browser ``owner``."""
        headers = {"Authorization": f"Bearer {self.token}"} if self.token else {}
        return httpx.Client(base_url=self.base, headers=headers, cookies={OWNER_COOKIE: self.owner}, timeout=10.0)

    def browser_cookie(self) -> dict[str, Any]:
        """The ``iwip_owner`` cookie for a Playwright context, so its pages reach this client's private sessions."""
        return {"name": OWNER_COOKIE, "value": self.owner, "url": self.base, "httpOnly": True, "sameSite": "Strict"}

    def stop(self) -> None:
        """Terminate the server and wait for it."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        if self.scratch is not None:
            shutil.rmtree(self.scratch, ignore_errors=True)


def start_server(token: str | None = None, timeout: float = 180.0) -> LabProcess:
    """Start what ``iwip-lab serve --port 0 [--token T]`` runs; wait until it answers.

    Its data folder is ``IWIP_DATA_DIR`` when set (the tests point it at a temporary folder), else
    a new temporary one: a benchmark neither reads the user's saved sessions (16 restored ones fill
    the session limit) nor leaves runs in their library."""
    code = f"import sys; from server.main import serve; sys.exit(serve(host='127.0.0.1', port=0, token={token!r}))"
    keep = ("IWIP_CHROMIUM", "IWIP_DATA_DIR")
    env = {k: v for k, v in os.environ.items() if not k.startswith("IWIP_") or k in keep}
    scratch = None if "IWIP_DATA_DIR" in env else tempfile.mkdtemp(prefix="iwip-bench-")
    if scratch is not None:
        env["IWIP_DATA_DIR"] = scratch
    env["PYTHONUNBUFFERED"] = "1"
    proc = subprocess.Popen(
        [sys.executable, "-c", code], cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    lines: list[str] = []
    port: list[str] = []
    seen = threading.Event()

    def pump() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line.rstrip())
            m = URL_LINE.search(line)
            if m and not port:
                port.append(m.group(1))
                seen.set()
        seen.set()

    threading.Thread(target=pump, daemon=True).start()
    if not seen.wait(timeout) or not port:
        proc.kill()
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)
        raise RuntimeError("the lab server did not start:\n" + "\n".join(lines[-40:]))
    lab = LabProcess(proc, f"http://127.0.0.1:{port[0]}", token, lines, scratch=scratch)
    deadline = time.monotonic() + timeout
    with lab.client() as client:
        while True:
            try:
                if client.get("/api/health").status_code == 200:
                    return lab
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline or proc.poll() is not None:
                lab.stop()
                raise RuntimeError("the lab server did not answer:\n" + "\n".join(lines[-40:]))
            time.sleep(0.1)


# JavaScript run in the page: each returns a latency in ms (performance.now()).
SLIDER_JS = """async ([key, name]) => {
  const lab = window.iwipLab;
  const slider = document.querySelector(`[data-testid="param-${name}"]`);
  const up = Number(slider.value) < 500;
  slider.value = String(Number(slider.value) + (up ? 7 : -7));
  let want = null;
  const got = new Promise((resolve) => {
    const cb = (kind, ev) => {
      if (kind === "event" && ev.kind === "set" && want !== null && ev.changes[key] === want) {
        lab.listeners.delete(cb);
        resolve(performance.now());
      }
    };
    lab.listeners.add(cb);
  });
  const t0 = performance.now();
  slider.dispatchEvent(new Event("input", { bubbles: true }));
  want = Number(document.querySelector(`[data-testid="param-${name}-value"]`).value);
  const t1 = await got;
  return t1 - t0;
}"""

PUSH_JS = """async () => {
  const lab = window.iwipLab;
  let pushStep = null;
  const got = new Promise((resolve) => {
    const cb = (kind, msg) => {
      if (kind !== "batch") return;
      const ev = (msg.events || []).find((e) => e.kind === "push");
      if (ev && pushStep === null) pushStep = ev.step;
      if (pushStep !== null && msg.first_step + msg.steps > pushStep) {
        lab.listeners.delete(cb);
        resolve(performance.now());
      }
    };
    lab.listeners.add(cb);
  });
  const t0 = performance.now();
  document.querySelector('[data-testid="disturbance-button"]').click();
  return (await got) - t0;
}"""


# A gain typed into its field and Enter; resolves to the ms until a plot frame is drawn with a
# row computed with the new value (the `set` event's time t or later).
EDIT_JS = """async ([key, name, text]) => {
  const lab = window.iwipLab;
  const field = document.querySelector(`[data-testid="param-${name}-value"]`);
  const want = Number(text);
  let tSet = null;
  let framesAtRow = null;
  const covered = () => tSet !== null && lab.ring.length > 0 && lab.ring.last("t") >= tSet - 1e-9;
  const cb = (kind, ev) => {
    if (kind === "event" && ev.kind === "set" && tSet === null && ev.changes[key] === want) tSet = ev.t;
    if (framesAtRow === null && covered()) framesAtRow = lab.stats.frames;
  };
  lab.listeners.add(cb);
  const t0 = performance.now();
  field.value = text;
  field.dispatchEvent(new KeyboardEvent("keydown", { key: "Enter", bubbles: true }));
  return await new Promise((resolve, reject) => {
    const give_up = setTimeout(() => { lab.listeners.delete(cb); reject(new Error(`no plot frame with ${key} = ${text}`)); }, 15000);
    const check = () => {
      if (framesAtRow !== null && lab.stats.frames > framesAtRow) {
        clearTimeout(give_up);
        lab.listeners.delete(cb);
        resolve(performance.now() - t0);
      } else requestAnimationFrame(check);
    };
    requestAnimationFrame(check);
  });
}"""


def median_ms(values: list[float]) -> dict[str, float]:
    """Median, 10th and 90th percentiles of ``values`` (ms)."""
    q = statistics.quantiles(values, n=10) if len(values) >= 2 else [values[0]] * 9
    return {"median": statistics.median(values), "p10": q[0], "p90": q[-1], "n": float(len(values))}


def wait_3d(page: Any, timeout: float = 30_000) -> None:
    """Wait until the page's 3D view has drawn its scene (viser's canvas with a WebGL size)."""
    page.frame_locator("[data-testid=viewer-3d]").locator("canvas[data-engine]").wait_for(timeout=timeout)
    frame = page.frame_locator("[data-testid=viewer-3d]").locator("canvas[data-engine]")
    frame.evaluate("(c) => new Promise((r) => { const t = () => (c.width > 0 ? r() : setTimeout(t, 50)); t(); })")


# a browser that has been to the lab before: the Help tool does not open by itself (web/js/help.js)
RETURNING_VISITOR = "try { localStorage.setItem('iwip-help-seen', '1'); } catch (e) {}"


def open_lab(browser: Any, lab: LabProcess, session: str, view3d: bool) -> Any:
    """A page (1440x900) on ``session`` with data flowing (a returning visitor's)."""
    page = browser.new_page(viewport=VIEWPORT)
    page.context.add_cookies([lab.browser_cookie()])
    page.context.add_init_script(RETURNING_VISITOR)
    page.goto(f"{lab.base}/?session={session}" + ("" if view3d else "&view3d=0"))
    page.wait_for_selector("body[data-ready='1']", timeout=30_000)
    page.wait_for_function("window.iwipLab.ring.length > 100", timeout=30_000)
    if view3d:
        wait_3d(page)
    return page


def first_load(browser: Any, lab: LabProcess, session: str) -> dict[str, Any]:
    """What a fresh 1440x900 page with the 3D view on ``session`` transfers (:func:`load_counted`);
    a returning visitor's (a first visit opens the Help tool, and on this short screen the 3D
    steps aside for it)."""
    page = browser.new_page(viewport=VIEWPORT)
    page.context.add_cookies([lab.browser_cookie()])
    page.context.add_init_script(RETURNING_VISITOR)
    try:
        return load_counted(page, lab, session)
    finally:
        page.close()


def load_counted(page: Any, lab: LabProcess, session: str) -> dict[str, Any]:
    """Open ``session`` with the 3D view in the fresh ``page``; the bytes transferred over HTTP
    until its plots hold the window's past and the 3D view is drawn (Chromium's encoded sizes
    with headers; data: URLs and WebSocket frames not counted), and the largest answers."""
    cdp = page.context.new_cdp_session(page)
    cdp.send("Network.enable")
    urls: dict[str, str] = {}
    sizes: dict[str, float] = {}
    cdp.on("Network.responseReceived", lambda e: urls.__setitem__(e["requestId"], e["response"]["url"]))
    cdp.on("Network.loadingFinished", lambda e: sizes.__setitem__(e["requestId"], float(e["encodedDataLength"])))
    t0 = time.monotonic()
    page.goto(f"{lab.base}/?session={session}")
    page.wait_for_selector("body[data-ready='1']", timeout=30_000)
    # the backfill has landed when the plots reach back a window before the stream's first row
    page.wait_for_function(
        "() => { const l = window.iwipLab; return l.ring.length > 100 && !l.backfilling"
        " && l.ring.last('t') - l.ring.at('t', 0) >= 0.9 * Number(document.getElementById('window').value); }",
        timeout=60_000,
    )
    wait_3d(page)
    page.wait_for_timeout(1500)  # late requests (the frame's assets)
    seconds = time.monotonic() - t0
    http = {rid: n for rid, n in sizes.items() if not urls.get(rid, "http").startswith("data:")}
    largest = sorted(http.items(), key=lambda kv: -kv[1])[:6]
    return {
        "bytes": sum(http.values()),
        "requests": len(http),
        "seconds": seconds,
        "largest": [(urls.get(rid, "?").split("?")[0].replace(lab.base, ""), n) for rid, n in largest],
    }


def gain_of(session: dict[str, Any]) -> tuple[str, float]:
    """The gain the benchmark edits on a session (its SessionInfo): the ASTW's mu, another
    controller's k1; with its value now."""
    controller = str(session["controller"])
    key = "controller.astw.mu" if controller == "astw" else f"controller.{controller}.k1"
    return key, float(session["config"][key])


def edit_samples(page: Any, samples: int, gain: tuple[str, float]) -> list[float]:
    """Typed gain (``gain``: its key and first value; typed as that value and 10 % more in
    turns) -> visible in the plots, ``samples`` times (ms)."""
    key, first = gain
    name = key.rsplit(".", 1)[1]
    values = (repr(first), repr(float(f"{first * 1.1:.6g}")))
    out = []
    for _ in range(samples):
        current = float(page.get_by_test_id(f"param-{name}-value").input_value())
        text = values[0] if abs(current - float(values[1])) < 1e-9 * max(1.0, abs(current)) else values[1]
        out.append(float(page.evaluate(EDIT_JS, [key, name, text])))
        page.wait_for_timeout(300)
    return out


def show_3d(page: Any, shown: bool) -> None:
    """Show or hide the page's 3D view with its button; wait until it is drawn (or gone) and settled."""
    if page.locator("#viewer").is_visible() != shown:
        page.get_by_test_id("toggle-3d").click()
    if shown:
        wait_3d(page)
        page.wait_for_timeout(2500)  # connected, the scene built, viser's first frames drawn
    else:
        page.wait_for_function("() => !document.getElementById('viewer').getAttribute('src')")
        page.wait_for_timeout(1000)


FPS_JS = """async (ms) => {
  const lab = window.iwipLab;
  const view3d = () => document.querySelector("[data-testid=viewer-3d]")?.contentWindow?.iwipView3d?.stats;
  const s0 = { ...lab.stats };
  const v0 = { frames: 0, renderMs: 0, messages: 0, ...view3d() };
  let raf = 0;
  let on = true;
  const tick = () => { raf++; if (on) requestAnimationFrame(tick); };
  requestAnimationFrame(tick);
  const t0 = performance.now();
  await new Promise((r) => setTimeout(r, ms));
  on = false;
  const dt = (performance.now() - t0) / 1000;
  const v1 = { frames: 0, renderMs: 0, messages: 0, ...view3d() };
  return {
    plot_fps: (lab.stats.frames - s0.frames) / dt,
    raf_fps: raf / dt,
    draw_ms: lab.stats.drawMs,
    plot_draw_ms_per_s: (lab.stats.drawTotalMs - s0.drawTotalMs) / dt,
    view3d_fps: (v1.frames - v0.frames) / dt,
    view3d_messages_per_s: (v1.messages - v0.messages) / dt,
    view3d_render_ms_per_s: (v1.renderMs - v0.renderMs) / dt,
  };
}"""


def fps_over(page: Any, seconds: float) -> dict[str, float]:
    """Over ``seconds``: plot frames redrawn per second, the page's animation-frame rate, the
    JavaScript time of the plots' draws and of viser's 3D frame callbacks (ms per s; the canvases'
    paint and the WebGL read-back come after, in Chromium's commit), the 3D's frames and scene
    messages per second."""
    return dict(page.evaluate(FPS_JS, seconds * 1000))


def run(minutes: float, samples: int, preset: str = "sim-s1-case1") -> dict[str, Any]:
    """Run every measurement on a session of ``preset``; returns the figures."""
    from playwright.sync_api import sync_playwright

    lab = start_server()
    out: dict[str, Any] = {"viewport": f"{VIEWPORT['width']}x{VIEWPORT['height']}", "preset": preset}
    try:
        with lab.client() as client:
            answer = client.post("/api/sessions", json={"preset": preset, "start": True})
            if not answer.is_success:
                raise RuntimeError(f"the lab refused a session of {preset!r}: {answer.status_code} {answer.text}")
            made = answer.json()
        sid, gain = made["id"], gain_of(made)
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium_path(), args=CHROMIUM_ARGS)
            page = open_lab(browser, lab, sid, view3d=False)
            page.wait_for_timeout(1000)
            slider = []
            for _ in range(samples):
                slider.append(float(page.evaluate(SLIDER_JS, [gain[0], gain[0].rsplit(".", 1)[1]])))
                page.wait_for_timeout(120)
            out["slider_to_stream_ms"] = median_ms(slider)
            page.get_by_test_id("disturbance-force").fill("1")
            push = []
            for _ in range(samples):
                push.append(float(page.evaluate(PUSH_JS)))
                page.wait_for_timeout(250)
            out["push_to_stream_ms"] = median_ms(push)
            page.close()
            # once the run is longer than the plot window, a new page backfills a whole window
            with lab.client() as client:
                while float(client.get(f"/api/sessions/{sid}").json()["t"]) < 25.0:
                    time.sleep(0.5)
            out["first_load"] = first_load(browser, lab, sid)
            # 3D shown and hidden in turns on one page (the machine's load drifts: the same
            # drift for both), its Hide/Show button as a user would
            page = open_lab(browser, lab, sid, view3d=True)
            fps: dict[bool, list[dict[str, float]]] = {True: [], False: []}
            edits: dict[bool, list[float]] = {True: [], False: []}
            for _ in range(ROUNDS):
                for shown in (True, False):
                    show_3d(page, shown)
                    fps[shown].append(fps_over(page, 6))
                    edits[shown] += edit_samples(page, max(2, samples // ROUNDS), gain)
            for shown, name in ((True, "shown"), (False, "hidden")):
                out[f"fps_3d_{name}"] = {k: statistics.median(f[k] for f in fps[shown]) for k in fps[shown][0]}
                out[f"fps_3d_{name}_rounds"] = [f["plot_fps"] for f in fps[shown]]
                out[f"edit_3d_{name}_ms"] = median_ms(edits[shown])
            show_3d(page, True)
            # memory over a long run, 3D view shown
            cdp = page.context.new_cdp_session(page)
            mem = []
            t_end = time.monotonic() + minutes * 60
            while True:
                cdp.send("HeapProfiler.collectGarbage")
                heap = cdp.send("Runtime.getHeapUsage")
                nodes = page.evaluate("document.getElementsByTagName('*').length")
                rows = page.evaluate("window.iwipLab.stats.rows")
                mem.append(
                    {
                        "t_s": round(minutes * 60 - (t_end - time.monotonic()), 1),
                        "heap_mb": heap["usedSize"] / 2**20,
                        "dom_nodes": nodes,
                        "rows": rows,
                    }
                )
                if time.monotonic() >= t_end:
                    break
                time.sleep(min(30.0, max(0.0, t_end - time.monotonic())))
            out["memory"] = mem
            browser.close()
    finally:
        lab.stop()
    return out


def _turns(fig: dict[str, Any], name: str) -> str:
    return " / ".join(f"{x:.1f}" for x in fig.get(f"fps_3d_{name}_rounds", []))


def _verdict(ok: bool) -> str:
    return "met" if ok else "NOT met"


def report(fig: dict[str, Any]) -> str:
    """The figures as text, with the targets."""
    s, p = fig["slider_to_stream_ms"], fig["push_to_stream_ms"]
    h, v = fig["fps_3d_hidden"], fig["fps_3d_shown"]
    eh, ev = fig["edit_3d_hidden_ms"], fig["edit_3d_shown_ms"]
    load = fig["first_load"]
    mem = fig["memory"]
    heaps = [m["heap_mb"] for m in mem]
    largest = ", ".join(f"{path} {n / 1e3:.0f} kB" for path, n in load["largest"][:4])
    lines = [
        f"IWIP Lab browser benchmark (headless Chromium, software WebGL, {fig['viewport']}, preset {fig['preset']})",
        f"  slider -> new gain in the stream: median {s['median']:.1f} ms (p10 {s['p10']:.1f}, p90 {s['p90']:.1f}, n={s['n']:.0f})   target < 50 ms",
        f"  push button -> push in the stream: median {p['median']:.1f} ms (p10 {p['p10']:.1f}, p90 {p['p90']:.1f}, n={p['n']:.0f})   target < 50 ms",
        f"  plot frame rate, 3D view hidden: {h['plot_fps']:.1f} fps (median of {_turns(fig, 'hidden')}; animation frames {h['raf_fps']:.1f}/s)",
        f"  plot frame rate, 3D view shown:  {v['plot_fps']:.1f} fps (median of {_turns(fig, 'shown')}; animation frames {v['raf_fps']:.1f}/s)"
        f"   target >= {FPS_TARGET:.0f}: {_verdict(v['plot_fps'] >= FPS_TARGET)}",
        f"    main thread, ms per s, 3D hidden / shown: plot draws {h['plot_draw_ms_per_s']:.0f} / {v['plot_draw_ms_per_s']:.0f},"
        f" 3D frames' callbacks {v['view3d_render_ms_per_s']:.0f} ({v['view3d_fps']:.1f} frames/s for"
        f" {v['view3d_messages_per_s']:.1f} scene messages/s)",
        f"  typed gain -> visible in the plots, 3D hidden: median {eh['median']:.0f} ms (p10 {eh['p10']:.0f}, p90 {eh['p90']:.0f}, n={eh['n']:.0f})",
        f"  typed gain -> visible in the plots, 3D shown:  median {ev['median']:.0f} ms (p10 {ev['p10']:.0f}, p90 {ev['p90']:.0f}, n={ev['n']:.0f})"
        f"   target <= {EDIT_TARGET_MS:.0f} ms: {_verdict(ev['median'] <= EDIT_TARGET_MS)}",
        f"  first load (3D shown, plot window backfilled): {load['bytes'] / 1e6:.2f} MB in {load['requests']} requests, {load['seconds']:.1f} s"
        f"   target < {FIRST_LOAD_TARGET / 1e6:.1f} MB: {_verdict(load['bytes'] < FIRST_LOAD_TARGET)}",
        f"    largest: {largest}",
        f"  memory over {mem[-1]['t_s'] / 60:.1f} min (3D shown, after GC): JS heap {heaps[0]:.1f} -> {heaps[-1]:.1f} MB"
        f" (min {min(heaps):.1f}, max {max(heaps):.1f}); DOM nodes {mem[0]['dom_nodes']} -> {mem[-1]['dom_nodes']}; rows received {mem[-1]['rows']}",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point: run, print the report (and the raw figures with --json)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=10.0, help="length of the memory run (default 10)")
    ap.add_argument("--samples", type=int, default=30, help="latency samples of each kind (default 30)")
    ap.add_argument("--quick", action="store_true", help="1-minute memory run, 15 samples")
    ap.add_argument(
        "--preset", default="sim-s1-case1", help="the session's preset (default sim-s1-case1; the testbed's: exp1-stw)"
    )
    ap.add_argument("--json", type=Path, help="also write the raw figures to this file")
    args = ap.parse_args(argv)
    minutes, samples = (1.0, 15) if args.quick else (args.minutes, args.samples)
    fig = run(minutes, samples, preset=args.preset)
    print(report(fig))
    if args.json:
        args.json.write_text(json.dumps(fig, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

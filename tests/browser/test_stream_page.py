"""The page on the compact stream (issue 12, item 7): binary frames with only the plotted
columns, decoded into the plots' ring without losing or altering a sample."""

from __future__ import annotations

import math
from typing import Any

from sim_core import Simulation
from sim_core.config.presets import load_preset
from sim_core.config.readings import reading_overrides
from sim_core.engine import layout as Lo

from .conftest import LabServer, new_session, session_info

STATUS_KEYS = ["t", "step", "state", "speed", "rtf", "lag", "jitter", "resyncs", "saturated", "reason"]
STATUS_KEYS += ["diverged_t", "fallen", "fallen_t", "clients", "metrics"]  # docs/api.md, Status
WATCH_STATUS_JS = """() => {
  // keep the newest batch's Status as the stream hands it to the page (decoded from the binary frame)
  const s = window.iwipLab.stream, inner = s.h.onBatch;
  s.h.onBatch = (msg) => { if (msg.status) window.__batchStatus = msg.status; inner(msg); };
}"""
RING_JS = """async () => {
  // pushColumns (the binary batches) against push (row by row): same ring, across wrap-arounds
  const { Ring } = await import('/js/ring.js');
  const bad = [];
  for (const sizes of [[5, 3, 20, 1, 17, 40, 2], [16, 16, 16], [100], [0, 3, 0, 15]]) {
    const a = new Ring(['t', 'x'], 16), b = new Ring(['t', 'x'], 16);
    let k = 0;
    for (const n of sizes) {
      const rows = [], t = new Float64Array(n), x = new Float64Array(n);
      for (let i = 0; i < n; i++, k++) { rows.push([k, -k]); t[i] = k; x[i] = -k; }
      a.push(rows, { t: 0, x: 1 });
      b.pushColumns({ t, x }, n);
      if (a.length !== b.length || a.total !== b.total) bad.push([sizes, n, 'length']);
      for (let i = 0; i < a.length; i++) if (a.at('t', i) !== b.at('t', i) || a.at('x', i) !== b.at('x', i)) bad.push([sizes, n, i]);
    }
  }
  return bad;
}"""


def test_the_page_plots_exact_samples_from_binary_frames_of_its_columns(lab: LabServer, open_page: Any) -> None:
    sid = new_session(lab, preset="sim-s1-case1")  # paused at t = 0: the stream brings every row
    page, console = open_page(f"{lab.base}/?session={sid}&view3d=0")
    page.wait_for_function("window.iwipLab.stream && window.iwipLab.stream.columns.length > 0")
    page.evaluate(WATCH_STATUS_JS)
    with lab.client() as client:
        assert client.post(f"/api/sessions/{sid}/control", json={"action": "step", "steps": 1500}).status_code == 200
    page.wait_for_function("window.iwipLab.ring.length >= 1500", timeout=15_000)
    got = page.evaluate(
        """() => { const lab = window.iwipLab, r = lab.ring;
          const cols = Object.fromEntries(r.names.map((n) => [n, Array.from({length: r.length}, (_, i) => r.at(n, i))]));
          return { url: lab.stream.ws.url, columns: lab.stream.columns, frames: lab.stream.frames,
                   missed: lab.stats.missed, names: r.names, cols }; }"""
    )
    assert "format=binary" in got["url"] and "max_rate=1000" in got["url"]
    assert got["columns"] == got["names"]  # the stream carries the plotted columns, nothing else
    assert got["frames"]["binary"] > 0 and got["missed"] == 0
    info = session_info(lab, sid)
    assert info["step"] == 1500
    reading = info["reading"]  # an independent run of the same preset under the same reading
    twin = Simulation(
        {**load_preset("sim-s1-case1").overrides, **reading_overrides(reading, "sim-s1-case1")},
        preset="sim-s1-case1",
        reading=reading,
    )
    twin.step(1500)
    for name in got["names"]:  # every sample exact (NaN, e.g. no motor voltage, as NaN)
        want = twin.log[:, Lo.L[name]].tolist()
        have = got["cols"][name]
        assert len(have) == 1500
        assert all(a == b or (math.isnan(a) and math.isnan(b)) for a, b in zip(have, want, strict=True)), name
    assert page.evaluate(RING_JS) == []
    # the Status the page decodes from the binary frames' status block is the server's, null where null
    page.wait_for_function("window.__batchStatus && window.__batchStatus.step === 1500")
    decoded = page.evaluate("window.__batchStatus")
    assert decoded == {k: info[k] for k in decoded} and set(decoded) == set(STATUS_KEYS)
    assert decoded["metrics"]["samples"] == 1500 and decoded["state"] == "paused" and decoded["reason"] is None
    assert page.locator("#status-state").text_content() == "paused"
    assert page.locator("#metrics-ise").text_content() not in ("", "–")
    with lab.client() as client:  # running: the page shows the achieved real-time factor
        assert client.post(f"/api/sessions/{sid}/control", json={"action": "start"}).status_code == 200
        page.wait_for_function(
            "window.__batchStatus.state === 'running' && window.__batchStatus.rtf > 0.5", timeout=60_000
        )
        assert page.locator("#status-state").text_content() == "running"
        # a number, about real time (how close to 1 under load: ./lab bench classroom)
        assert 0.0 < float(page.locator("#status-rtf").text_content() or "nan") < 2.0
        assert client.post(f"/api/sessions/{sid}/control", json={"action": "pause"}).status_code == 200
    page.wait_for_function("window.__batchStatus.state === 'paused'")
    info = session_info(lab, sid)
    page.wait_for_function(f"window.__batchStatus.step === {info['step']}")
    decoded = page.evaluate("window.__batchStatus")
    assert decoded == {k: info[k] for k in STATUS_KEYS}
    assert isinstance(decoded["saturated"], bool) and isinstance(decoded["fallen"], bool)  # (0 == False in Python)
    assert console.errors == []

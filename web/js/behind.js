// Plots never silently behind (issue 30): on a slow link the stream's frames pile up in the
// browser and the plots fall further and further behind the present while the 3D (a small
// pose) keeps up. Every CHECK_MS this module asks the session where it is now (GET .../view:
// `t_now`, a few bytes) and compares it with the newest row the plots hold. More than
// BEHIND_S of wall time behind at CHECKS_BEHIND checks in a row: the page says so (#stream-behind), drops the backlog and
// jumps to the present (latest wins): a fresh stream, at half the rows per simulated second
// or fewer, as many as the link brought (LINK_SHARE of them) (down to MIN_RATE), its window refilled decimated, a gap marker on the plots where rows
// were skipped. The rate stays thinned (and the notice shown) for the page's life.

import { api, sessionPath } from "./api.js";

export const BEHIND_S = 1; // wall s behind the present that count as behind
export const CHECK_MS = 1500; // how often to ask the session's time
export const MIN_RATE = 50; // Hz of simulation time: the thinnest stream
export const CHECKS_BEHIND = 2; // checks in a row behind before the jump (a busy page catches up)
export const SETTLE_MS = 5000; // no check for this long after a hello, reset or fork (the window refills)
// the share of the bytes per second a stream that fell behind brought that its successor asks
// for: each frame's header and status block weigh more in a thinner stream (measured at
// 400 kbit/s: 1000 Hz brings 30 kB/s; 100 Hz keeps up)
const LINK_SHARE = 0.3;

/**
 * Watch the page `lab` (window.iwipLab). `restart(rate)` replaces the stream by one of at most
 * `rate` rows per simulated second (web/js/main.js); `rate()` is the current one.
 */
export function initBehind(lab, { restart, rate }) {
  const note = document.getElementById("stream-behind");
  const gaps = []; // [{t, text}] skipped spans of this run, marked again after each hello
  let asking = false;
  let jumps = 0;
  let seen = null; // {stream, bytes, rows, at}: the stream's counters at the last check
  let behindChecks = 0; // checks in a row that found the plots behind
  let settledAt = 0; // performance.now() before which no check counts

  lab.listeners.add((kind) => {
    if (kind === "hello" || kind === "reset" || kind === "fork") {
      settledAt = performance.now() + SETTLE_MS;
      behindChecks = 0;
    }
    if (kind === "reset") gaps.length = 0;
    if (kind === "hello" || kind === "reset") for (const g of gaps) lab.plots.addEvent({ kind: "gap", t: g.t, text: g.text });
  });

  /** Rows per simulated second the link carries (LINK_SHARE of what it brought since the last
   * check, as rows of the size it brought), or Infinity before two checks of one stream. */
  function fits(speed) {
    const s = lab.stream;
    const now = { stream: s, bytes: s.bytes, rows: s.rows, at: performance.now() };
    const last = seen;
    seen = now;
    if (!last || last.stream !== s || now.rows <= last.rows || now.at <= last.at) return Infinity;
    const bytesPerS = ((now.bytes - last.bytes) * 1000) / (now.at - last.at);
    const bytesPerRow = (now.bytes - last.bytes) / (now.rows - last.rows);
    return (LINK_SHARE * bytesPerS) / bytesPerRow / speed;
  }

  async function check() {
    const st = lab.status;
    if (asking || lab.backfilling || !lab.stream || lab.stream.ws?.readyState !== WebSocket.OPEN || !st || document.hidden) return;
    if (performance.now() < settledAt) return;
    asking = true;
    try {
      const view = await api("GET", sessionPath(lab.session, "/view"));
      const now = Number(view.t_now);
      const speed = st.speed > 0 ? st.speed : 1;
      const behind = (now - lab.tLatest) / speed; // wall s
      lab.behind = { at: performance.now(), seconds: behind, tNow: now, tPlots: lab.tLatest };
      behindChecks = behind > BEHIND_S && !lab.backfilling ? behindChecks + 1 : 0;
      if (behindChecks < CHECKS_BEHIND) {
        if (!behindChecks) fits(speed); // the counters of a check in step: the link's pace at the next one
        return;
      }
      behindChecks = 0;
      jumps++;
      const thinner = Math.max(MIN_RATE, Math.round(Math.min(rate() / 2, fits(speed))));
      const text = `gap: the plots were ${behind.toFixed(1)} s behind; jumped to the present (t = ${now.toFixed(2)} s)`;
      gaps.push({ t: now, text });
      lab.plots.addEvent({ kind: "gap", t: now, text }); // and again after the new stream's hello
      note.textContent =
        `Slow link: the plots fell ${behind.toFixed(1)} s behind and jumped to the present` +
        ` (${jumps}×); they now show ${thinner} samples per simulated second.`;
      note.title = "the rows in between are skipped (a grey gap marker on the plots); the CSV export still has every row";
      note.hidden = false;
      lab.stats.jumps = jumps;
      restart(thinner);
    } catch (err) {
      console.warn("could not read the session's time:", err);
    } finally {
      asking = false;
    }
  }
  setInterval(check, CHECK_MS);
}

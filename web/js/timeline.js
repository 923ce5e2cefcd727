// The timeline (issue 10 item 1): look at any moment of the run, play it back, resume from there.
//
// Paused, the time slider (or a step key) sets the page's view time: every plot shows the
// window ending at that moment, and the server's 3D scene draws the live pendulum there
// (PUT /api/sessions/{id}/view). Rows the page no longer holds (older than its plot ring)
// come from the server (the session's rows endpoint, which reaches back through the run
// library). Play back runs the view time forward at 0.1x-10x of simulated time per wall
// second. "Resume from here" forks the run at the view time (POST .../fork): the run goes on
// from that state with the gains set now; the discarded future is kept in the run library.
//
// Keys (not while typing in a field): ← / → 0.1 s, Shift+← / Shift+→ 1 s, , / . one control
// step, p play back / stop, Home the start, End back to live.

import { api, ApiError, sessionPath } from "./api.js";
import { loadPast } from "./backfill.js";
import { Ring } from "./ring.js";

const RATES = [0.1, 0.25, 0.5, 1, 2, 5, 10]; // playback speed, simulated s per wall s
const FETCH_MARGIN = 10; // s fetched beyond the plot window either side, so playback and small steps need no new request
const MAX_POINTS = 6000; // rows asked for one fetched segment (the server decimates beyond that)
const VIEW_PERIOD = 33; // ms at least between two view-time requests (the 3D view draws at about 30 Hz)

const $ = (id) => document.getElementById(id);

function el(tag, attrs = {}, text = "") {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "testid") e.dataset.testid = v;
    else e.setAttribute(k, v);
  }
  if (text) e.textContent = text;
  return e;
}

/** Rows of the session in [t0, t1] (s) as a Ring of `columns` (every k-th step, k as small as fits MAX_POINTS). */
async function fetchSegment(session, t0, t1, columns, names) {
  const batch = await loadPast(session, { t0, t1, columns, names, maxPoints: MAX_POINTS });
  const ring = new Ring(columns, Math.max(16, batch.n));
  ring.pushColumns(batch.cols, batch.n);
  return ring;
}

/** Positions [i0, i1) of `ring` with t in [t0, t1]. */
function span(ring, t0, t1) {
  return [ring.lowerBound(t0), ring.upperBound(t1)];
}

export function initTimeline(lab, { getWindow, control, toast }) {
  const root = $("timeline");
  if (!root) return null;
  const head = el("div", { class: "card-head" });
  head.append(el("h2", {}, "Timeline"), el("span", { class: "spacer" }));
  const badge = el("span", { class: "timeline-badge live", testid: "timeline-mode" }, "live");
  head.append(badge);
  const slider = el("input", {
    type: "range",
    min: "0",
    max: "0",
    step: "any",
    value: "0",
    class: "timeline-slider",
    testid: "timeline-slider",
    "aria-label": "view time (s)",
  });
  const readout = el("span", { class: "timeline-time", testid: "timeline-time" }, "live");
  const btn = (id, label, title) => el("button", { type: "button", testid: `timeline-${id}`, title, class: "small" }, label);
  const back1 = btn("back-1s", "−1 s", "1 s back (Shift+←)");
  const back01 = btn("back-01s", "−0.1 s", "0.1 s back (←)");
  const backStep = btn("back-step", "−1 step", "one control step back (,)");
  const play = btn("play", "▶ Play", "play back from the view time (p)");
  const fwdStep = btn("fwd-step", "+1 step", "one control step on (.)");
  const fwd01 = btn("fwd-01s", "+0.1 s", "0.1 s on (→)");
  const fwd1 = btn("fwd-1s", "+1 s", "1 s on (Shift+→)");
  const rate = el("select", { testid: "timeline-rate", "aria-label": "playback speed" });
  for (const r of RATES) rate.append(new Option(`${r}×`, String(r), r === 1, r === 1));
  const live = btn("live", "Live", "back to the run's present (End)");
  const resume = el(
    "button",
    { type: "button", testid: "timeline-resume", class: "accent", title: "fork the run here and go on with the gains set now (the discarded future is kept in the run library)" },
    "Resume from here",
  );
  const row1 = el("div", { class: "timeline-row" });
  row1.append(slider, readout);
  const row2 = el("div", { class: "timeline-row buttons" });
  row2.append(back1, back01, backStep, play, fwdStep, fwd01, fwd1, rate, live, resume);
  const help = el(
    "p",
    { class: "muted small", testid: "timeline-help" },
    "",
  );
  help.innerHTML =
    "pause and drag to look at any moment (3D and plots) · keys: <kbd>←</kbd>/<kbd>→</kbd> 0.1 s · <kbd>Shift</kbd>+<kbd>←</kbd>/<kbd>→</kbd> 1 s · <kbd>,</kbd>/<kbd>.</kbd> one control step · <kbd>p</kbd> play back · <kbd>Home</kbd> start · <kbd>End</kbd> live";
  root.replaceChildren(head, row1, row2, help);

  const tl = {
    t: null, // view time (s), null: live
    playing: false,
    rate: 1,
    segment: null, // {t0, t1, ring} rows fetched from the server
    fetching: null, // the wanted [t0, t1] being fetched
    sent: undefined, // last view time the server has
    sending: false,
    forks: 0,
    version: 0, // bumps when the view changes (the drawing loop redraws)
    lastFrame: 0,
    lastSent: -Infinity, // performance.now() of the last view-time request
    timer: 0,
  };
  lab.timeline = tl;
  lab.viewT = null;

  const dt = () => Number(lab.config["sim.dt"]) || 1e-3;
  const tNow = () => (typeof lab.status?.t === "number" ? lab.status.t : lab.tLatest || 0);
  const notify = () => {
    for (const cb of lab.listeners) {
      try {
        cb("view", { t: tl.t });
      } catch (err) {
        console.warn("view listener failed", err);
      }
    }
  };

  function show() {
    const end = tNow();
    slider.max = String(end);
    slider.step = String(dt());
    if (document.activeElement !== slider || tl.t === null) slider.value = String(tl.t === null ? end : tl.t);
    const viewing = tl.t !== null;
    badge.textContent = viewing ? (tl.playing ? "playing back" : "past") : "live";
    badge.className = `timeline-badge ${viewing ? "past" : "live"}`;
    readout.textContent = viewing ? `t = ${tl.t.toFixed(3)} s of ${end.toFixed(3)} s` : `live · t = ${end.toFixed(3)} s`;
    resume.disabled = !viewing || lab.status?.state === "running";
    live.disabled = !viewing;
    play.textContent = tl.playing ? "❚❚ Stop" : "▶ Play";
  }

  /** Tell the server the view time (one request at a time, the newest value wins). */
  async function sendView() {
    if (tl.sending || tl.sent === tl.t) return;
    const wait = tl.lastSent + VIEW_PERIOD - performance.now();
    if (wait > 0) {
      if (!tl.timer) tl.timer = setTimeout(() => ((tl.timer = 0), sendView()), wait);
      return;
    }
    tl.sending = true;
    tl.lastSent = performance.now();
    const t = tl.t;
    try {
      await api("PUT", sessionPath(lab.session, "/view"), { t });
      tl.sent = t;
    } catch (err) {
      tl.sent = undefined;
      if (!(err instanceof ApiError && err.status === 409)) console.warn("view time not set:", err);
    } finally {
      tl.sending = false;
    }
    if (tl.sent !== tl.t && tl.sent !== undefined) sendView();
  }

  /** The rows the plots need for the window ending at t: fetched when the page's ring lacks them. */
  function ensureRows(t) {
    const win = getWindow();
    const t0 = Math.max(0, t - win);
    const ring = lab.ring;
    const ringFirst = ring.length ? ring.at("t", 0) : Infinity;
    if (ring.length && (ringFirst <= t0 + 0.5 * dt() || ringFirst <= dt())) return;
    const seg = tl.segment;
    if (seg && seg.ring.names !== ring.names) tl.segment = null; // other signals picked: fetch them
    else if (seg && seg.t0 <= t0 && t <= seg.t1) return;
    const want = [Math.max(0, t0 - FETCH_MARGIN), Math.min(tNow(), t + FETCH_MARGIN * Math.max(1, tl.rate))];
    if (tl.fetching && tl.fetching[0] <= t0 && t <= tl.fetching[1]) return;
    tl.fetching = want;
    const session = lab.session;
    const names = lab.stream?.allColumns?.length ? lab.stream.allColumns : ring.names;
    fetchSegment(session, want[0], want[1], ring.names, names).then(
      (ringOut) => {
        if (tl.fetching !== want) return;
        tl.segment = { t0: want[0], t1: want[1], ring: ringOut };
        tl.fetching = null;
        tl.version++;
      },
      (err) => {
        if (tl.fetching === want) tl.fetching = null;
        console.warn("could not load the past rows:", err);
      },
    );
  }

  /** Zoomed in time (scope tools) and the moment left the zoomed span: pan it to end there. */
  function followZoom(t) {
    const z = lab.plots?.zoom;
    if (!z || (t >= z[0] && t <= z[1])) return;
    const width = z[1] - z[0];
    lab.plots.zoomX(t < z[0] ? [t, t + width] : [t - width, t]);
  }

  async function setView(t, { pause = true } = {}) {
    if (t === null) return goLive();
    if (pause && lab.status?.state === "running") {
      tl.t = tNow(); // hold the picture while the pause is on its way
      const info = await control("pause");
      if (!info) return;
    }
    const end = tNow();
    const step = dt();
    t = Math.min(end, Math.max(0, Math.round(t / step) * step));
    if (tl.t === null) tl.sent = undefined;
    moveTo(t);
  }

  /** Show moment ``t`` (s) everywhere: plots, their zoom, the readout, the server's 3D, listeners. */
  function moveTo(t) {
    tl.t = t;
    lab.viewT = t;
    tl.version++;
    ensureRows(t);
    followZoom(t);
    show();
    sendView();
    notify();
  }

  function goLive() {
    tl.playing = false;
    const was = tl.t;
    tl.t = null;
    lab.viewT = null;
    tl.segment = null;
    tl.version++;
    show();
    if (was !== null) {
      if (tl.sent === undefined) tl.sent = NaN; // unknown: tell the server again
      sendView(); // through the same queue, so that no earlier view time lands after it
      notify();
    }
  }

  function nudge(seconds) {
    const base = tl.t === null ? tNow() : tl.t;
    return setView(base + seconds);
  }

  function togglePlay() {
    if (tl.playing) {
      tl.playing = false;
      show();
      return;
    }
    const start = tl.t === null || tl.t >= tNow() - 0.5 * dt() ? 0 : tl.t; // from the start when at the present
    setView(start).then(() => {
      if (tl.t === null) return;
      tl.playing = true;
      tl.lastFrame = performance.now();
      show();
    });
  }

  async function resumeHere() {
    if (tl.t === null) return null;
    const t = tl.t;
    resume.disabled = true;
    try {
      const out = await api("POST", sessionPath(lab.session, "/fork"), { t, start: true });
      tl.forks++;
      goLive();
      return out;
    } catch (err) {
      const msg = err instanceof ApiError ? err.message : String(err);
      toast(`Resume from here failed: ${msg}`);
      show();
      return null;
    }
  }

  /** Called by the drawing loop each animation frame: what to draw, or null when live. */
  tl.source = (now) => {
    if (tl.t === null) return null;
    if (tl.playing) {
      const wall = (now - tl.lastFrame) / 1000;
      tl.lastFrame = now;
      const end = tNow();
      let t = tl.t + wall * tl.rate;
      if (t >= end) {
        t = end;
        tl.playing = false;
      }
      moveTo(t);
    }
    const t = tl.t;
    const win = getWindow();
    const t0 = Math.max(0, t - win);
    let ring = lab.ring;
    const seg = tl.segment;
    const inRing = ring.length && (ring.at("t", 0) <= t0 + 0.5 * dt() || ring.at("t", 0) <= dt());
    if (!inRing && seg && seg.ring.names === ring.names && seg.t0 <= t0 + 1e-9) ring = seg.ring;
    const [i0, i1] = span(ring, t0, t + 1e-9);
    return { ring: ring.slice(i0, i1), tEnd: t, version: `${tl.version}:${ring.version}:${win}` };
  };
  tl.setView = setView;
  tl.goLive = goLive;
  tl.resume = resumeHere;
  tl.togglePlay = togglePlay;

  // ---------------------------------------------------------------- wiring
  slider.addEventListener("input", () => setView(Number(slider.value)));
  slider.addEventListener("keydown", (e) => {
    if (e.ctrlKey || e.metaKey || e.altKey) return;
    // the timeline's keys, not the range's own steps (which would be one pixel's worth of time)
    if (onKey(e) || ["ArrowUp", "ArrowDown", "PageUp", "PageDown"].includes(e.key)) e.preventDefault();
  });
  back1.addEventListener("click", () => nudge(-1));
  back01.addEventListener("click", () => nudge(-0.1));
  backStep.addEventListener("click", () => nudge(-dt()));
  fwdStep.addEventListener("click", () => nudge(dt()));
  fwd01.addEventListener("click", () => nudge(0.1));
  fwd1.addEventListener("click", () => nudge(1));
  play.addEventListener("click", togglePlay);
  rate.addEventListener("change", () => {
    tl.rate = Number(rate.value);
  });
  live.addEventListener("click", goLive);
  resume.addEventListener("click", resumeHere);

  function onKey(e) {
    const k = e.key;
    if (k === "ArrowLeft" || k === "ArrowRight") nudge((k === "ArrowLeft" ? -1 : 1) * (e.shiftKey ? 1 : 0.1));
    else if (k === "," || k === "<") nudge(-dt());
    else if (k === "." || k === ">") nudge(dt());
    else if (k === "p" || k === "P") togglePlay();
    else if (k === "Home") setView(0);
    else if (k === "End") goLive();
    else return false;
    return true;
  }
  document.addEventListener("keydown", (e) => {
    if (e.ctrlKey || e.metaKey || e.altKey || e.target === slider) return;
    const t = e.target;
    const typing = t instanceof HTMLElement && (t.isContentEditable || ["INPUT", "SELECT", "TEXTAREA"].includes(t.tagName));
    if (typing) return; // a focused gain slider keeps its own arrow keys
    if (onKey(e)) e.preventDefault();
  });

  lab.listeners.add((kind, payload) => {
    if (kind === "reset") goLive();
    else if (kind === "batch") {
      // started by any means (Start, space, another page): the present again
      if (tl.t !== null && payload?.status?.state === "running") goLive();
      else show();
    }
  });
  show();
  return tl;
}

// IWIP Lab's page: wires the API, the stream, the plots, the parameter panels and the 3D view.

import { api, ApiError, joinShared, sessionFromUrl, sessionPath } from "./api.js";
import { fmt, ParamPanel, Patcher } from "./params.js";
import { PLOT_COLUMNS, Plots } from "./plots.js";
import { initScope } from "./scope_page.js";
import { initRuns } from "./runs.js";
import { Ring } from "./ring.js";
import { Stream } from "./stream.js";
import { BACKFILL_POINTS, loadPast } from "./backfill.js";
import { initBehind } from "./behind.js";
import { initCExport } from "./cexport.js";
import { initCompare } from "./compare.js";
import { initGhosts, PAGE_ID } from "./ghosts.js";
import { initAnalysis } from "./analysis.js";
import { initWizard } from "./wizard.js";
import { initGains } from "./gains.js";
import { initImports } from "./imports.js";
import { initLayout } from "./layout.js";
import { initTimeline } from "./timeline.js";
import { initCsvExport } from "./csv_export.js";
import { initRevealUnlocked, initShortScreen } from "./short_screen.js";
import { initPhoneViews } from "./phone_views.js";
import { initHelp } from "./help.js";
import { initSystemSelect } from "./system_names.js";

const $ = (id) => document.getElementById(id);
const MAX_WINDOW = 30; // s, the longest plot window
// The stream's compact form: binary frames with the plotted columns only, at most MAX_RATE
// rows per simulated second (every row at the usual 1 ms and slower; docs/api.md).
const MAX_RATE = 1000; // Hz of simulation time
const PLANT_KEYS = ["uncertainty.dI", "uncertainty.dm0"];

/** Everything the page knows; exposed as `window.iwipLab` for tests and the benchmark. */
const lab = {
  session: sessionFromUrl(),
  info: null, // SessionInfo
  config: {},
  status: null,
  controllers: [],
  presets: [],
  readings: [],
  paramSpecs: {},
  ring: new Ring(PLOT_COLUMNS, 30000),
  plots: null,
  stream: null,
  events: [], // last events seen in the stream (bounded)
  listeners: new Set(), // (kind, payload) callbacks: "event", "batch", "reset"
  stats: { frames: 0, fps: 0, drawMs: 0, drawTotalMs: 0, batches: 0, rows: 0, missed: 0 }, // drawTotalMs: the plots' draws, total
  tLatest: 0,
  receivedAt: 0, // performance.now() of the last batch with rows
  backfilling: false, // the plot window's past is being loaded
  streamRate: MAX_RATE, // rows per simulated second asked of the stream (thinned on a slow link: behind.js)
};
window.iwipLab = lab;

function emit(kind, payload) {
  for (const cb of lab.listeners) {
    try {
      cb(kind, payload);
    } catch (err) {
      console.warn("listener failed", err);
    }
  }
}

// ------------------------------------------------------------------ small UI helpers
let toastTimer = 0;
function toast(msg, kind = "error") {
  const t = $("toast");
  t.textContent = msg;
  t.className = `toast ${kind}`;
  t.hidden = false;
  clearTimeout(toastTimer);
  toastTimer = setTimeout(() => (t.hidden = true), kind === "error" ? 6000 : 2500);
}

async function call(method, path, body) {
  try {
    return await api(method, path, body);
  } catch (err) {
    toast(err instanceof ApiError ? err.message : `request failed: ${err.message || err}`);
    throw err;
  }
}

/** Run control; resolves to the SessionInfo, or null when refused (the toast says why). */
function control(action, extra = {}) {
  return call("POST", sessionPath(lab.session, "/control"), { action, ...extra }).then(
    (info) => {
      applyInfo(info);
      return info;
    },
    () => null,
  );
}


/** How a session's reason about its recording begins (server/runs/recorder.py: RECORDING). */
const RECORDING = "recording ";
/** How a restored session's reason begins (server/runs/restore.py: NOTE, HANDED_OVER_NOTE). */
const RESTORED = "restored after ";

/** The banner under the top bar: a diverged or fallen run (with its recovery actions), a
 * recording that stopped (the run library's writes fail) or a session that is gone. */
let bannerKind = null;
function showBanner(title, reason, withReset, kind = "diverged") {
  bannerKind = kind;
  $("banner").querySelector("strong").textContent = title;
  $("banner-reason").textContent = reason;
  $("banner").dataset.kind = kind;
  for (const id of ["banner-reset", "banner-reset-preset", "banner-undo"]) if ($(id)) $(id).hidden = !withReset;
  if ($("banner-undo")) {
    $("banner-undo").disabled = !lab.gainHistory?.canUndo;
    $("banner-undo").title = lab.gainHistory?.describeUndo() ?? "";
  }
  $("banner").hidden = false;
}
function hideBanner() {
  bannerKind = null;
  $("banner").hidden = true;
}

// ------------------------------------------------------------------ parameters
const patcher = new Patcher(
  (changes) => {
    emit("patching", changes); // (the stability panel then waits for the answer, not for the stream's event)
    return api("PATCH", sessionPath(lab.session, "/params"), changes);
  },
  (changes, answer) => {
    for (const key of Object.keys(changes)) {
      gainPanel.clearError(key);
      plantPanel.clearError(key);
    }
    const applied = { ...(answer?.applied || {}), ...(answer?.pending || {}) };
    Object.assign(lab.config, answer?.applied || {});
    if (lab.info) lab.info.pending = { ...(lab.info.pending || {}), ...(answer?.pending || {}) }; // next-reset values
    gainPanel.update(applied);
    plantPanel.update(applied);
    markPending();
    if ("push.force" in applied) $("push-force").value = applied["push.force"];
    emit("patched", answer); // in effect now (the stability panel refreshes at once)
  },
  (changes, err) => {
    const msg = err instanceof ApiError ? err.message : String(err);
    for (const key of Object.keys(changes)) {
      gainPanel.error(key, msg);
      plantPanel.error(key, msg);
      gainPanel.update({ [key]: lab.config[key] });
      plantPanel.update({ [key]: lab.config[key] });
    }
    toast(msg);
  },
);
const onParam = (key, value, source) => {
  lab.gains?.edited(key, value, source === "slider"); // undo/redo history (web/js/gains.js)
  patcher.set(key, value);
};
const presetValue = (spec) => lab.gains?.presetValue(spec.key) ?? spec.default; // ↺ goes to the preset's
const gainPanel = new ParamPanel($("params"), onParam, presetValue);
const plantPanel = new ParamPanel($("plant-params"), onParam, presetValue);

function buildParamPanels() {
  const name = lab.config["controller.name"];
  const ctrl = lab.controllers.find((c) => c.name === name);
  $("gains-controller").textContent = ctrl ? `· ${ctrl.title}` : "";
  gainPanel.build(ctrl ? ctrl.params : [], lab.config);
  plantPanel.build(
    PLANT_KEYS.map((k) => lab.paramSpecs[k]).filter(Boolean),
    lab.config,
  );
  gainPanel.name = name;
  markPending();
}

/** The rows whose change waits for the next reset: their "at reset" badge says it is pending. */
function markPending() {
  const pending = lab.info?.pending || {};
  for (const panel of [gainPanel, plantPanel]) {
    for (const [key, row] of panel.rows) {
      const badge = row.root?.querySelector(".badge.at-reset");
      const on = key in pending;
      row.root?.classList.toggle("pending", on);
      if (!badge) continue;
      badge.textContent = on ? "at reset: pending" : "at reset";
      badge.title = on ? `changed to ${fmt(pending[key])}: takes effect at the next reset (↺ Reset)` : "takes effect at the next reset";
    }
  }
}

/** The preset menu from GET /api/presets again, keeping the selection, when the list changed. */
async function refreshPresets() {
  const presets = await call("GET", "/api/presets");
  const names = (list) => list.map((p) => `${p.name}\u0000${p.title || ""}`).join("\n");
  if (!Array.isArray(presets) || names(presets) === names(lab.presets)) return;
  lab.presets = presets;
  const chosen = $("preset").value;
  $("preset").replaceChildren(...presets.map((p) => new Option(p.title ? `${p.name} — ${p.title}` : p.name, p.name)));
  $("preset").value = chosen;
}

// ------------------------------------------------------------------ session state
function applyConfig(config) {
  if (!config) return;
  const oldController = lab.config["controller.name"];
  lab.config = { ...config };
  if (config["controller.name"] !== oldController || gainPanel.name !== config["controller.name"]) buildParamPanels();
  else {
    gainPanel.update(config);
    plantPanel.update(config);
  }
  $("controller").value = config["controller.name"];
  if ($("controller-backend")) $("controller-backend").value = config["controller.backend"] ?? "kernel";
  if (document.activeElement !== $("push-force")) $("push-force").value = config["push.force"];
  for (const [id, key] of [["push-height", "push.height"], ["push-duration", "push.duration"]]) {
    if (document.activeElement !== $(id)) $(id).value = config[key];
  }
  const dt = Number(config["sim.dt"]) || 1e-3;
  // rows per simulated second: 1/dt, or about MAX_RATE plus each batch's newest row when decimated
  lab.ring.resize(Math.ceil(MAX_WINDOW * Math.min(1 / dt, 2 * MAX_RATE)) + 64);
  lab.plots?.configure(config);
}

function applyInfo(info) {
  if (!info) return;
  lab.info = info;
  markPending();
  if (info.preset) {
    $("preset").value = info.preset;
    const p = lab.presets.find((x) => x.name === info.preset);
    $("preset-description").textContent = p ? p.description : "";
  }
  if (info.reading) {
    $("reading").value = info.reading;
    const r = lab.readings.find((x) => x.name === info.reading);
    $("reading-description").textContent = r ? `Reading: ${r.title}.` : "";
    $("reading-description").title = r ? r.rationale : "";
  }
  applyConfig(info.config);
  applyStatus(info);
  emit("info", info);
}

function num(v, digits = 4) {
  return typeof v === "number" && Number.isFinite(v) ? fmt(+v.toPrecision(digits)) : "–";
}

function applyStatus(st) {
  if (!st) return;
  lab.status = st;
  $("status-time").textContent = typeof st.t === "number" ? st.t.toFixed(3) : "–";
  const state = $("status-state");
  const fallen = !!st.fallen && st.state !== "diverged"; // fallen: down but not diverged (server/sessions/fallen.py)
  state.textContent = fallen ? `fallen · ${st.state}` : st.state || "–";
  state.className = `state ${fallen ? "fallen" : st.state || ""}`;
  state.title = fallen ? `fallen at t = ${num(st.fallen_t)} s` : st.reason || ""; // why it is not running (e.g. restored)
  $("status-rtf").textContent = num(st.rtf, 3);
  $("metrics-rtf").textContent = num(st.rtf, 3);
  $("status-lag").textContent = typeof st.lag === "number" ? `${(st.lag * 1000).toFixed(1)} ms` : "–";
  $("status-sat").hidden = !st.saturated;
  const m = st.metrics || {};
  $("metrics-ise").textContent = num(m.ise);
  $("metrics-iae").textContent = num(m.iae);
  const unsettled = m.settling_time === null || m.settling_time === undefined;
  $("metrics-settling").textContent = unsettled ? "not yet" : num(m.settling_time);
  $("metrics-settling").nextElementSibling.hidden = unsettled; // "not yet", not "not yet s"
  $("metrics-peak").textContent = num(m.peak_tau);
  $("metrics-chattering").textContent = num(m.chattering);
  $("metrics-chattering-cmd").textContent = num(m.chattering_cmd);
  const volts = lab.config["actuator.motor"] === true && lab.config["actuator.command"] === "voltage";
  $("metrics-chattering-cmd-unit").textContent = volts ? "V/s" : "N m/s";
  $("start").disabled = st.state === "running" || st.state === "diverged";
  $("pause").disabled = st.state !== "running";
  $("step").disabled = st.state === "diverged";
  if (st.state === "diverged") {
    if (bannerKind !== "diverged") showBanner("The run diverged.", st.reason || "", true);
  } else if (fallen) {
    const why = `|θ1| stayed more than 90° from the upright for 0.5 s (at t = ${num(st.fallen_t)} s); the run goes on, it did not diverge.`;
    if (bannerKind !== "fallen") showBanner("The pendulum has fallen.", why, true, "fallen");
  } else if (st.reason?.startsWith(RECORDING)) {
    // the run library's writes fail, or the run lost rows (server/runs/recorder.py: SessionRecorder.problem)
    const title = st.reason.startsWith(`${RECORDING}stopped`) ? "Recording stopped." : "Recording lost rows.";
    if (bannerKind !== "recording" || $("banner-reason").textContent !== st.reason) showBanner(title, st.reason, false, "recording");
  } else if (st.reason?.startsWith(RESTORED) && st.state === "paused") {
    // the lab restarted and gave the session back (server/runs/restore.py): say it, not only in the badge's title
    const why = `The session ${st.reason}. It is paused where it was: press Start to go on.`;
    if (bannerKind !== "restored" || $("banner-reason").textContent !== why) showBanner("The lab restarted; your session is back.", why, false, "restored");
  } else if (["diverged", "fallen", "recording", "restored"].includes(bannerKind)) hideBanner();
  if (typeof st.speed === "number" && document.activeElement !== $("speed")) {
    const opt = [...$("speed").options].find((o) => Number(o.value) === st.speed);
    if (opt) $("speed").value = opt.value;
  }
}

// ------------------------------------------------------------------ stream
/** A stream batch's columns into the ring. */
function pushBatch(msg) {
  lab.ring.pushColumns(msg.cols, msg.n);
  lab.tLatest = lab.ring.last("t");
  lab.receivedAt = performance.now();
}

/**
 * The stream brings the rows from the moment the page joined (hello's `first_step`); the
 * plot window before that comes once, decimated, from the session's rows range (backfill.js),
 * so that a page opened on a paused, diverged or long-running session shows its recent past.
 * Streamed rows that arrive meanwhile wait, then follow in order.
 */
const past = { loading: false, queued: [], generation: 0 };
async function backfill(hello) {
  const gen = ++past.generation;
  const dt = Number(hello.dt || lab.config["sim.dt"]);
  const first = Number(hello.first_step);
  past.queued = [];
  if (!(first > 0) || !(dt > 0)) return;
  past.loading = true;
  lab.backfilling = true;
  try {
    const t1 = (first - 0.5) * dt;
    const t0 = Math.max(0, t1 - Number($("window").value));
    const names = hello.all_columns || hello.columns;
    const maxPoints = Math.max(500, Math.round((BACKFILL_POINTS * lab.streamRate) / MAX_RATE)); // a thinned stream: a lighter past
    const batch = await loadPast(lab.session, { t0, t1, columns: lab.plots.columns(), names, maxPoints });
    if (gen !== past.generation) return; // a newer hello or a reset superseded this one
    if (batch.n) pushBatch(batch);
  } catch (err) {
    console.warn("could not load the plot window's past:", err);
  } finally {
    if (gen === past.generation) {
      past.loading = false;
      lab.backfilling = false;
      for (const msg of past.queued) pushBatch(msg);
      past.queued = [];
    }
  }
}

let connectionMissed = 0; // the stream's `missed` counts per connection
let streamLost = false; // the stream closed: the 3D view's socket went with it
function startStream() {
  let self = null; // this stream: a replaced one (new columns) no longer speaks for the page
  const current = () => !self || lab.stream === self;
  self = lab.stream = new Stream(lab.session, {
    onState: (state) => {
      if (!current()) return;
      $("conn").className = `conn ${state}`;
      $("conn").title = `stream ${state}`;
      if (state === "open" && streamLost && viewerShown) $("viewer").src = viewerUrl(); // viser retries only while its frame has the focus: load it afresh (a restarted lab)
      streamLost = state === "closed" || (streamLost && state !== "open");
      if (state === "closed") {
        // the badge says so, not only the dot: nothing the page shows is current any more
        const badge = $("status-state");
        badge.textContent = "server unreachable";
        badge.className = "state offline";
        badge.title = "the stream is closed: reconnecting";
        $("start").disabled = $("pause").disabled = $("step").disabled = true;
      }
    },
    onHello: (msg) => {
      if (!current()) return;
      lab.plots.setAllColumns(msg.all_columns);
      lab.ring.clear();
      lastEnd = -1;
      connectionMissed = 0;
      applyConfig(msg.config);
      applyStatus(msg.status);
      backfill(msg);
      emit("hello", msg);
    },
    onBatch: (msg) => {
      if (!current()) return;
      if (msg.n) {
        if (past.loading) past.queued.push(msg);
        else pushBatch(msg);
      }
      lab.stats.batches++;
      lab.stats.rows += msg.n;
      lab.stats.missed += msg.missed - connectionMissed;
      connectionMissed = msg.missed;
      for (const ev of msg.events || []) {
        lab.events.push(ev);
        if (lab.events.length > 200) lab.events.shift();
        if (ev.kind === "set" || ev.kind === "push") {
          Object.assign(lab.config, ev.changes);
          gainPanel.update(ev.changes);
          plantPanel.update(ev.changes);
        }
        emit("event", ev);
      }
      applyStatus(msg.status);
      emit("batch", msg);
    },
    onGone: (reason, code) => {
      lab.gone = true; // the page's pollers stop asking about it
      const title = code === 4403 ? `Session ${lab.session} is no longer shared with you.` : `Session ${lab.session} is gone.`;
      showBanner(title, `${reason}: open / for the default session, or create a new one.`, false, "gone");
    },
    onReset: (msg) => {
      past.generation++; // a past being loaded belongs to the old log
      if (past.loading) {
        past.loading = false;
        lab.backfilling = false;
        past.queued = [];
      }
      lab.ring.clear();
      lab.tLatest = 0;
      lastEnd = -1; // the time axis starts again
      if (lab.info) lab.info.pending = {}; // the reset applied them
      markPending();
      applyConfig(msg.config);
      applyStatus(msg.status);
      emit("reset", msg);
    },
    onFork: (msg) => {
      // resumed from a past step (timeline.js): the rows from there on are replaced
      past.generation++;
      past.loading = false;
      past.queued = [];
      lab.ring.truncateFrom(msg.t - 1e-9);
      lab.tLatest = lab.ring.length ? lab.ring.last("t") : 0;
      lastEnd = -1;
      applyConfig(msg.config);
      applyStatus(msg.status);
      if (!lab.ring.length) backfill({ dt: lab.config["sim.dt"], first_step: msg.step });
      emit("fork", msg);
    },
  }, { format: "binary", columns: lab.plots.columns(), maxRate: lab.streamRate });
}

// ------------------------------------------------------------------ drawing loop
// Every animation frame redraws while the run goes on: between two batches (the stream
// sends at 30 Hz or more) the window's right edge advances with the wall clock at the run's
// speed, so the plots scroll smoothly at the display's rate. Paused, a frame is drawn only
// when something changed.
let lastVersion = -1;
let lastWindow = 0;
let lastEnd = -1;
let fpsFrames = 0;
let fpsT0 = performance.now();
function viewEnd(now) {
  if (!lab.ring.length) return 0;
  const tLast = lab.ring.last("t");
  const st = lab.status;
  if (!st || st.state !== "running") return tLast;
  const ahead = Math.min((now - lab.receivedAt) / 1000, 0.1) * (st.speed || 1);
  return tLast + Math.max(0, ahead);
}
function frame(now) {
  requestAnimationFrame(frame);
  const win = Number($("window").value);
  const moment = lab.timeline?.source(now); // a moment of the past the timeline looks at, or null: live
  let tEnd = moment ? moment.tEnd : viewEnd(now);
  if (!moment && tEnd < lastEnd && tEnd > lastEnd - 0.2) tEnd = lastEnd; // never scroll back by jitter
  const version = moment ? moment.version : lab.ring.version;
  if (version !== lastVersion || win !== lastWindow || tEnd !== lastEnd || lab.plots.takeDirty()) {
    const t0 = performance.now();
    lastVersion = version;
    lastWindow = win;
    lastEnd = tEnd;
    lab.plots.draw(moment ? moment.ring : lab.ring, tEnd);
    lab.stats.drawMs = performance.now() - t0;
    lab.stats.drawTotalMs += lab.stats.drawMs;
    lab.stats.frames++;
    fpsFrames++;
  }
  if (now - fpsT0 >= 1000) {
    lab.stats.fps = (fpsFrames * 1000) / (now - fpsT0);
    fpsFrames = 0;
    fpsT0 = now;
    $("fps").textContent = `${lab.stats.fps.toFixed(0)} fps`;
    $("stream-info").textContent =
      `${lab.ring.length} samples in view · ${lab.stats.rows} received` + (lab.stats.missed ? ` · ${lab.stats.missed} missed (slow client)` : "");
  }
}

// ------------------------------------------------------------------ actions
function push() {
  const body = {};
  for (const [id, key] of [["push-force", "force"], ["push-height", "height"], ["push-duration", "duration"]]) {
    const raw = $(id).value.trim();
    if (raw !== "" && Number.isFinite(Number(raw))) body[key] = Number(raw);
  }
  return call("POST", sessionPath(lab.session, "/disturbance"), body).catch(() => null);
}

// A second key press may come before the answer to the first: toggle what was asked last.
let requestedRunning = null;
function toggleRun() {
  if (!lab.status || lab.status.state === "diverged") return;
  const running = requestedRunning ?? lab.status.state === "running";
  requestedRunning = !running;
  control(running ? "pause" : "start").finally(() => {
    if (requestedRunning === !running) requestedRunning = null;
  });
}

function reset() {
  return control("reset");
}

/** Banner actions: each restarts the log (a running session runs on, a diverged one waits for Start). */
async function resetToPreset() {
  const info = lab.info;
  if (!info?.preset) return control("reset"); // an imported replay: its configuration is the scenario
  const body = { preset: info.preset, controller: lab.config["controller.name"] };
  if (info.variant !== null && info.variant !== undefined) body.variant = info.variant;
  return control("reset", body);
}
async function undoAndReset() {
  const changes = lab.gainHistory?.undo();
  lab.gains?.refresh();
  if (!changes) return null;
  try {
    const answer = await call("PATCH", sessionPath(lab.session, "/params"), changes);
    Object.assign(lab.config, answer?.applied || {});
  } catch {
    return null;
  }
  return control("reset");
}

/** Switch controller: the scenario's gains for it (the page says whose); after a divergence it also runs. */
async function switchController(name) {
  const diverged = lab.status?.state === "diverged";
  const info = await control(diverged ? "start" : "reset", { controller: name });
  if (info?.gains) toast(`${name}: ${info.gains.text}`, info.gains.origin === "untuned" ? "error" : "info");
  return info;
}

function bindControls() {
  $("start").addEventListener("click", () => control("start"));
  $("pause").addEventListener("click", () => control("pause"));
  $("step").addEventListener("click", () => control("step", { steps: 1 }));
  $("reset").addEventListener("click", reset);
  $("banner-reset").addEventListener("click", reset);
  $("banner-reset-preset")?.addEventListener("click", resetToPreset);
  $("banner-undo")?.addEventListener("click", undoAndReset);
  $("push").addEventListener("click", push);
  $("speed").addEventListener("change", () => {
    const action = lab.status?.state === "running" ? "start" : "pause";
    control(action, { speed: Number($("speed").value) });
  });
  $("controller").addEventListener("change", () => switchController($("controller").value));
  $("preset").addEventListener("change", () => control("reset", { preset: $("preset").value }));
  $("reading").addEventListener("change", () => control("reset", { reading: $("reading").value }));
  $("new-session").addEventListener("click", async () => {
    // same preset and reading as the page shows, running at once like the default session
    const body = {
      start: true,
      ...(lab.info?.preset ? { preset: lab.info.preset } : {}),
      ...(lab.info?.reading ? { reading: lab.info.reading } : {}),
    };
    let info;
    try {
      info = await call("POST", "/api/sessions", body);
    } catch (err) {
      // a limit (409: the server's IWIP_MAX_SESSIONS or this browser's IWIP_MAX_SESSIONS_PER_OWNER) stays in view
      if (err instanceof ApiError && err.status === 409) {
        showBanner("No new session.", err.message, false, "limit");
        setTimeout(() => bannerKind === "limit" && hideBanner(), 15000);
      }
      return; // otherwise the toast says why
    }
    const url = new URL(window.location.href);
    url.searchParams.set("session", info.id);
    window.location.assign(url.toString());
  });
  $("share-session").hidden = lab.session === "default"; // default is everybody's already
  $("share-session").addEventListener("click", shareLink);
  $("toggle-3d").addEventListener("click", () => setViewer(!viewerShown));
  document.addEventListener("keydown", (e) => {
    if (e.ctrlKey || e.metaKey || e.altKey) return;
    const t = e.target;
    const typing =
      t instanceof HTMLElement &&
      (t.isContentEditable || t.tagName === "SELECT" || t.tagName === "TEXTAREA" || (t.tagName === "INPUT" && !["range", "checkbox"].includes(t.type)));
    if (typing) return;
    if (e.key === " ") {
      e.preventDefault();
      toggleRun();
    } else if (e.key === "d" || e.key === "D") {
      e.preventDefault();
      push();
    } else if (e.key === "r" || e.key === "R") {
      e.preventDefault();
      reset();
    }
  });
}

/** Show (and copy) a link that lets another browser open and drive this private session. */
async function shareLink() {
  let shared;
  try {
    shared = await call("POST", sessionPath(lab.session, "/share"));
  } catch {
    return; // the toast says why
  }
  const link = new URL(shared.link, window.location.origin).toString();
  const field = $("share-link");
  field.value = link;
  field.hidden = false;
  field.select();
  try {
    await navigator.clipboard.writeText(link);
    toast("Share link copied: whoever opens it can watch and drive this session", "info");
  } catch {
    toast("Share link shown: whoever opens it can watch and drive this session", "info");
  }
}

// ------------------------------------------------------------------ 3D view
let viewerShown = true;
function viewerUrl() {
  // this page's own 3D view: the ghosts it asks for are drawn there (web/js/ghosts.js)
  return `/viser/${encodeURIComponent(lab.session)}/p/${PAGE_ID}/`;
}
function setViewer(show) {
  viewerShown = show;
  const frame = $("viewer");
  frame.hidden = !show;
  // Hidden: unload the viewer, so that it costs nothing (no WebGL, no socket).
  if (show) {
    if (frame.getAttribute("src") !== viewerUrl()) frame.src = viewerUrl();
  } else frame.removeAttribute("src");
  $("toggle-3d").textContent = show ? "Hide" : "Show";
  document.body.classList.toggle("no-3d", !show);
}

// ------------------------------------------------------------------ start
async function main() {
  $("session-id").textContent = lab.session;
  const url = new URL(window.location.href);
  const show3d = url.searchParams.get("view3d") !== "0";
  lab.plots = new Plots($("plots"), () => Number($("window").value), {
    onColumns: (cols) => {
      // a picked signal: the ring and the stream carry it from now on (hello backfills the window)
      lab.ring = new Ring(cols, lab.ring.capacity);
      lastVersion = -1;
      lab.stream?.close();
      startStream();
    },
  });
  lab.ring = new Ring(lab.plots.columns(), lab.ring.capacity);
  initScope(lab);
  bindControls();
  initLayout(lab);
  initPhoneViews(lab);
  initHelp(lab);
  // opened from a share link: become a member first (a wrong or revoked key: "no session")
  await joinShared(lab.session).catch(() => null);
  const [controllers, presets, params, info, readings] = await Promise.all([
    call("GET", "/api/controllers"),
    call("GET", "/api/presets"),
    call("GET", "/api/params"),
    call("GET", sessionPath(lab.session)).catch((err) => {
      if (err instanceof ApiError && err.status === 404) {
        const why = "It may have been deleted or reaped: open / for the default session, or create a new one.";
        showBanner(`There is no session ${lab.session}.`, why, false, "gone");
      }
      throw err;
    }),
    call("GET", "/api/readings"),
  ]);
  lab.controllers = controllers;
  lab.readings = readings;
  $("reading").replaceChildren(
    ...readings.map((r) => new Option(`${r.name}${r.default ? " (default)" : ""} — ${r.title}`, r.name)),
  );
  lab.presets = presets;
  lab.paramSpecs = Array.isArray(params) ? Object.fromEntries(params.map((p) => [p.key, p])) : params;
  $("controller").replaceChildren(...controllers.map((c) => new Option(`${c.title} (${c.name})`, c.name)));
  $("preset").replaceChildren(...presets.map((p) => new Option(p.title ? `${p.name} — ${p.title}` : p.name, p.name)));
  // a preset saved since (the wizard's save, an import in another tab): in the menu when it opens, no reload
  lab.refreshPresets = refreshPresets;
  for (const kind of ["focus", "pointerdown"]) $("preset").addEventListener(kind, () => refreshPresets().catch(() => null));
  // downloads ride on the iwip_token cookie: no token in links that could be copied
  $("export-csv").href = sessionPath(lab.session, "/export.csv");
  $("export-csv").setAttribute("download", ""); // the server's name: iwip-<preset>-<controller>-<date>.csv
  $("export-config").href = sessionPath(lab.session, "/config");
  $("export-config").setAttribute("download", `iwip-${lab.session}-replay.json`);
  $("export-recording").href = sessionPath(lab.session, "/recording.html");
  $("export-recording").setAttribute("download", `iwip-${lab.session}-recording.html`);
  if ($("export-bundle")) {
    $("export-bundle").href = sessionPath(lab.session, "/bundle.zip");
    $("export-bundle").setAttribute("download", `iwip-${lab.session}.zip`);
  }
  initGains(lab, {
    apply: (changes) => patcher.setMany(changes),
    keys: () => [...gainPanel.rows.keys(), ...plantPanel.rows.keys()],
  });
  lab.applyInfo = applyInfo; // for the page's modules (imports.js)
  lab.gainRange = (key) => (gainPanel.rows.get(key) ?? plantPanel.rows.get(key))?.range ?? null; // a slider's {lo, hi, log}
  applyInfo(info);
  initCsvExport(lab, { getWindow: () => Number($("window").value) }); // before the stream's hello
  startStream();
  setViewer(show3d);
  initShortScreen({ setViewer, viewerShown: () => viewerShown }); // after the first setViewer
  requestAnimationFrame(frame);
  await initSystemSelect(lab, { call, control }).catch((err) => console.warn("the system menu:", err));
  document.body.dataset.ready = "1";
  initWizard(lab);
  initRevealUnlocked();
  initCompare(lab);
  initGhosts(lab);
  initRuns(lab);
  initAnalysis(lab);
  initCExport(lab);
  initImports(lab, { control, toast });
  initTimeline(lab, { getWindow: () => Number($("window").value), control, toast });
  lab.restartStream = (rate) => {
    lab.streamRate = rate;
    lab.stream?.close(); // the frames piled up in the browser go with it: latest wins
    startStream();
  };
  initBehind(lab, { rate: () => lab.streamRate, restart: lab.restartStream });
}

main().catch((err) => {
  console.warn("the lab did not start:", err);
});

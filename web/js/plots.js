// Live plots (uPlot): a scrolling window of the last 10-30 s of simulation time, with scope
// tools (web/js/scope.js): a live readout of every series at the pointer (uPlot's live
// legend, the pointer synchronised across the plots by uPlot's cursor sync), drag to zoom
// (uPlot's selection: time across all plots, a vertical drag locks y), Ctrl + wheel zoom,
// Shift + wheel / drag pan, autoscale (double click or ⤢), a y-lock, two measurement cursors (A/B, on every plot at once)
// with Δt and Δy, event markers with their text on hover, a signal picker (any log column),
// a PNG of a plot, and a kept reference run overlaid on the live traces at the same t.
//
// Every plot reads the shared sample ring and decimates on the fly (min/max per bucket of
// about one pixel), so every sample the page received is represented and nothing is
// decimated on the server. Limits (saturation, the sliding band +-mu) are drawn by a hook.

import uPlot from "/vendor/uplot/uPlot.esm.js";
import { decimate, Ring } from "./ring.js";
import {
  axisSize,
  axisValues,
  download,
  finiteExtent,
  fmtValue,
  markerOf,
  paddedRange,
  plotPng,
  SYNC_KEY,
  wheelPanPlugin,
} from "./scope.js";

const C = {
  blue: "#1f6feb",
  orange: "#e8590c",
  green: "#2f9e44",
  purple: "#7048e8",
  red: "#c92a2a",
  grey: "#868e96",
  teal: "#0c8599",
};
const PICK_COLOURS = ["#d6336c", "#5c940d", "#1098ad", "#f08c00", "#495057", "#862e9c"];
const PICKS_KEY = "iwip.scope.picks"; // localStorage: {plotId: [column, ...]}

/**
 * What each plot shows: `col` is a stream column, `scale` a y axis (a secondary axis is
 * drawn only while one of its series is shown and has finite data). Series are drawn in
 * this order, later ones on top: the torque over the voltage, θ1 over θ1d. `alpha` lightens a
 * stroke (0-1).
 */
export const PLOT_SPECS = [
  {
    id: "theta1",
    title: "θ1 and its reference θ1d",
    unit: "rad",
    // the reference first, so that θ1 is drawn over it; thin and light: on the testbed
    // presets it is a noisy sensor-fed signal that would otherwise hide θ1 (issue 30)
    series: [
      { col: "theta1d", label: "θ1d", stroke: C.orange, alpha: 0.4, width: 1 },
      { col: "theta1", label: "θ1", stroke: C.blue, width: 1.75 },
    ],
  },
  {
    id: "tau",
    title: "motor torque τ (and voltage)",
    unit: "N m",
    series: [
      { col: "voltage", label: "V (V, right axis)", stroke: C.red, scale: "V", optional: "motor", unit: "V" },
      { col: "tau", label: "τ (N m)", stroke: C.green, width: 1.5 },
    ],
  },
  {
    id: "sigma",
    title: "sliding variable σ with the ±μ band",
    unit: "rad",
    series: [{ col: "sigma", label: "σ", stroke: C.blue }],
  },
  {
    id: "theta1-dot",
    title: "θ1 rate",
    unit: "rad/s",
    series: [{ col: "theta1_dot", label: "dθ1/dt", stroke: C.teal }],
  },
  {
    id: "wheel",
    title: "wheel speed",
    unit: "rad/s",
    series: [{ col: "theta2_dot", label: "dθ2/dt", stroke: C.purple }],
  },
  {
    id: "gains",
    title: "gains k1 and k2",
    unit: "",
    series: [
      { col: "k1", label: "k1", stroke: C.orange, width: 1.5 },
      { col: "k2", label: "k2 (right axis)", stroke: C.purple, scale: "k2" },
    ],
  },
];

/** Columns of the stream the plots need without picked signals. */
export const PLOT_COLUMNS = ["t", ...new Set(PLOT_SPECS.flatMap((p) => p.series.map((s) => s.col)))];

function loadPicks() {
  try {
    const v = JSON.parse(localStorage.getItem(PICKS_KEY) || "{}");
    return v && typeof v === "object" ? v : {};
  } catch {
    return {};
  }
}

/** `#rrggbb` with an alpha (0-1) as `rgba(...)`. */
function fade(hex, alpha) {
  const n = parseInt(hex.slice(1), 16);
  return `rgba(${(n >> 16) & 255}, ${(n >> 8) & 255}, ${n & 255}, ${alpha})`;
}

/** The nearest row of `ring` to time t (s): its logical index, or -1 when empty. */
function nearest(ring, t) {
  if (!ring || !ring.length) return -1;
  const i = ring.lowerBound(t);
  if (i >= ring.length) return ring.length - 1;
  if (i > 0 && t - ring.at("t", i - 1) < ring.at("t", i) - t) return i - 1;
  return i;
}

/** A Ring holding columns `cols` ({name: array}, all as long as `cols.t`). */
function colsRing(cols) {
  const n = cols.t.length;
  const names = Object.keys(cols).filter((c) => cols[c] && cols[c].length === n);
  const ring = new Ring(names, n);
  ring.pushColumns(cols, n);
  return ring;
}

/** Whether column `col` of `ring` has a finite value in rows [i0, i1). */
function hasFinite(ring, col, i0, i1) {
  if (!ring.cols[col]) return false;
  for (let i = i0; i < i1; i++) if (Number.isFinite(ring.at(col, i))) return true;
  return false;
}

class Plot {
  constructor(group, spec, container) {
    this.group = group;
    this.spec = spec;
    this.picks = []; // picked columns, drawn on the left y axis
    this.limits = { y: [], V: [] }; // horizontal limit lines per scale
    this.band = null; // [lo, hi] filled band on y
    this.visible = spec.series.map((s) => !s.optional); // per spec series: allowed (e.g. the motor's voltage)
    this.hasData = {}; // secondary scale -> it had finite data at the last draw
    this.ext = {}; // scale -> finite extent of the drawn data
    this.yLock = null; // {scale: [lo, hi]} while the y axes are locked
    this.scratch = {};
    this.refScratch = {};
    this.points = 0;
    this.data = [[]];
    this.xRange = [0, 10];
    this.u = null;
    this.held = false; // the left button is down on the plot: a rebuild waits (it would drop the drag)
    window.addEventListener("mouseup", () => {
      if (!this.held) return;
      this.held = false;
      this.resize(); // a resize or rebuild put off while the button was down: now, and at the next frame
      this.group.dirty = true;
    });

    const box = document.createElement("div");
    box.className = "plot";
    box.dataset.testid = `plot-${spec.id}`;
    const head = document.createElement("div");
    head.className = "plot-head";
    const title = document.createElement("span");
    title.className = "plot-title";
    this.title = title;
    this.rename(spec, false);
    head.append(title, this.toolbar());
    this.readout = document.createElement("div");
    this.readout.className = "scope-readout";
    this.readout.dataset.testid = `scope-measure-${spec.id}`;
    this.readout.hidden = true;
    const body = document.createElement("div");
    body.className = "plot-body";
    box.append(head, this.readout, body);
    container.append(box);
    this.box = box;
    this.body = body;
    this.tip = document.createElement("div");
    this.tip.className = "scope-tip";
    this.tip.dataset.testid = `scope-marker-tip-${spec.id}`;
    this.tip.hidden = true;
    this.build();
    new ResizeObserver(() => this.resize()).observe(body);
  }

  /** Show `spec` (the same series, other titles and labels: system_names.js); `rebuild`: redraw its legend. */
  rename(spec, rebuild = true) {
    this.spec = spec;
    this.title.textContent = spec.unit ? `${spec.title} (${spec.unit})` : spec.title;
    if (rebuild) this.build();
  }

  /** The tool buttons of the plot's head. */
  toolbar() {
    const id = this.spec.id;
    const bar = document.createElement("span");
    bar.className = "scope-tools";
    const button = (text, title, testid, onClick) => {
      const b = document.createElement("button");
      b.type = "button";
      b.className = "scope-btn";
      b.textContent = text;
      b.title = title;
      // the accessible name holds the visible text (axe: label-content-name-mismatch)
      b.setAttribute("aria-label", title.toLowerCase().includes(text.toLowerCase()) ? title : `${text}: ${title}`);
      b.dataset.testid = testid;
      b.addEventListener("click", onClick);
      bar.append(b);
      return b;
    };
    this.picker = document.createElement("select");
    this.picker.className = "scope-pick";
    this.picker.dataset.testid = `scope-pick-${id}`;
    this.picker.setAttribute("aria-label", `add a signal to the ${this.spec.title} plot`);
    this.picker.title = "add any logged signal to this plot (left axis); pick it again to remove it";
    this.picker.addEventListener("change", () => {
      const col = this.picker.value;
      this.picker.value = "";
      if (col) this.group.togglePick(this, col);
    });
    bar.append(this.picker);
    this.fillPicker();
    button("⤢", "autoscale: follow the live run, y automatic (double click)", `scope-autoscale-${id}`, () => this.group.autoscale(this));
    this.lockBtn = button("lock", "lock the y axes where they are", `scope-ylock-${id}`, () => this.setYLock(!this.yLock));
    this.measureBtn = button("A|B", "two measurement cursors on every plot: click a plot to move the nearer one", `scope-measure-toggle-${id}`, () =>
      this.setMeasure(!this.measure),
    );
    button("PNG", "save this plot as a PNG image", `scope-png-${id}`, () => this.png());
    return bar;
  }

  fillPicker() {
    const cols = this.group.allColumns.filter((c) => c !== "t");
    const mine = new Set(this.spec.series.map((s) => s.col));
    const opts = [new Option("+ sig.", "")];
    for (const c of cols) {
      if (mine.has(c)) continue;
      opts.push(new Option(this.picks.includes(c) ? `✓ ${c}` : c, c));
    }
    this.picker.replaceChildren(...opts);
    this.picker.value = "";
  }

  /** The series drawn now: [{col, label, stroke, width, dash, scale, ref}]. */
  currentSeries() {
    const list = [];
    this.spec.series.forEach((s, i) => {
      if (!this.visible[i]) return;
      if (s.scale && this.hasData[s.scale] === false) return;
      list.push({ ...s, scale: s.scale || "y" });
    });
    this.picks.forEach((col, i) => list.push({ col, label: col, stroke: PICK_COLOURS[i % PICK_COLOURS.length], scale: "y", unit: "" }));
    const ref = this.group.reference;
    if (ref) {
      for (const s of [...list]) {
        if (!ref.ring.names.includes(s.col)) continue;
        list.push({ ...s, label: `${s.label.split(" (")[0]} (ref)`, stroke: fade(s.stroke, 0.55), alpha: 0, width: 1, dash: [3, 3], ref: true });
      }
    }
    return list;
  }

  /** Scales shown: y always, a secondary one while one of its series is drawn. */
  scalesOf(series) {
    return ["y", ...new Set(series.map((s) => s.scale).filter((k) => k !== "y"))];
  }

  /** (Re)create the uPlot instance for the current series and axes. */
  build() {
    if (this.u) this.u.destroy();
    this.series = this.currentSeries();
    this.live = this.series.filter((s) => !s.ref);
    this.refs = this.series.filter((s) => s.ref);
    const axisBase = { stroke: "#495057", grid: { stroke: "#e9ecef" }, ticks: { stroke: "#dee2e6", size: 5 }, gap: 4, values: axisValues, size: axisSize };
    const scales = { x: { time: false, range: () => this.xRange } };
    const axes = [{ ...axisBase, label: "t (s)", labelSize: 14, labelGap: 0, labelFont: "12px system-ui, sans-serif" }];
    for (const k of this.scalesOf(this.series)) {
      scales[k] = { range: () => this.yRange(k) };
      if (k === "y") axes.push({ ...axisBase });
      else {
        const stroke = this.series.find((s) => s.scale === k).stroke;
        axes.push({ ...axisBase, scale: k, side: 1, stroke, grid: { show: false } });
      }
    }
    const seriesOpts = this.series.map((s) => ({
      label: s.label,
      stroke: s.alpha ? fade(s.stroke, s.alpha) : s.stroke,
      width: s.width || 1,
      dash: s.dash,
      scale: s.scale,
      spanGaps: !!this.group.reference, // joined with the reference's times: bridge the other's rows
      points: { show: false },
      value: (u, v) => fmtValue(v),
    }));
    const opts = {
      width: Math.max(120, Math.floor(this.body.clientWidth) || 400),
      height: 150,
      pxAlign: false,
      cursor: {
        drag: { x: true, y: true, uni: 24, setScale: false },
        sync: { key: SYNC_KEY, setSeries: false },
        points: { show: false },
        bind: { dblclick: () => null }, // double click: our autoscale (all plots), not uPlot's
      },
      legend: { show: true, live: true },
      scales,
      axes,
      series: [{ label: "t (s)", value: (u, v) => (v === null || v === undefined ? "–" : Number(v).toFixed(3)) }, ...seriesOpts],
      plugins: [wheelPanPlugin((r) => this.group.zoomX(r))],
      hooks: {
        drawClear: [(u) => this.drawLimits(u)],
        draw: [(u) => this.drawOverlay(u)],
        setSelect: [(u) => this.onSelect(u)],
        setCursor: [(u) => this.onCursor(u)],
        ready: [(u) => this.bindPointer(u)],
      },
    };
    this.u = new uPlot(opts, [[], ...this.series.map(() => [])], this.body);
    this.u.over.append(this.tip);
    this.data = this.u.data;
    // the plot takes the body's height less the legend's, which changes with its rows
    this.legendObserver?.disconnect();
    const legend = this.u.root.querySelector(".u-legend");
    if (legend) {
      this.legendObserver = new ResizeObserver(() => this.resize());
      this.legendObserver.observe(legend);
    }
    this.resize();
  }

  /** Range of y scale `k`: locked, else the drawn data's finite extent with its limits. */
  yRange(k) {
    if (this.yLock && this.yLock[k]) return this.yLock[k];
    const extra = k === "y" ? [...this.limits.y, ...(this.band || [])] : this.limits[k] || [];
    const fin = extra.filter((v) => Number.isFinite(v));
    const ext = this.ext[k];
    const all = ext ? [...ext, ...fin] : fin;
    return paddedRange(all.length ? [Math.min(...all), Math.max(...all)] : null);
  }

  bindPointer(u) {
    let down = null;
    u.over.addEventListener("mousedown", (e) => {
      down = e.button === 0 && !e.shiftKey ? { x: e.clientX, y: e.clientY } : null;
      this.selecting = true;
      this.held = e.button === 0;
    });
    u.over.addEventListener("mouseup", (e) => {
      if (down && Math.hypot(e.clientX - down.x, e.clientY - down.y) < 3 && this.measure) {
        const t = u.posToVal(e.clientX - u.over.getBoundingClientRect().left, "x");
        const m = this.measure;
        if (Math.abs(t - m.a) <= Math.abs(t - m.b)) m.a = t;
        else m.b = t;
        this.group.measureMoved();
      }
      down = null;
    });
    u.over.addEventListener("dblclick", () => this.group.autoscale(this));
  }

  /** A drag selection: its time span zooms every plot; a vertical one locks this plot's y. */
  onSelect(u) {
    const sel = { ...u.select }; // uPlot reuses its select object: hiding it below zeroes it
    const mine = this.selecting;
    this.selecting = false;
    if (sel.width < 3 && sel.height < 3) return;
    const pr = window.devicePixelRatio || 1;
    const fullW = u.bbox.width / pr;
    const fullH = u.bbox.height / pr;
    u.setSelect({ left: 0, top: 0, width: 0, height: 0 }, false);
    if (mine && sel.height >= 3 && sel.height < fullH - 1) {
      const lock = {};
      for (const k of this.scalesOf(this.series)) {
        const hi = u.posToVal(sel.top, k);
        const lo = u.posToVal(sel.top + sel.height, k);
        lock[k] = [Math.min(lo, hi), Math.max(lo, hi)];
      }
      this.setYLock(lock);
    }
    if (sel.width >= 3 && sel.width < fullW - 1) {
      this.group.zoomX([u.posToVal(sel.left, "x"), u.posToVal(sel.left + sel.width, "x")]);
    }
  }

  /** The marker under the pointer (within 4 px): its text in a tooltip. */
  onCursor(u) {
    const left = u.cursor.left;
    let hit = null;
    if (left !== null && left >= 0) {
      for (const m of this.group.markers) {
        const x = u.valToPos(m.t, "x");
        if (Math.abs(x - left) <= 4 && !(hit && hit.text.split("\n").includes(m.text))) {
          hit = hit ? { ...m, text: `${hit.text}\n${m.text}` } : m; // each text once
        }
      }
    }
    if (!hit) {
      this.tip.hidden = true;
      return;
    }
    this.tip.textContent = hit.text;
    this.tip.style.borderColor = hit.color;
    this.tip.hidden = false;
    const w = u.over.clientWidth;
    const x = u.valToPos(hit.t, "x");
    this.tip.style.left = `${Math.min(Math.max(0, x + 6), Math.max(0, w - this.tip.offsetWidth))}px`;
    this.tip.style.top = "2px";
  }

  setYLock(lock) {
    if (lock === true) {
      lock = {};
      for (const k of this.scalesOf(this.series)) lock[k] = [this.u.scales[k].min, this.u.scales[k].max];
    }
    this.yLock = lock || null;
    this.lockBtn.classList.toggle("on", !!this.yLock);
    this.lockBtn.setAttribute("aria-pressed", String(!!this.yLock));
    this.group.dirty = true;
  }

  /** The measurement cursors ({a: t, b: t} s, or null): the group's, shared by every plot. */
  get measure() {
    return this.group.measure;
  }

  setMeasure(on) {
    const [x0, x1] = [this.u.scales.x.min, this.u.scales.x.max];
    this.group.measure = on ? { a: x0 + (x1 - x0) / 3, b: x0 + (2 * (x1 - x0)) / 3 } : null;
    this.group.measureMoved();
  }

  /** The cursors changed (on, off or moved): this plot's button, readout and lines follow. */
  measureShown() {
    this.measureBtn.classList.toggle("on", !!this.measure);
    this.measureBtn.setAttribute("aria-pressed", String(!!this.measure));
    this.showMeasure();
    this.u?.redraw(false, false);
  }

  /** Values of the live series at the measurement cursors (nearest received sample). */
  measurement() {
    if (!this.measure) return null;
    const ring = this.group.ring;
    const ia = nearest(ring, this.measure.a);
    const ib = nearest(ring, this.measure.b);
    const out = { a: this.measure.a, b: this.measure.b, dt: this.measure.b - this.measure.a, series: [] };
    for (const s of this.live) {
      const ya = ia >= 0 && ring.cols[s.col] ? ring.at(s.col, ia) : NaN;
      const yb = ib >= 0 && ring.cols[s.col] ? ring.at(s.col, ib) : NaN;
      const unit = s.unit ?? (s.scale === "y" ? this.spec.unit : ""); // a picked signal's unit is not known
      out.series.push({ col: s.col, label: s.label, a: ya, b: yb, dy: yb - ya, unit });
    }
    return out;
  }

  showMeasure() {
    const m = this.measurement();
    this.readout.hidden = !m;
    if (!m) return;
    const parts = [`A ${m.a.toFixed(3)} s`, `B ${m.b.toFixed(3)} s`, `Δt ${fmtValue(m.dt)} s`];
    for (const s of m.series) parts.push(`Δ${s.label.split(" ")[0]} ${fmtValue(s.dy)}${s.unit ? ` ${s.unit}` : ""}`);
    this.readout.textContent = parts.join(" · ");
  }

  resize() {
    if (!this.u || this.held) return; // not under a drag: it would move the selection's geometry
    const w = Math.max(120, Math.floor(this.body.clientWidth));
    const legend = this.u.root.querySelector(".u-legend");
    const lh = legend ? legend.offsetHeight : 0;
    const h = Math.max(60, Math.floor(this.body.clientHeight - lh));
    if (w !== this.u.width || h !== this.u.height) this.u.setSize({ width: w, height: h });
  }

  /** Limit lines and bands, drawn under the series. */
  drawLimits(u) {
    const ctx = u.ctx;
    const { left, top, width, height } = u.bbox;
    ctx.save();
    ctx.beginPath();
    ctx.rect(left, top, width, height);
    ctx.clip();
    if (this.band) {
      const y0 = u.valToPos(this.band[1], "y", true);
      const y1 = u.valToPos(this.band[0], "y", true);
      ctx.fillStyle = "rgba(47, 158, 68, 0.16)";
      ctx.fillRect(left, Math.min(y0, y1), width, Math.max(1, Math.abs(y1 - y0)));
    }
    ctx.setLineDash([5, 4]);
    ctx.lineWidth = 1;
    for (const scale of ["y", "V"]) {
      if (!u.scales[scale]) continue;
      ctx.strokeStyle = "#c92a2a";
      for (const v of this.limits[scale] || []) {
        if (!Number.isFinite(v)) continue;
        const y = u.valToPos(v, scale, true);
        ctx.beginPath();
        ctx.moveTo(left, y);
        ctx.lineTo(left + width, y);
        ctx.stroke();
      }
    }
    ctx.restore();
  }

  /** Event markers and measurement cursors, drawn over the series. */
  drawOverlay(u) {
    const ctx = u.ctx;
    const pr = window.devicePixelRatio || 1;
    const { left, top, width, height } = u.bbox;
    ctx.save();
    ctx.beginPath();
    ctx.rect(left, top, width, height);
    ctx.clip();
    ctx.lineWidth = pr;
    for (const m of this.group.markers) {
      const x = u.valToPos(m.t, "x", true);
      if (x < left - 1 || x > left + width + 1) continue;
      ctx.strokeStyle = fade(m.color, 0.7);
      ctx.setLineDash([2 * pr, 2 * pr]);
      ctx.beginPath();
      ctx.moveTo(x, top);
      ctx.lineTo(x, top + height);
      ctx.stroke();
      ctx.setLineDash([]);
      ctx.fillStyle = m.color;
      ctx.beginPath();
      ctx.moveTo(x - 4 * pr, top);
      ctx.lineTo(x + 4 * pr, top);
      ctx.lineTo(x, top + 6 * pr);
      ctx.fill();
    }
    if (this.measure) {
      ctx.font = `${Math.round(12 * pr)}px sans-serif`;
      for (const [name, t] of [
        ["A", this.measure.a],
        ["B", this.measure.b],
      ]) {
        const x = u.valToPos(t, "x", true);
        ctx.strokeStyle = "#212529";
        ctx.setLineDash([]);
        ctx.beginPath();
        ctx.moveTo(x, top);
        ctx.lineTo(x, top + height);
        ctx.stroke();
        ctx.fillStyle = "#212529";
        ctx.fillText(name, x + 3 * pr, top + 18 * pr);
      }
    }
    ctx.restore();
  }

  /** Show a spec series (e.g. the voltage with the motor model) or not. */
  setSeriesVisible(i, on) {
    if (this.visible[i] === on) return;
    this.visible[i] = on;
    this.group.needsBuild.add(this);
  }

  /** Whether the spec series of column `col` is drawn now. */
  isShown(col) {
    return this.live.some((s) => s.col === col);
  }

  async png() {
    const blob = await plotPng(this.u, this.spec.unit ? `${this.spec.title} (${this.spec.unit})` : this.spec.title);
    const t = this.u.scales.x;
    download(blob, `iwip-${this.spec.id}-t${Number(t.min).toFixed(1)}-${Number(t.max).toFixed(1)}.png`);
  }

  /** Redraw from the ring for the window ending at tEnd (s), or the zoomed window. */
  draw(ring, tEnd) {
    const win = this.group.getWindow();
    const t0 = Math.max(0, tEnd - win);
    this.xRange = this.group.zoom || [t0, Math.max(t0 + win, tEnd)];
    const [x0, x1] = this.xRange;
    const i0 = ring.lowerBound(x0);
    const i1 = Math.min(ring.length, ring.lowerBound(x1) + 1);
    const cols = this.live.map((s) => s.col);
    const buckets = Math.ceil(Math.max(50, this.u.bbox.width / (window.devicePixelRatio || 1)));
    const n = decimate(ring, cols, Math.max(0, i0 - 1), i1, buckets, this.scratch);
    this.points = n;
    let data = [this.scratch.x.subarray(0, n), ...this.scratch.ys.map((y) => y.subarray(0, n))];
    // secondary axes only with data: rebuild when a secondary scale gains or loses it, but not
    // under a held button (a new uPlot would drop the drag in progress: after the mouseup)
    let rebuild = false;
    this.spec.series.forEach((s, i) => {
      if (!s.scale || !this.visible[i] || this.held) return;
      const j = cols.indexOf(s.col);
      const has = j >= 0 ? finiteExtent([data[j + 1]]) !== null : hasFinite(ring, s.col, i0, i1);
      if (this.hasData[s.scale] !== has) {
        this.hasData[s.scale] = has;
        rebuild = true;
      }
    });
    if (rebuild) {
      this.build();
      this.draw(ring, tEnd);
      return;
    }
    for (const k of this.scalesOf(this.series)) {
      this.ext[k] = finiteExtent(this.live.map((s, j) => (s.scale === k ? data[j + 1] : null)));
    }
    const ref = this.group.reference;
    if (ref && this.refs.length) {
      // the detail segment (full rate) when it covers the window, else the whole run decimated
      const d = ref.detail;
      const rr = d && d.t0 <= x0 && x1 <= d.t1 ? d.ring : ref.ring;
      const r0 = rr.lowerBound(x0);
      const r1 = Math.min(rr.length, rr.lowerBound(x1) + 1);
      const m = decimate(rr, this.refs.map((s) => s.col), Math.max(0, r0 - 1), r1, buckets, this.refScratch);
      const refTable = [this.refScratch.x.subarray(0, m), ...this.refScratch.ys.map((y) => y.subarray(0, m))];
      for (const k of this.scalesOf(this.series)) {
        const e = finiteExtent(this.refs.map((s, j) => (s.scale === k ? refTable[j + 1] : null)));
        if (e) this.ext[k] = this.ext[k] ? [Math.min(e[0], this.ext[k][0]), Math.max(e[1], this.ext[k][1])] : e;
      }
      data = uPlot.join([data.map((a) => Array.from(a)), refTable.map((a) => Array.from(a))]);
    }
    this.u.setData(data);
    this.data = data;
    if (this.measure) this.showMeasure();
  }

}

/** All plots of the page, drawn together once per animation frame when data changed. */
export class Plots {
  /**
   * @param {HTMLElement} container
   * @param {() => number} getWindow plot window (s)
   * @param {{onColumns?: (cols: string[]) => void, onZoom?: (zoom: number[]|null) => void}} hooks
   *   onColumns: the ring and stream must carry these columns now (a signal was picked);
   *   onZoom: the time axis was zoomed or panned ([t0, t1] s) or follows the live run (null)
   */
  constructor(container, getWindow, hooks = {}) {
    this.getWindow = getWindow;
    this.hooks = hooks;
    this.zoom = null; // [t0, t1] (s) while zoomed or panned; null follows the live run
    this.markers = []; // [{t, kind, color, text}] of the current run
    this.measure = null; // {a: t, b: t} (s): the measurement cursors of every plot at once
    this.reference = null; // {id, name, ring, detail, need} a kept run overlaid at the same t
    this.allColumns = [...PLOT_COLUMNS];
    this.ring = null;
    this.dirty = false;
    this.needsBuild = new Set();
    const saved = loadPicks();
    this.list = PLOT_SPECS.map((spec) => new Plot(this, spec, container));
    for (const p of this.list) p.picks = Array.isArray(saved[p.spec.id]) ? saved[p.spec.id].filter((c) => typeof c === "string") : [];
    for (const p of this.list) if (p.picks.length) p.build();
    this.byId = Object.fromEntries(this.list.map((p) => [p.spec.id, p]));
  }

  /** The A/B cursors were turned on or off or moved: every plot shows them and its own Δ readout. */
  measureMoved() {
    for (const p of this.list) p.measureShown();
  }

  /** Every column the ring and the stream must carry: t, the plotted and the picked ones. */
  columns() {
    return ["t", ...new Set([...PLOT_COLUMNS.slice(1), ...this.list.flatMap((p) => p.picks)])];
  }

  /** The log's columns (hello's `all_columns`): what the signal pickers offer. */
  setAllColumns(cols) {
    if (!Array.isArray(cols) || !cols.length) return;
    const valid = new Set(cols);
    this.allColumns = cols.slice();
    let dropped = false;
    for (const p of this.list) {
      const keep = p.picks.filter((c) => valid.has(c));
      if (keep.length !== p.picks.length) {
        p.picks = keep;
        this.needsBuild.add(p);
        dropped = true;
      }
      p.fillPicker();
    }
    if (dropped) this.savePicks();
  }

  togglePick(plot, col) {
    plot.picks = plot.picks.includes(col) ? plot.picks.filter((c) => c !== col) : [...plot.picks, col];
    plot.fillPicker();
    plot.build();
    this.savePicks();
    this.hooks.onColumns?.(this.columns());
    this.dirty = true;
  }

  savePicks() {
    try {
      localStorage.setItem(PICKS_KEY, JSON.stringify(Object.fromEntries(this.list.map((p) => [p.spec.id, p.picks]))));
    } catch {
      /* storage full or disabled: the picks last for this page only */
    }
  }

  /** Zoom or pan every plot to [t0, t1] (s); they stop following the live run. */
  zoomX(range) {
    let [a, b] = range;
    if (!(b > a)) return;
    if (a < 0) [a, b] = [0, b - a];
    this.zoom = [a, b];
    this.dirty = true;
    for (const p of this.list) p.box.classList.add("zoomed");
    this.hooks.onZoom?.(this.zoom);
  }

  /** Back to the live window with automatic y (for `plot`; every plot's time axis). */
  autoscale(plot) {
    this.zoom = null;
    if (plot) plot.setYLock(null);
    for (const p of this.list) p.box.classList.remove("zoomed");
    this.hooks.onZoom?.(this.zoom);
    this.dirty = true;
  }

  /** The run's events as markers (push, parameter change, controller switch, reset). */
  setEvents(events) {
    this.markers = [];
    this.drag = null;
    for (const ev of events) this.addEvent(ev, false);
    this.dirty = true;
  }

  /** The run resumed from time `t` (s): the markers after it belonged to the discarded future. */
  forkAt(t) {
    this.markers = this.markers.filter((m) => m.t <= t + 1e-9);
    this.dirty = true;
  }

  /** A push by mouse (perturb.force events, one per drag update): one marker per drag, at its
   * start, its text the drag's peak force and span once released. */
  dragEvent(ev) {
    const f = Number(ev.changes["perturb.force"]);
    const t = Number(ev.t);
    const open = this.drag;
    if (f !== 0 && open) {
      open.peak = Math.abs(f) > Math.abs(open.peak) ? f : open.peak;
      open.marker.text = `push by mouse from t = ${open.marker.t.toFixed(3)} s, up to ${fmtValue(open.peak)} N (held)`;
    } else if (f !== 0) {
      const marker = { t, kind: "drag", color: "#d6336c", text: `push by mouse from t = ${t.toFixed(3)} s, ${fmtValue(f)} N (held)` };
      this.drag = { marker, peak: f };
      this.markers.push(marker);
    } else if (open) {
      open.marker.text = `push by mouse, t = ${open.marker.t.toFixed(3)}-${t.toFixed(3)} s, up to ${fmtValue(open.peak)} N`;
      this.drag = null;
    }
    this.dirty = true;
  }

  addEvent(ev, redraw = true) {
    if (ev.changes && "perturb.force" in ev.changes) return this.dragEvent(ev);
    const m = markerOf(ev);
    if (!m || !Number.isFinite(Number(ev.t))) return;
    if (this.markers.some((o) => o.kind === ev.kind && o.t === Number(ev.t) && o.text === m.text)) return; // once
    this.markers.push({ t: Number(ev.t), kind: ev.kind, ...m });
    if (this.markers.length > 500) this.markers.shift();
    if (redraw) this.dirty = true;
  }

  /**
   * Keep a stored run as a reference: `run` = {id, name, cols: {t: [...], col: [...]}, need?}
   * drawn faint and dashed under the live series at the same simulation time; null removes
   * it. `need(t0, t1)` is told the window drawn (s), to fetch a full-rate segment of it.
   */
  setReference(run) {
    if (run) {
      this.reference = { id: run.id, name: run.name || `run ${run.id}`, ring: colsRing(run.cols), detail: null, need: run.need };
    } else this.reference = null;
    for (const p of this.list) p.build();
    this.dirty = true;
  }

  /**
   * A full-rate segment of the reference for times [t0, t1] (s): drawn instead of the
   * decimated whole run while it covers the plots' window.
   */
  setReferenceDetail(id, t0, t1, cols) {
    if (!this.reference || this.reference.id !== id) return;
    this.reference.detail = { t0, t1, ring: colsRing(cols) };
    this.dirty = true;
  }

  /** Apply a session configuration: voltage shown with the motor model, limits, mu band. */
  configure(config) {
    const motor = !!config["actuator.motor"];
    // infinities arrive as null (stream) or "inf" (REST): both mean "no limit"
    const limit = (v) => (v === null || v === undefined || v === "" ? Infinity : Number(v));
    const tauMax = limit(config["actuator.tau_max"]);
    const vs = limit(config["actuator.v_supply"]);
    const tau = this.byId.tau;
    tau.setSeriesVisible(0, motor);
    tau.limits.y = Number.isFinite(tauMax) ? [-tauMax, tauMax] : [];
    tau.limits.V = motor && Number.isFinite(vs) ? [-vs, vs] : [];
    const name = config["controller.name"];
    const mu = limit(config[`controller.${name}.mu`]);
    this.byId.sigma.band = Number.isFinite(mu) && mu > 0 ? [-mu, mu] : null;
    for (const p of this.needsBuild) p.build();
    this.needsBuild.clear();
    for (const p of this.list) p.u.redraw(false, false);
    this.dirty = true;
  }

  /** Whether a redraw is due without new data (zoom, markers, reference changed). */
  takeDirty() {
    const d = this.dirty;
    this.dirty = false;
    return d;
  }

  draw(ring, tEnd) {
    this.ring = ring;
    for (const p of this.needsBuild) p.build();
    this.needsBuild.clear();
    for (const p of this.list) p.draw(ring, tEnd);
    const ref = this.reference;
    if (ref && ref.need) ref.need(...this.list[0].xRange); // the window shown: a detail may be due
  }
}

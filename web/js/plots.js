// Live plots (uPlot): a scrolling window of the last 10-30 s of simulation time.
//
// Every plot reads the shared sample ring and decimates on the fly (min/max per bucket of
// about one pixel), so every sample the page received is represented and nothing is
// decimated on the server. Limits (saturation, the sliding band +-mu) are drawn by a hook.

import uPlot from "/vendor/uplot/uPlot.esm.js";
import { decimate } from "./ring.js";

const C = {
  blue: "#1f6feb",
  orange: "#e8590c",
  green: "#2f9e44",
  purple: "#7048e8",
  red: "#c92a2a",
  grey: "#868e96",
  teal: "#0c8599",
};

/** What each plot shows: `col` is a stream column, `scale` a y axis. */
export const PLOT_SPECS = [
  {
    id: "theta1",
    title: "θ1 and its reference θ1d",
    unit: "rad",
    series: [
      { col: "theta1", label: "θ1", stroke: C.blue, width: 1.5 },
      { col: "theta1d", label: "θ1d", stroke: C.orange, dash: [6, 4] },
    ],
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
    id: "tau",
    title: "motor torque τ (and voltage)",
    unit: "N m",
    series: [
      { col: "tau", label: "τ (N m)", stroke: C.green, width: 1.5 },
      { col: "voltage", label: "V (V)", stroke: C.red, scale: "V", optional: "motor" },
    ],
  },
  {
    id: "sigma",
    title: "sliding variable σ with the ±μ band",
    unit: "rad",
    series: [{ col: "sigma", label: "σ", stroke: C.blue }],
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

/** Columns of the stream the plots need (the ring keeps only these). */
export const PLOT_COLUMNS = ["t", ...new Set(PLOT_SPECS.flatMap((p) => p.series.map((s) => s.col)))];

function fmtTick(v) {
  if (v === 0) return "0";
  const a = Math.abs(v);
  if (a >= 1e4 || a < 1e-3) return v.toExponential(1);
  return String(+v.toPrecision(4));
}

/** Padded auto range that also keeps `include` values (limits) in view. */
function yRange(include) {
  return (u, dmin, dmax) => {
    let lo = dmin;
    let hi = dmax;
    for (const v of include()) {
      if (Number.isFinite(v)) {
        lo = Math.min(lo, v);
        hi = Math.max(hi, v);
      }
    }
    if (!Number.isFinite(lo) || !Number.isFinite(hi)) return [-1, 1];
    if (hi - lo < 1e-12) {
      const pad = Math.max(Math.abs(hi) * 0.1, 1e-6);
      return [lo - pad, hi + pad];
    }
    const pad = (hi - lo) * 0.08;
    return [lo - pad, hi + pad];
  };
}

class Plot {
  constructor(spec, container, getWindow) {
    this.spec = spec;
    this.getWindow = getWindow;
    this.limits = { y: [], V: [] }; // horizontal limit lines per scale
    this.band = null; // [lo, hi] filled band on y
    this.visible = spec.series.map((s) => !s.optional);
    this.scratch = {};
    this.points = 0;

    const box = document.createElement("div");
    box.className = "plot";
    box.dataset.testid = `plot-${spec.id}`;
    const head = document.createElement("div");
    head.className = "plot-title";
    head.textContent = spec.unit ? `${spec.title} (${spec.unit})` : spec.title;
    const body = document.createElement("div");
    body.className = "plot-body";
    box.append(head, body);
    container.append(box);
    this.box = box;
    this.body = body;

    const scales = {
      x: { time: false, range: () => this.xRange },
      y: { range: yRange(() => [...this.limits.y, ...(this.band || [])]) },
    };
    const axes = [
      { stroke: "#495057", grid: { stroke: "#e9ecef" }, ticks: { stroke: "#dee2e6" }, values: (u, vs) => vs.map(fmtTick) },
      { stroke: "#495057", grid: { stroke: "#e9ecef" }, ticks: { stroke: "#dee2e6" }, size: 56, values: (u, vs) => vs.map(fmtTick) },
    ];
    for (const s of spec.series) {
      if (s.scale && !scales[s.scale]) {
        scales[s.scale] = { range: yRange(() => this.limits[s.scale] || []) };
        axes.push({
          scale: s.scale,
          side: 1,
          stroke: s.stroke,
          grid: { show: false },
          size: 56,
          values: (u, vs) => vs.map(fmtTick),
        });
      }
    }
    this.xRange = [0, 10];
    const opts = {
      width: 400,
      height: 150,
      pxAlign: false,
      cursor: { drag: { x: false, y: false }, points: { show: false } },
      legend: { show: true, live: false },
      scales,
      axes,
      series: [
        { label: "t (s)" },
        ...spec.series.map((s, i) => ({
          label: s.label,
          stroke: s.stroke,
          width: s.width || 1,
          dash: s.dash,
          scale: s.scale || "y",
          show: this.visible[i],
          spanGaps: false,
          points: { show: false },
        })),
      ],
      hooks: { drawClear: [(u) => this.drawLimits(u)] },
    };
    this.u = new uPlot(opts, [[], ...spec.series.map(() => [])], body);
    this.data = this.u.data;
    new ResizeObserver(() => this.resize()).observe(body);
  }

  resize() {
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
    for (const [scale, color] of [
      ["y", "#c92a2a"],
      ["V", "#c92a2a"],
    ]) {
      if (!u.scales[scale]) continue;
      ctx.strokeStyle = color;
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

  setSeriesVisible(i, on) {
    if (this.visible[i] === on) return;
    this.visible[i] = on;
    this.u.setSeries(i + 1, { show: on });
  }

  /** Redraw from the ring for the window ending at tEnd (s). */
  draw(ring, tEnd) {
    const win = this.getWindow();
    const t0 = Math.max(0, tEnd - win);
    this.xRange = [t0, Math.max(t0 + win, tEnd)];
    const i0 = ring.lowerBound(t0);
    const i1 = ring.length;
    const cols = this.spec.series.map((s) => s.col);
    const buckets = Math.max(50, this.u.bbox.width / (window.devicePixelRatio || 1));
    const n = decimate(ring, cols, i0, i1, Math.ceil(buckets), this.scratch);
    this.points = n;
    const data = [this.scratch.x.subarray(0, n), ...this.scratch.ys.map((y) => y.subarray(0, n))];
    this.u.setData(data);
    this.data = data;
  }
}

/** All plots of the page, drawn together once per animation frame when data changed. */
export class Plots {
  constructor(container, getWindow) {
    this.list = PLOT_SPECS.map((spec) => new Plot(spec, container, getWindow));
    this.byId = Object.fromEntries(this.list.map((p) => [p.spec.id, p]));
  }

  /** Apply a session configuration: voltage shown with the motor model, limits, mu band. */
  configure(config) {
    const motor = !!config["actuator.motor"];
    // infinities arrive as null (stream) or "inf" (REST): both mean "no limit"
    const limit = (v) => (v === null || v === undefined || v === "" ? Infinity : Number(v));
    const tauMax = limit(config["actuator.tau_max"]);
    const vs = limit(config["actuator.v_supply"]);
    const tau = this.byId.tau;
    tau.setSeriesVisible(1, motor);
    tau.limits.y = Number.isFinite(tauMax) ? [-tauMax, tauMax] : [];
    tau.limits.V = motor && Number.isFinite(vs) ? [-vs, vs] : [];
    const name = config["controller.name"];
    const mu = limit(config[`controller.${name}.mu`]);
    this.byId.sigma.band = Number.isFinite(mu) && mu > 0 ? [-mu, mu] : null;
    for (const p of this.list) p.u.redraw(false, false);
  }

  draw(ring, tEnd) {
    for (const p of this.list) p.draw(ring, tEnd);
  }
}

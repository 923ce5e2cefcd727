// Compare controllers: run several controllers headless on the session's scenario and push
// (POST /api/compare), overlay their q1 (the IWIP's θ1, the TORA's x in m) and tau in uPlot plots, show
// their metrics side by side (names and units: the system's, as the answer or GET /api/systems gives them), and optionally draw the runs as faint ghosts in the 3D view (as the session's system)
// (POST/DELETE /api/sessions/{id}/ghosts). The traces come decimated by the server
// (min/max preserving, <= 2000 points per series); the metrics are of the full-rate runs.

import uPlot from "/vendor/uplot/uPlot.esm.js";
import { api, sessionPath } from "./api.js";
import { compareGhosts } from "./ghosts.js";
import { el, fmt } from "./params.js";
import { shownUnit } from "./scope.js";

const COLOURS = ["#1f6feb", "#e8590c", "#2f9e44", "#7048e8", "#c92a2a", "#0c8599"];
const DEFAULT_PICK = ["smc", "stw", "rise", "astw"];
/** The metrics of the table: [key, label]; their units are the system's (its `metric_units`). */
const METRICS = [
  ["ise", "ISE"],
  ["iae", "IAE"],
  ["settling_time", "settling"],
  ["peak_tau", "peak |τ|"],
  ["chattering", "chattering"],
];

/**
 * [name, unit] of q1 for `system` ({name, coordinates: [{name, unit}, ...]}: GET /api/systems' or
 * the compare answer's): the system's own (the TORA's x, m); the IWIP keeps its θ1.
 */
function q1Names(system) {
  const q1 = system?.coordinates?.[0];
  if (!q1) return ["θ1", "rad"]; // no system known (GET /api/systems failed): the IWIP's
  return [system.name === "iwip" ? "θ1" : q1.name, q1.unit];
}

/** One overlay plot of column `col` for every run (a shared time axis, s). */
class Overlay {
  constructor(parent, title, unit, testid) {
    this.body = el("div", { class: "compare-plot", "data-testid": testid });
    this.heading = el("h3", { class: "small", "data-testid": `${testid}-title` });
    parent.append(this.heading, this.body);
    this.rename(title, unit);
    this.u = null;
    // follow the panel's width (the drawer changes with the window): never wider than the panel
    new ResizeObserver(() => {
      const w = Math.max(240, Math.floor(this.body.clientWidth));
      if (this.u && w !== this.u.width) this.u.setSize({ width: w, height: this.u.height });
    }).observe(this.body);
  }

  /** Name the plot `title` [`unit`]. */
  rename(title, unit) {
    this.title = title;
    this.heading.textContent = `${title} [${unit}]`;
  }

  /** Redraw with `runs` (each `{controller, trace}`), column `col`. */
  show(runs, col) {
    if (this.u) this.u.destroy();
    // the runs share the decimation grid only when their lengths match: join on run 0's t
    const t = runs[0].trace.t;
    const data = [t, ...runs.map((r) => (r.trace.t.length === t.length ? r.trace[col] : resample(r.trace, col, t)))];
    const width = Math.max(240, this.body.clientWidth || 300);
    const opts = {
      width,
      height: 150,
      legend: { show: false }, // the metrics table's coloured names are the legend
      scales: { x: { time: false } },
      axes: [{ label: "t [s]" }, {}],
      series: [{ label: "t" }, ...runs.map((r, i) => ({ label: r.controller, stroke: COLOURS[i % COLOURS.length], width: 1.5 }))],
    };
    this.u = new uPlot(opts, data, this.body);
  }
}

/** Linear interpolation of `trace[col]` onto times `t` (s). */
function resample(trace, col, t) {
  const ts = trace.t;
  const ys = trace[col];
  const out = new Array(t.length);
  let j = 0;
  for (let i = 0; i < t.length; i++) {
    while (j < ts.length - 2 && ts[j + 1] < t[i]) j++;
    const a = ts[j];
    const b = ts[j + 1] ?? a;
    const f = b > a ? Math.min(1, Math.max(0, (t[i] - a) / (b - a))) : 0;
    out[i] = ys[j] + f * ((ys[j + 1] ?? ys[j]) - ys[j]);
  }
  return out;
}

class Compare {
  constructor(lab, root) {
    this.lab = lab;
    this.root = root;
    this.result = null;
    this.boxes = {};
    const names = (lab.controllers || []).map((c) => c.name).filter((n) => n !== "none");
    const picks = el("div", { class: "compare-picks" });
    for (const name of names) {
      const box = el("input", { type: "checkbox", checked: DEFAULT_PICK.includes(name), "data-testid": `compare-pick-${name}` });
      this.boxes[name] = box;
      picks.append(el("label", { class: "field inline small" }, box, ` ${name}`));
    }
    this.duration = el("input", { type: "number", min: "1", max: "120", step: "1", value: "10", "data-testid": "compare-duration" });
    this.pushT = el("input", { type: "number", min: "0", step: "0.5", value: "2", "data-testid": "compare-push-t" });
    this.runBtn = el("button", { class: "accent", text: "Run comparison", "data-testid": "compare-run" });
    this.ghosts = el("input", { type: "checkbox", disabled: true, "data-testid": "compare-ghosts" });
    this.note = el("p", { class: "muted small", "data-testid": "compare-status" });
    const plots = el("div", { class: "compare-plots" });
    this.table = el("table", { class: "compare-metrics", "data-testid": "compare-metrics" });
    root.append(
      el("h2", { text: "Compare controllers" }),
      el("p", { class: "muted small", text: "headless runs of the session's scenario and the push below, same start" }),
      picks,
      el(
        "div",
        { class: "push-line" },
        el("label", { class: "field inline small" }, "duration ", this.duration, " s"),
        el("label", { class: "field inline small" }, "push at ", this.pushT, " s"),
        this.runBtn,
        el("label", { class: "field inline small" }, this.ghosts, " show ghosts in 3D"),
      ),
      this.note,
      plots,
      this.table,
    );
    this.theta1 = new Overlay(plots, ...q1Names(lab.system), "compare-plot-theta1");
    this.tau = new Overlay(plots, "τ", "N m", "compare-plot-tau");
    this.runBtn.addEventListener("click", () => this.run());
    this.ghosts.addEventListener("change", () => this.setGhosts(this.ghosts.checked));
    // before a result, the plot is named in the session's system (system_names.js keeps lab.system)
    lab.listeners.add((kind) => {
      if ((kind === "info" || kind === "reset") && !this.result) this.theta1.rename(...q1Names(lab.system));
    });
  }

  picked() {
    return Object.entries(this.boxes)
      .filter(([, b]) => b.checked)
      .map(([n]) => n);
  }

  /** The request: the session's configuration, the page's push force, the panel's times. */
  request() {
    const body = { session: this.lab.session, controllers: this.picked(), duration: Number(this.duration.value) };
    const force = Number(document.getElementById("push-force")?.value);
    const push = { t: Number(this.pushT.value) };
    if (Number.isFinite(force)) push.force = force;
    const dur = this.lab.config?.["push.duration"];
    if (typeof dur === "number") push.duration = dur;
    body.push = push;
    return body;
  }

  async run() {
    this.runBtn.disabled = true;
    this.root.dataset.state = "running";
    this.note.textContent = "running…";
    try {
      const t0 = performance.now();
      this.result = await api("POST", "/api/compare", this.request());
      this.show(this.result);
      const ms = Math.round(performance.now() - t0);
      this.note.textContent = `${this.result.runs.length} runs of ${fmt(this.result.duration)} s in ${ms} ms (traces decimated to ≤ ${this.result.max_points} points, min/max kept)`;
      this.ghosts.disabled = false;
      if (this.ghosts.checked) await this.setGhosts(true);
      this.root.dataset.state = "done";
    } catch (err) {
      this.note.textContent = `compare failed: ${err.message}`;
      this.root.dataset.state = "error";
    } finally {
      this.runBtn.disabled = false;
    }
  }

  /** Show `result` (POST /api/compare's answer), named and in the units of its `system`. */
  show(result) {
    this.theta1.rename(...q1Names(result.system));
    this.theta1.show(result.runs, "theta1");
    this.tau.show(result.runs, "tau");
    const units = result.system?.metric_units ?? {};
    const th = ([key, label]) => el("th", { text: label, title: `${label} [${shownUnit(units[key])}]`, "data-unit": units[key] ?? "" });
    const head = el("tr", {}, el("th", { text: "run" }), ...METRICS.map(th));
    const rows = result.runs.map((r, i) => {
      const cells = METRICS.map(([key]) => {
        const v = r.metrics[key];
        const td = el("td", { text: typeof v === "number" ? fmt(v) : "–", "data-col": key });
        td.dataset.value = typeof v === "number" ? String(v) : "";
        return td;
      });
      const name = el("td", { text: r.controller + (r.diverged ? " (diverged)" : "") });
      name.style.borderLeft = `4px solid ${COLOURS[i % COLOURS.length]}`; // the plot's colour; the text stays ink (contrast)
      return el("tr", { "data-testid": `compare-row-${r.controller}` }, name, ...cells);
    });
    this.table.replaceChildren(el("thead", {}, head), el("tbody", {}, ...rows));
  }

  async setGhosts(on) {
    try {
      if (on && this.result) {
        await compareGhosts(this.lab, this.result.id); // this page's ghosts (web/js/ghosts.js)
        this.root.dataset.ghosts = "on";
      } else {
        await compareGhosts(this.lab, null);
        this.root.dataset.ghosts = "off";
      }
    } catch (err) {
      this.note.textContent = `ghosts: ${err.message}`;
    }
  }
}

/** Mount the compare panel in `#compare` for the page `lab`. */
export function initCompare(lab) {
  const root = document.getElementById("compare");
  if (!root) return null;
  const compare = new Compare(lab, root);
  lab.compare = compare;
  root.dataset.ready = "1";
  return compare;
}

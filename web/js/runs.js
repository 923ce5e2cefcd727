// The runs drawer: the stored runs of the run library (GET /api/runs, docs/api.md "Run
// library") that this browser may see, with rename, tags, delete, downloads (CSV, replay
// JSON, .mat), their metrics side by side, and "keep as reference": a stored run's traces
// overlaid faint and dashed on the live plots at the same simulation time and as a ghost
// pendulum in the 3D view (web/js/ghosts.js, at the live run's time). The page's
// listeners get ("reference", {id, name} | null) when the reference changes.

import { api, ApiError, token } from "./api.js";
import { decodeBinary } from "./stream.js";
import { referenceGhost } from "./ghosts.js";
import { el } from "./params.js";
import { fmtValue, shownUnit } from "./scope.js";

const MAX_POINTS = 50_000; // rows of a reference run fetched (a longer run comes every k-th step)
const DETAIL_POINTS = 60_000; // rows of a full-rate segment of it around the window shown
/** Metrics compared side by side: [key, label]; each run's units are its system's (GET /api/systems' metric_units). */
const METRICS = [
  ["ise", "ISE"],
  ["iae", "IAE"],
  ["settling_time", "settling"],
  ["peak_tau", "peak |τ|"],
  ["chattering", "chattering τ"],
  ["chattering_cmd", "chattering u"],
  ["control_energy", "control energy"],
  ["max_abs_theta1", "max |θ1|"],
  ["saturated_time", "saturated"],
  ["final_wheel_speed", "final wheel speed"],
];
const COMMAND_RATE = "N m/s or V/s"; // chattering u: the run's actuator's (torque or voltage command), not in its listing
const TAG_RE = /^[A-Za-z0-9_.:-]{1,40}$/;

function when(unix) {
  if (!Number.isFinite(unix)) return "";
  const d = new Date(unix * 1000);
  return d.toLocaleString(undefined, { month: "short", day: "numeric", hour: "2-digit", minute: "2-digit", second: "2-digit" });
}

class RunsDrawer {
  constructor(lab, root) {
    this.lab = lab;
    this.root = root;
    this.runs = [];
    this.selected = new Set();
    this.reference = null; // {id, name}
    this.maxPoints = MAX_POINTS;
    this.fetchingDetail = false;
    this.status = el("div", { class: "muted small", "data-testid": "runs-status" });
    const refresh = el("button", { type: "button", class: "small", text: "↻ Refresh", "data-testid": "runs-refresh" });
    refresh.addEventListener("click", () => this.refresh());
    this.compareBtn = el("button", { type: "button", class: "small", text: "Compare selected", "data-testid": "runs-compare" });
    this.compareBtn.title = "the selected runs' metrics side by side";
    this.compareBtn.addEventListener("click", () => this.compare());
    this.list = el("div", { class: "runs-list", "data-testid": "runs-list" });
    this.compareBox = el("div", { class: "runs-compare", "data-testid": "runs-compare-box" });
    root.append(
      el("h2", { text: "Stored runs" }),
      el(
        "p",
        { class: "muted small" },
        "Every run that is reset, forked, finished or diverged is kept (and the live one as it goes). ",
        "Keep one as a reference to see it under the live traces at the same time.",
      ),
      el("div", { class: "buttons" }, refresh, this.compareBtn),
      this.status,
      this.list,
      this.compareBox,
    );
    // refresh when the drawer shows this panel, and after a run was stored (reset, new preset)
    new MutationObserver(() => {
      if (!root.hidden) this.refresh();
    }).observe(root, { attributes: true, attributeFilter: ["hidden"] });
    lab.listeners.add((kind) => {
      if (kind === "reset" && !root.hidden) setTimeout(() => this.refresh(), 300);
    });
  }

  async refresh() {
    try {
      this.runs = await api("GET", "/api/runs");
    } catch (err) {
      this.status.textContent = err instanceof ApiError && err.status === 404 ? err.message : `could not list the runs: ${err.message || err}`;
      return;
    }
    const ids = new Set(this.runs.map((r) => r.id));
    for (const id of [...this.selected]) if (!ids.has(id)) this.selected.delete(id);
    this.status.textContent = this.runs.length ? `${this.runs.length} stored run${this.runs.length === 1 ? "" : "s"}` : "no stored run yet";
    this.render();
  }

  render() {
    const rows = this.runs.map((r) => this.row(r));
    this.list.replaceChildren(...rows);
    this.compareBtn.disabled = this.selected.size === 0;
  }

  row(r) {
    const id = r.id;
    const tid = (what) => `runs-${what}-${id}`;
    const pick = el("input", { type: "checkbox", checked: this.selected.has(id), "data-testid": tid("select") });
    pick.setAttribute("aria-label", `select run ${r.name || id} for the comparison`);
    pick.addEventListener("change", () => {
      if (pick.checked) this.selected.add(id);
      else this.selected.delete(id);
      this.compareBtn.disabled = this.selected.size === 0;
    });
    const name = el("input", { type: "text", value: r.name || "", maxLength: 200, class: "runs-name", "data-testid": tid("name") });
    name.setAttribute("aria-label", "run name");
    name.addEventListener("change", () => this.patch(id, { name: name.value.trim() }, name));
    const tags = el("input", { type: "text", value: (r.tags || []).join(", "), class: "runs-tags", "data-testid": tid("tags") });
    tags.setAttribute("aria-label", "tags, separated by commas");
    tags.placeholder = "tags, comma separated";
    tags.addEventListener("change", () => {
      const list = tags.value.split(",").map((s) => s.trim()).filter(Boolean);
      const bad = list.find((t) => !TAG_RE.test(t));
      if (bad !== undefined) {
        tags.setCustomValidity(`tag ${JSON.stringify(bad)}: letters, digits and -_.: only`);
        tags.reportValidity();
        return;
      }
      tags.setCustomValidity("");
      this.patch(id, { tags: list }, tags);
    });
    const base = `/api/runs/${encodeURIComponent(id)}`;
    const link = (text, href, file, what) => el("a", { class: "button small", text, href, download: file, "data-testid": tid(what) });
    const stem = `iwip-run-${id}`;
    const kept = this.reference && this.reference.id === id;
    const keep = el("button", { type: "button", class: kept ? "small accent" : "small", text: kept ? "✓ Reference" : "Keep as reference", "data-testid": tid("keep") });
    keep.title = kept ? "drop this reference" : "overlay this run on the live plots (and as a ghost in 3D) at the same time";
    keep.addEventListener("click", () => (kept ? this.keep(null) : this.keep(r)));
    const del = el("button", { type: "button", class: "small danger", text: "Delete", "data-testid": tid("delete") });
    del.addEventListener("click", () => {
      if (del.dataset.armed !== "1") {
        del.dataset.armed = "1";
        del.textContent = "Delete? click again";
        setTimeout(() => {
          del.dataset.armed = "";
          del.textContent = "Delete";
        }, 4000);
        return;
      }
      this.remove(id);
    });
    if (r.state === "recording") del.disabled = true;
    const what = [r.preset, r.controller].filter(Boolean).join(" · ");
    const facts = el(
      "div",
      { class: "muted small" },
      `${r.state === "recording" ? (r.session === this.lab.session ? "this session's live run" : "recording") : r.reason || r.state} · ${what} · ${fmtValue(r.duration)} s · ${when(r.finished || r.updated || r.created)}`,
    );
    return el(
      "div",
      { class: kept ? "runs-row kept" : "runs-row", "data-testid": tid("row") },
      el("div", { class: "runs-line" }, pick, name, ...(r.shared ? [sharedBadge(tid("shared"))] : [])),
      facts,
      tags,
      el("div", { class: "buttons" }, keep, link("CSV", `${base}/export.csv`, `${stem}.csv`, "csv"), link("replay", `${base}/replay.json`, `${stem}-replay.json`, "replay"), link(".mat", `${base}/export.mat`, `${stem}.mat`, "mat"), del),
    );
  }

  async patch(id, body, input) {
    try {
      const info = await api("PATCH", `/api/runs/${encodeURIComponent(id)}`, body);
      const i = this.runs.findIndex((r) => r.id === id);
      if (i >= 0) this.runs[i] = { ...this.runs[i], ...info };
      input.setCustomValidity("");
      this.status.textContent = `run ${info.name || id} saved`;
      if (this.reference && this.reference.id === id && info.name) {
        this.reference.name = info.name;
        showChip(this.lab, this);
      }
    } catch (err) {
      input.setCustomValidity(err.message || String(err));
      input.reportValidity();
    }
  }

  async remove(id) {
    try {
      await api("DELETE", `/api/runs/${encodeURIComponent(id)}`);
    } catch (err) {
      this.status.textContent = `could not delete: ${err.message || err}`;
      return;
    }
    this.selected.delete(id);
    if (this.reference && this.reference.id === id) await this.keep(null);
    await this.refresh();
    this.compare();
  }

  /** Overlay stored run `r` on the live plots (null: remove the reference). */
  async keep(r) {
    const lab = this.lab;
    if (!r) {
      this.reference = null;
      lab.plots.setReference(null);
    } else {
      const cols = lab.plots.columns();
      let frame;
      try {
        frame = await rows(lab, r.id, { columns: cols.join(","), max_points: String(this.maxPoints) });
      } catch (err) {
        this.status.textContent = `could not load run ${r.name || r.id}: ${err.message || err}`;
        return;
      }
      this.reference = { id: r.id, name: r.name || r.id };
      // decimated (every k-th step): the window shown comes again at full rate when it is asked
      const need = frame.stride > 1 ? detailFetcher(lab, r.id, cols, this) : undefined;
      lab.plots.setReference({ id: r.id, name: this.reference.name, cols: frame.cols, need });
    }
    lab.reference = this.reference;
    showChip(lab, this);
    this.render();
    for (const cb of lab.listeners) {
      try {
        cb("reference", this.reference);
      } catch (err) {
        console.warn("listener failed", err);
      }
    }
    // the 3D view's ghost pendulum of the reference, at the live run's time (web/js/ghosts.js)
    try {
      await referenceGhost(lab, this.reference ? this.reference.id : null);
    } catch (err) {
      this.status.textContent = `no ghost of the reference in 3D: ${err.message || err}`;
    }
  }

  /** The selected runs' metrics side by side (as the library stored them with each run). */
  compare() {
    const runs = this.runs.filter((r) => this.selected.has(r.id));
    if (!runs.length) {
      this.compareBox.replaceChildren();
      return;
    }
    const head = el("tr", {}, el("th", { text: "metric" }), ...runs.map((r) => el("th", { text: r.name || r.id, title: `${r.preset} · ${r.controller}` })));
    const systems = runs.map((r) => (this.lab.systems || []).find((sys) => sys.name === (r.system ?? "iwip")));
    const q1 = new Set(systems.map((sys) => (sys && sys.name !== "iwip" ? sys.coordinates[0].name : "θ1")));
    const rows = METRICS.map(([key, label]) => {
      const vals = runs.map((r) => (r.metrics ? r.metrics[key] : undefined));
      const units = systems.map((sys) => (key === "chattering_cmd" ? COMMAND_RATE : shownUnit(sys?.metric_units?.[key])));
      const named = q1.size === 1 ? label.replace("θ1", [...q1][0]) : label; // one system: its q1's name
      return el(
        "tr",
        { "data-testid": `runs-metric-${key}` },
        el("th", { text: named, title: [...new Set(units)].join(" / ") }),
        ...vals.map((v, i) => el("td", { text: v === null ? "never" : fmtValue(v), title: units[i], "data-value": v === null || v === undefined ? "" : String(v) })),
      );
    });
    const facts = el(
      "tr",
      {},
      el("th", { text: "controller" }),
      ...runs.map((r) => el("td", { text: r.controller || "" })),
    );
    const table = el("table", { class: "runs-table", "data-testid": "runs-compare-table" }, el("thead", {}, head), el("tbody", {}, facts, ...rows));
    this.compareBox.replaceChildren(el("h3", { class: "small", text: "Metrics side by side" }), table);
  }
}

/** A stored run's rows (GET /api/runs/{id}/rows, binary) decoded: {n, stride, cols}. */
async function rows(lab, id, query) {
  const q = new URLSearchParams({ ...query, format: "binary" });
  const res = await fetch(`/api/runs/${encodeURIComponent(id)}/rows?${q}`, { credentials: "same-origin", headers: authHeaders() });
  if (!res.ok) throw new Error(`HTTP ${res.status}: ${(await res.text()).slice(0, 200)}`);
  return decodeBinary(await res.arrayBuffer(), allColumns(lab));
}

/**
 * `need(t0, t1)` for the plots: when the window shown is not inside the detail segment held,
 * fetch [t0 - w/2, t1 + w/2] (at most DETAIL_POINTS rows: full rate for a 30 s window at
 * 1 kHz; one request at a time).
 */
function detailFetcher(lab, id, cols, drawer) {
  let held = null; // [t0, t1] fetched or being fetched
  return (t0, t1) => {
    const w = t1 - t0;
    if (!(w > 0) || (held && held[0] <= t0 && t1 <= held[1]) || drawer.fetchingDetail) return;
    const a = Math.max(0, t0 - w / 2);
    const b = t1 + w / 2;
    drawer.fetchingDetail = true;
    rows(lab, id, { columns: cols.join(","), max_points: String(DETAIL_POINTS), t0: String(a), t1: String(b) })
      .then((frame) => {
        held = [a, b]; // (a very wide window may still come decimated: finer than the overview anyway)
        lab.plots.setReferenceDetail(id, a, b, frame.cols);
      })
      .catch((err) => console.warn("could not load the reference's detail:", err))
      .finally(() => {
        drawer.fetchingDetail = false;
      });
  };
}

function allColumns(lab) {
  const names = lab.stream && lab.stream.allColumns;
  if (names && names.length) return names;
  throw new Error("the stream has not said the log's columns yet");
}

function authHeaders() {
  return token ? { Authorization: `Bearer ${token}` } : {};
}

/** The mark of a run of the shared `default` session: every browser lists it (docs/api.md, "Run library"). */
function sharedBadge(testid) {
  const badge = el("span", { class: "runs-shared", text: "shared", "data-testid": testid });
  badge.title = "a run of the shared default session: every browser that opens the lab lists it, and may rename or delete it";
  return badge;
}

/** The reference chip in the plots' head: its name and a button that drops it. */
function showChip(lab, drawer) {
  const head = document.querySelector(".plots-head");
  if (!head) return;
  let chip = head.querySelector(".reference-chip");
  if (!drawer.reference) {
    chip?.remove();
    return;
  }
  if (!chip) {
    chip = el("span", { class: "reference-chip small", "data-testid": "reference-chip" });
    head.insertBefore(chip, head.querySelector(".spacer"));
  }
  const drop = el("button", { type: "button", class: "small", text: "✕", "data-testid": "reference-clear" });
  drop.setAttribute("aria-label", "drop the reference run");
  drop.addEventListener("click", () => drawer.keep(null));
  chip.replaceChildren(`reference: ${drawer.reference.name} `, drop);
}

/** Mount the runs drawer (`#runs`, a tool of the drawer) on the page `lab`. */
export function initRuns(lab) {
  const root = document.getElementById("runs");
  if (!root) return null;
  const drawer = new RunsDrawer(lab, root);
  lab.runs = drawer;
  return drawer;
}

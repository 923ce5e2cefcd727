// Stability panel: the session's analysis about the upright (GET /api/sessions/{id}/analysis):
// closed-loop eigenvalues in the s-plane (signed-log axes, 1/s), the sampled loop's poles in
// the z-plane with the unit circle, the zero dynamics on sigma = 0 and the inertia margin
// (kg m^2 and % of the model's I). Beside that linearisation, which cannot see the switching
// gains, the gain-dependent check (reaching at x0, state frozen; the sampled chattering band
// at dt) and a 5 s verification run, each labelled by what it assumes, and the verdict of the
// whole: the card turns red when it is "not verified" or "unstable". It says, in a student's
// words, what that means and what the analysis cannot see (local, linearised, equivalent
// control), and "does not apply" while the pendulum has fallen. Both planes carry ticks.
// Refreshed at once when this page's edit is answered (PATCH), debounced on the stream's
// "set" events (another client's edits) and after every reset. A TORA or Acrobot session's
// analysis (their linear analysis, SystemAnalysis) is drawn by web/js/analysis_systems.js in
// the same planes; "does not apply" there while the run has fallen or diverged.

import { api, sessionPath } from "./api.js";
import { el, fmt } from "./params.js";
import { Plane, cfmt } from "./planes.js";
import { SystemSection, systemSummary } from "./analysis_systems.js";

const DEBOUNCE_MS = 150;

/** What the analysis cannot see, in plain words (sim_core/analysis: local, linearised, equivalent control). */
const LIMITS = {
  local: "Local: it looks only at small motions near the upright. A big push or a large start angle can still make the pendulum fall.",
  linear: "Linearised: it replaces the equations by their straight-line approximation at the upright.",
  equivalent:
    "Equivalent control: for the sliding-mode laws the switching sign(σ) terms are replaced by the control that keeps σ at 0, so it cannot see chattering, the gains' adaptation or the reaching phase; the checks above look at those.",
  model: "The model: it trusts the plant as configured (with its dI); sensor noise and quantisation are not in it.",
};

/** The plain-words summary of an analysis `a` (or of a fallen run). */
function summary(a, fallen) {
  if (fallen) return "Does not apply: the pendulum has fallen. The analysis is about small motions near the upright; reset the run (or undo the change) and it applies again.";
  if (a.verdict === "verified") return "Near the upright this setting holds the pendulum: small deviations die out (every pole left of the imaginary axis, and inside the unit circle when sampled), and a short check run from the start stays up.";
  if (a.verdict === "unstable") return "Near the upright this setting does not hold the pendulum: a small deviation grows (a pole right of the imaginary axis, or outside the unit circle when sampled).";
  return "Not confirmed: one of the checks above fails (why: the red lines), even if the linearised loop below looks stable.";
}

class StabilityPanel {
  constructor(lab, root) {
    this.lab = lab;
    this.root = root;
    this.timer = 0;
    this.busy = false;
    this.again = false;
    this.version = 0;
    const planes = el("div", { class: "analysis-planes" });
    this.s = new Plane(planes, "s-plane, 1/s (signed log): × closed loop, ○ zero dynamics", "analysis-s-plane");
    this.z = new Plane(planes, "z-plane at dt: × sampled loop, unit circle", "analysis-z-plane");
    this.margin = el("dd", { "data-testid": "analysis-margin-abs", text: "–" });
    this.percent = el("dd", { "data-testid": "analysis-margin-pct", text: "–" });
    this.now = el("dd", { "data-testid": "analysis-now", text: "–" });
    this.zero = el("dd", { "data-testid": "analysis-zero-dynamics", text: "–" });
    this.gain = el("dd", { "data-testid": "analysis-sigma-gain", text: "–" });
    this.eig = el("dd", { "data-testid": "analysis-eigenvalues", text: "–" });
    this.disc = el("dd", { "data-testid": "analysis-discrete", text: "–" });
    this.note = el("p", { class: "muted small", "data-testid": "analysis-note" });
    this.summary = el("p", { class: "analysis-summary", "data-testid": "analysis-summary" });
    this.limits = el("ul", { class: "analysis-limits small", "data-testid": "analysis-limits" });
    this.fallen = false;
    this.verdict = el("p", { class: "analysis-verdict", "data-testid": "analysis-verdict", text: "–" });
    this.reasons = el("ul", { class: "analysis-reasons small", "data-testid": "analysis-verdict-reasons" });
    this.linearLabel = el("p", { class: "muted small analysis-label", "data-testid": "analysis-linear-label" });
    this.reach = el("dd", { "data-testid": "analysis-reaching", text: "–" });
    this.band = el("dd", { "data-testid": "analysis-chattering", text: "–" });
    this.run = el("dd", { "data-testid": "analysis-verification", text: "–" });
    this.bandLabel = el("dt", { text: "sampled at dt" });
    this.runLabel = el("dt", { text: "verified by a run" });
    this.reachRow = el("div", {}, el("dt", { text: "reaching at x0 (frozen)" }), this.reach);
    this.bandRow = el("div", {}, this.bandLabel, this.band);
    this.runRow = el("div", {}, this.runLabel, this.run);
    const row = (label, dd, title) => el("div", { title }, el("dt", { text: label }), dd);
    this.system = new SystemSection(); // the TORA's and the Acrobot's (web/js/analysis_systems.js)
    this.iwip = el(
      "div",
      { class: "analysis-iwip", "data-testid": "analysis-iwip" },
      this.reasons,
      el("dl", { class: "analysis-list" }, this.reachRow, this.bandRow, this.runRow),
      this.linearLabel,
      planes,
      el(
        "dl",
        { class: "analysis-list" },
        row("inertia margin dI <", this.margin, "largest I_true − I_model keeping the zero dynamics stable, kg m²"),
        row("margin, % of I_model", this.percent, "the unit of uncertainty.dI"),
        row("now", this.now, "the configured dI and whether it is inside the margin"),
        row("zero dynamics", this.zero, "roots of (dI − α1) s² − (1 + α1 m0_model g) s − m0_true g = 0, 1/s"),
        row("input gain of σ", this.gain, "d(σ_dot)/du = Θ (α1 − dI) / I_true, s: not positive, the law cannot steer σ to 0"),
        row("closed loop", this.eig, "Jacobian eigenvalues, 1/s"),
        row("sampled loop", this.disc, "poles z at the control period"),
      ),
      el("details", { class: "analysis-limits-box" }, el("summary", { class: "small", text: "What this cannot see" }), this.limits),
    );
    root.replaceChildren(
      el("h2", { text: "Stability about the upright" }),
      this.verdict,
      this.summary,
      this.iwip,
      this.system.root,
      el("details", { class: "analysis-expert" }, el("summary", { class: "small", text: "Details for the expert" }), this.note),
    );
    lab.listeners.add((kind, payload) => {
      if (kind === "patching") this.own = { ...(this.own || {}), ...(payload || {}) }; // this page's edit, sent
      else if (kind === "patched") this.refresh(); // ... answered: in effect now (its "set" event needs no second look)
      else if (kind === "event" && payload?.kind === "set") {
        const mine = Object.entries(payload.changes || {}).every(([k, v]) => this.own && k in this.own && this.own[k] === v);
        if (!mine) this.schedule();
      } else if (kind === "reset") this.schedule();
      else if (kind === "batch" || kind === "hello" || kind === "info") this.showFallen(this.gone());
    });
    this.schedule();
  }

  schedule() {
    clearTimeout(this.timer);
    this.timer = setTimeout(() => this.refresh(), DEBOUNCE_MS);
  }

  /** Whether the run has fallen or diverged (the stream's status): the analysis does not apply. */
  gone() {
    const st = this.lab.status;
    return !!st?.fallen || st?.state === "diverged";
  }

  async refresh() {
    if (this.busy) {
      this.again = true;
      return;
    }
    this.busy = true;
    try {
      this.show(await api("GET", sessionPath(this.lab.session, "/analysis")));
    } catch (err) {
      this.note.textContent = `analysis failed: ${err.message || err}`;
      this.root.dataset.state = "error";
    } finally {
      this.busy = false;
      if (this.again) {
        this.again = false;
        this.refresh();
      }
    }
  }

  show(a) {
    this.data = a;
    if (typeof a.system === "string") return this.showSystem(a); // a TORA or Acrobot session
    this.system.hide();
    this.iwip.hidden = false;
    const m = a.margin;
    const zd = a.zero_dynamics;
    if (m && typeof m.dI_max === "number") {
      this.margin.textContent = `${fmt(m.dI_max)} kg m²`;
      this.percent.textContent = `${fmt(m.percent_of_I_model)} %`;
    } else {
      this.margin.textContent = m ? (m.unbounded ? "unbounded" : "none") : "n/a";
      this.percent.textContent = m ? m.note || "–" : "n/a";
    }
    this.margin.dataset.value = m && typeof m.dI_max === "number" ? String(m.dI_max) : "";
    this.percent.dataset.value = m && typeof m.percent_of_I_model === "number" ? String(m.percent_of_I_model) : "";
    this.now.textContent = m ? `dI = ${fmt(m.dI)} kg m² (${fmt(m.dI_percent)} %): ${m.stable ? "stable" : "unstable"}` : "–";
    this.now.className = m ? (m.stable ? "ok" : "bad") : "";
    this.zero.textContent = zd ? `${zd.eigenvalues.map(cfmt).join(", ")} (${zd.stable ? "stable" : "unstable"})` : "n/a (no sliding variable)";
    const zmax = Math.max(...a.discrete_poles.map((z) => Math.hypot(z.re, z.im)));
    this.disc.textContent = a.discrete_poles.length
      ? `max |z| = ${fmt(zmax)} at dt = ${fmt(a.dt)} s (${a.discrete_stable ? "stable" : "unstable"})`
      : "n/a (no equivalent control)";
    const g = a.sigma_input_gain;
    this.gain.textContent = typeof g === "number" ? `${fmt(g)} s${g > 0 ? "" : " (wrong sign)"}` : "n/a";
    this.gain.className = typeof g === "number" ? (g > 0 ? "ok" : "bad") : "";
    this.eig.textContent = a.eigenvalues.length ? a.eigenvalues.map(cfmt).join(", ") : "n/a";
    this.note.textContent = `${a.controller}: Jacobian ${a.jacobian_method}; sampled loop: ${a.sampled_law}. ${a.notes.join("; ")}.`;
    const sliding = !!a.linearisation_assumes;
    this.limits.replaceChildren(...[LIMITS.local, LIMITS.linear, ...(sliding ? [LIMITS.equivalent] : []), LIMITS.model].map((t) => el("li", { text: t })));
    const sets = [{ points: a.eigenvalues, colour: "#1f6feb", marker: "x" }];
    if (zd) sets.push({ points: zd.eigenvalues, colour: "#e8590c", marker: "o" });
    this.s.draw(sets, false);
    this.z.draw([{ points: a.discrete_poles, colour: "#2f9e44", marker: "x" }], true);
    this.showGainCheck(a);
    this.version++;
    this.root.dataset.version = String(this.version);
    this.showFallen(this.gone(), true);
  }

  /** A TORA's or Acrobot's analysis `a` (SystemAnalysis): its own part of the panel. */
  showSystem(a) {
    this.iwip.hidden = true;
    this.system.show(a);
    this.note.textContent = `${a.system}, ${a.controller}: ${a.how}.${a.note ? ` ${a.note}.` : ""} iwip-lab analyze --preset ${a.preset ?? "…"} prints the same.`;
    this.verdict.dataset.verdict = a.stable ? "stable" : "unstable";
    this.version++;
    this.root.dataset.version = String(this.version);
    this.showFallen(this.gone(), true);
  }

  /** The state and the summary: "does not apply" while the pendulum has fallen (the stream's status). */
  showFallen(fallen, force = false) {
    const a = this.data;
    if (!a || (fallen === this.fallen && !force)) return;
    this.fallen = fallen;
    const other = typeof a.system === "string";
    const verdict = other ? (a.stable ? "stable (linearised)" : "unstable (linearised)") : a.verdict;
    const ok = other ? a.stable : a.verdict === "verified";
    this.summary.textContent = other ? systemSummary(a, fallen) : summary(a, fallen);
    this.summary.dataset.applies = String(!fallen);
    const down = other ? "the run has fallen or diverged" : "the pendulum has fallen";
    this.verdict.textContent = fallen ? `verdict: does not apply (${down})` : `verdict: ${verdict}`;
    this.verdict.className = `analysis-verdict ${fallen ? "" : ok ? "ok" : "bad"}`;
    const state = other ? (ok ? "stable" : "unstable") : ok ? "stable" : a.verdict === "unstable" ? "unstable" : "not-verified";
    this.root.dataset.state = fallen ? "not-applicable" : state;
  }

  /** The verdict, its reasons and the gain-dependent figures, each titled by what it assumes. */
  showGainCheck(a) {
    const ok = a.verdict === "verified";
    this.verdict.textContent = `verdict: ${a.verdict}`;
    this.verdict.className = `analysis-verdict ${ok ? "ok" : "bad"}`;
    this.verdict.dataset.verdict = a.verdict;
    this.reasons.replaceChildren(...(ok ? [] : a.verdict_reasons.map((r) => el("li", { text: r }))));
    this.linearLabel.textContent = a.linearisation_assumes ? `below: ${a.linearisation_assumes}` : "below: linearised at the upright";
    const r = a.reaching;
    const t = (v) => (typeof v === "number" ? `${fmt(v)} s` : "never");
    this.reach.textContent = r ? `${t(r.t_reach)} vs fall ${t(r.t_fall)}` : "n/a";
    this.reach.className = r ? (r.ok ? "ok" : "bad") : "";
    this.reachRow.title = r ? `${r.assumes}: ${r.reason}` : "";
    const b = a.chattering;
    this.band.textContent = b ? `|σ| ${fmt(b.sigma_band)} rad, τ ±${fmt(b.tau_swing)} N m` : "n/a";
    this.band.className = b ? (b.ok ? "ok" : "bad") : "";
    this.bandRow.title = b ? `${b.assumes}: ${b.reason}` : "";
    this.bandLabel.textContent = `sampled at dt = ${fmt(a.dt)} s`;
    const v = a.verification;
    this.run.textContent = v
      ? `|θ1| ${typeof v.final_theta1 === "number" ? fmt(Math.abs(v.final_theta1)) : "n/a"} rad, sat. ${fmt(100 * v.saturated_fraction)} %${v.diverged ? ", diverged" : ""}`
      : "none";
    this.run.className = v ? (v.ok ? "ok" : "bad") : "";
    this.runRow.title = v ? `${v.assumes}: ${v.reason}` : "";
    this.runLabel.textContent = v ? `verified by a ${fmt(v.duration)} s run` : "verified by a run";
  }
}

/** Mount the stability panel in `#analysis` for the page `lab`. */
export function initAnalysis(lab) {
  const root = document.getElementById("analysis");
  if (!root) return null;
  const panel = new StabilityPanel(lab, root);
  lab.analysis = panel;
  root.dataset.ready = "1";
  return panel;
}

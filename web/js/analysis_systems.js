// The stability panel's part for the TORA and the Acrobot (GET .../analysis answers their
// SystemAnalysis, server/api/system_analysis.py): the open loop, the closed loop (the ideal
// sliding mode on the model's sigma = 0: the zero dynamics and -1/alpha1; or the sampled LQR),
// the TORA's margin c Delta(m e) < alpha1 with its numbers, and the poles in the s-plane (and
// the LQR's in the z-plane) drawn by web/js/planes.js, all said in a student's words.

import { el, fmt } from "./params.js";
import { Plane, cfmt } from "./planes.js";

const NAMES = { tora: "the TORA", acrobot: "the Acrobot" };
const REST = { tora: "its rest point (the cart still at 0, the rotor at its target angle)", acrobot: "the upright" };

/** What this analysis cannot see, in plain words, for analysis `a`. */
function limits(a) {
  const out = [
    `Local: it looks only at small motions near ${REST[a.system] || "the upright"}. A big push or a large start can still make it fail.`,
    "Linearised: it replaces the equations by their straight-line approximation there.",
  ];
  if (a.zero_dynamics)
    out.push("Ideal sliding mode: it takes σ as held exactly at 0 (decaying at −1/α1), so it cannot see chattering, the gains' adaptation or the reaching phase.");
  if (a.system === "acrobot")
    out.push("The Acrobot's core is a saddle and its normal form not triangular: nothing here is global, its region of attraction is only estimated by runs (iwip-lab reproduce, Remark 1).");
  out.push("The model: it trusts the plant as configured (with its uncertainty); sensor noise and saturation are not in it.");
  return out;
}

/** The plain-words summary of `a` (or of a run that has fallen or diverged). */
export function systemSummary(a, gone) {
  const who = NAMES[a.system] || a.system;
  if (gone)
    return `Does not apply: the run has fallen or diverged. The analysis is about small motions near ${REST[a.system] || "the upright"}; reset the run (or undo the change) and it applies again.`;
  const local = a.local_only ? " Only near it: the Acrobot left alone is a saddle (open-loop poles right of the axis), so a larger start or push can still topple it." : "";
  if (a.stable)
    return `Near ${REST[a.system] || "the upright"} this setting holds ${who}: small deviations die out (every pole of the linearised closed loop is left of the imaginary axis).${local}`;
  return `Near ${REST[a.system] || "the upright"} this setting does not hold ${who}: a small deviation grows (a pole of the linearised closed loop is right of the imaginary axis).`;
}

/** The TORA's margin in words, with its numbers (kg m). */
function marginText(m) {
  return `the model may get m e wrong by up to α1/c = ${fmt(m.alpha1)} s / ${fmt(m.c)} s/(kg m) = ${fmt(m.me_margin)} kg m; now Δ(m e) = ${fmt(m.me_delta)} kg m: ${m.inside ? "inside" : "outside"} the margin`;
}

/** The TORA's and the Acrobot's part of the stability panel (hidden for the IWIP). */
export class SystemSection {
  constructor() {
    const dd = (testid) => el("dd", { "data-testid": testid, text: "–" });
    const row = (label, node, title) => el("div", { title }, el("dt", { text: label }), node);
    this.open = dd("analysis-system-open-loop");
    this.closed = dd("analysis-system-closed-loop");
    this.reaching = dd("analysis-system-reaching-pole");
    this.zero = dd("analysis-system-zero-dynamics");
    this.margin = el("p", { class: "small", "data-testid": "analysis-system-margin" });
    this.how = el("p", { class: "muted small analysis-label", "data-testid": "analysis-system-how" });
    this.limits = el("ul", { class: "analysis-limits small", "data-testid": "analysis-system-limits" });
    const planes = el("div", { class: "analysis-planes" });
    this.s = new Plane(planes, "s-plane, 1/s (signed log): × closed loop, ○ open loop", "analysis-system-s-plane");
    this.zFigure = el("div", { class: "analysis-planes" });
    this.z = new Plane(this.zFigure, "z-plane at dt: × sampled LQR loop, unit circle", "analysis-system-z-plane");
    this.root = el(
      "div",
      { class: "analysis-system", "data-testid": "analysis-system", hidden: true },
      this.how,
      planes,
      this.zFigure,
      el(
        "dl",
        { class: "analysis-list" },
        row("open loop", this.open, "poles of the plant's linearisation, 1/s"),
        row("closed loop", this.closed, "poles of the linearised closed loop, 1/s"),
        row("σ's decay −1/α1", this.reaching, "the ideal sliding mode's pole, 1/s"),
        row("zero dynamics", this.zero, "the closed loop's other poles: the motion on σ = 0, 1/s"),
      ),
      this.margin,
      el("details", { class: "analysis-limits-box" }, el("summary", { class: "small", text: "What this cannot see" }), this.limits),
    );
  }

  /** Show analysis `a` (a SystemAnalysis). */
  show(a) {
    this.root.hidden = false;
    this.root.dataset.system = a.system;
    const about = a.system === "tora" ? "its rest point" : "the upright";
    this.how.textContent = `below: ${a.how}, linearised about ${about}${a.local_only ? " (local only)" : ""}`;
    this.open.textContent = a.open_loop.map(cfmt).join(", ");
    this.closed.textContent = `${a.closed_loop.map(cfmt).join(", ")} (${a.stable ? "stable" : "unstable"})`;
    this.closed.className = a.stable ? "ok" : "bad";
    this.reaching.textContent = typeof a.reaching_pole === "number" ? cfmt({ re: a.reaching_pole, im: 0 }) : "n/a (no sliding variable)";
    this.zero.textContent = a.zero_dynamics ? a.zero_dynamics.map(cfmt).join(", ") : "n/a";
    const m = a.margin;
    this.margin.hidden = !m;
    this.margin.className = `small ${m ? (m.inside ? "ok" : "bad") : ""}`;
    this.margin.textContent = m ? `Margin (c Δ(m e) < α1): ${marginText(m)}.` : "";
    this.margin.dataset.value = m ? String(m.me_margin) : "";
    this.limits.replaceChildren(...limits(a).map((t) => el("li", { text: t })));
    this.s.draw(
      [
        { points: a.open_loop, colour: "#868e96", marker: "o" },
        { points: a.closed_loop, colour: "#1f6feb", marker: "x" },
      ],
      false,
    );
    this.zFigure.hidden = a.discrete_poles.length === 0;
    if (a.discrete_poles.length) this.z.draw([{ points: a.discrete_poles, colour: "#2f9e44", marker: "x" }], true);
  }

  hide() {
    this.root.hidden = true;
  }
}

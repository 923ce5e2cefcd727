// Help in the page (issue 30): the drawer's Help tool (web/js/layout.js) with "Try this first"
// (the four everyday tasks), a glossary of the symbols and words the page uses, and a link to
// the user guide the lab serves (/guide: docs/user-guide.md, web/js/guide.js). The Help tool
// opens by itself on this browser's first visit (localStorage HELP_SEEN). Every element with
// `data-term="NAME"` (the metrics, the status line, the scenario's labels) and the plot titles
// get the glossary's words as a tooltip. On the `default` session a notice in the top bar
// says it is shared with everybody who opens /.

export const HELP_SEEN = "iwip-help-seen"; // localStorage: the Help tool opened once already

/** Term -> [what the page writes, what it means]. */
export const GLOSSARY = {
  theta1: ["θ1", "the pendulum body's angle from the upright, rad (0 = upright)"],
  theta1d: ["θ1d", "the reference the controller steers θ1 to: on the testbed presets computed from noisy sensors, so it is drawn light"],
  sigma: ["σ", "the sliding variable: the controller drives σ to 0 and keeps it in the band ±μ; then θ1 follows θ1d"],
  mu: ["μ", "the width of the band around σ = 0 where the adaptive gains stop growing"],
  tau: ["τ", "the motor torque on the wheel, N m; its limits (saturation) are drawn as red lines"],
  ise: ["ISE", "integral of the squared error θ1 − θ1d over the run, rad² s: small when θ1 stays close, big errors weigh more"],
  iae: ["IAE", "integral of the absolute error |θ1 − θ1d| over the run, rad s"],
  settling: ["settling", "the time after which |θ1 − θ1d| stays inside its band; \"not yet\" while it has not settled"],
  peak: ["peak |τ|", "the largest torque the motor gave, N m"],
  chattering: ["chattering", "how much the control jumps: the total variation of τ (or of the command u) per second; sliding-mode laws chatter, super-twisting ones less"],
  rtf: ["RTF", "real-time factor: simulated seconds per wall second (1 = real time; the speed menu sets the target)"],
  lag: ["lag", "how late the server's loop is on the wall clock, ms"],
  reading: ["reading", "how the lab reads the paper where it is silent (a plant's values, a sensor's noise): iwip-lab readings lists them"],
  "at reset": ["at reset", "a value that takes effect at the next Reset (initial conditions, the step, k1(0)): the slider moves, the run changes when you reset"],
  preset: ["preset", "a scenario of the paper: the plant, the sensors, the disturbance and a controller's gains"],
  push: ["push", "a short force on the pendulum body (N, at a height above the pivot, for a duration): a marker on the plots"],
};

const TASKS = [
  ["Open a run of your own", "New private session (top bar) gives you a run nobody else drives; ▶ Start (or space) runs it."],
  ["Tune a gain live", "Move a slider under Gains, or type a value and press Enter: it applies at the next control step and is marked on the plots."],
  ["Push the pendulum", "Push now (or the d key), or drag the pendulum in the 3D view; watch θ1 come back in the first plot."],
  ["Export the run as CSV", "CSV of the run (Export card): one row per control step, every logged column, for a spreadsheet."],
];

function el(tag, props = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(props)) {
    if (k === "text") e.textContent = v;
    else e.setAttribute(k, v);
  }
  e.append(...children);
  return e;
}

/** The Help panel's content. */
function panel(lab) {
  const box = document.getElementById("help");
  const list = el("ol", { class: "help-tasks", "data-testid": "help-try-first" });
  for (const [what, how] of TASKS) list.append(el("li", {}, el("b", { text: what }), `: ${how}`));
  const terms = el("dl", { class: "help-glossary", "data-testid": "help-glossary" });
  for (const [name, [shown, meaning]] of Object.entries(GLOSSARY)) {
    terms.append(el("dt", { id: `term-${name.replace(" ", "-")}`, text: shown }), el("dd", { text: meaning }));
  }
  const done = el("button", { type: "button", class: "small", "data-testid": "help-done", text: "Got it" });
  done.addEventListener("click", () => lab.closeTool());
  box.replaceChildren(
    el("h3", { text: "Try this first" }),
    list,
    el("p", {}, done, " ", el("a", { href: "/guide", target: "_blank", rel: "noopener", "data-testid": "help-guide", text: "The user guide" }), " (every control, the CSV's columns, the command line)"),
    el("h3", { text: "Glossary" }),
    terms,
  );
}

/** Tooltips from the glossary on every [data-term] and on the plots' titles. */
function tooltips() {
  for (const e of document.querySelectorAll("[data-term]")) {
    const entry = GLOSSARY[e.dataset.term];
    if (entry) e.title = `${entry[0]}: ${entry[1]}`;
  }
  const plotTerms = { theta1: "theta1", sigma: "sigma", tau: "tau" };
  for (const [plot, term] of Object.entries(plotTerms)) {
    const title = document.querySelector(`[data-testid="plot-${plot}"] .plot-title`);
    if (title) title.title = `${title.textContent}. ${GLOSSARY[term][0]}: ${GLOSSARY[term][1]}`;
  }
}

/** Wire the Help tool, the tooltips and the shared-session notice of the page `lab`. */
export function initHelp(lab) {
  panel(lab);
  tooltips();
  const shared = document.getElementById("shared-notice");
  shared.hidden = lab.session !== "default";
  let seen = true;
  try {
    seen = localStorage.getItem(HELP_SEEN) === "1";
    localStorage.setItem(HELP_SEEN, "1");
  } catch {
    // no storage: no first-visit help (it would open at every visit)
  }
  if (!seen && !document.body.classList.contains("drawer-open")) lab.openTool("help");
}

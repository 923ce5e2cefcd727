// The 8-step tuning wizard panel and "tune for me" (issue 5; API in docs/api.md).
//
// The wizard's state lives on the server (GET/PUT /api/sessions/{id}/wizard ...), so a
// reload shows the same step. While a walk is active, the panel locks every parameter
// row the current step does not concern (disabled inputs + the `wizard-locked` mark) and
// highlights the ones it unlocks (`wizard-unlocked`); the readout is the server's verdict
// on the session's running simulation, refreshed every second. A step left while its aim was
// not met stays marked unmet (the server's `verdicts`), never green; Next on an unmet step
// asks to confirm first. At steps 4-8 the wizard runs each try itself ("Run a trial": a reset
// to the step's start with the values in the sliders, the whole scenario at once; "Search for
// me": the step's tries as the paper's step says, e.g. step 4 increases Θ until the pendulum
// moves); the readout then is that trial's verdict, labelled with the values it ran with. Save writes into the user's data folder (IWIP_DATA_DIR/presets,
// never the repository) and replaces an earlier save only with "replace" ticked.

import { api, ApiError, sessionPath } from "./api.js";
import { el, fmt, prettyUnit, shortName } from "./params.js";

const POLL_MS = 1000; // live readout refresh
const TUNE_POLL_MS = 250; // tuner progress refresh
const NAME_RE = /^[a-z0-9][a-z0-9-]{0,40}$/;

const short = shortName;

/** What "Search for me" does at steps 4-8 (server/api/wizard_trials.py), as the paper's steps say. */
const SEARCHES = {
  4: "increasing Θ (×2 from step 1's) until the pendulum moves from its initial condition",
  5: "raising ω₁ (×2) until raising it no longer pays",
  6: "raising γ₁ (×2) until raising it no longer pays",
  7: "raising ε, then η (×2) until raising them no longer pays",
  8: "raising kₘ (×2, k₁(0) following) until the behaviour is satisfactory",
};
const SEARCH_LABELS = { 4: "Increase Θ for me", 5: "Raise ω₁ for me", 6: "Raise γ₁ for me", 7: "Raise ε, η for me", 8: "Raise kₘ for me" };

function num(v) {
  if (v === null || v === undefined) return "–";
  if (typeof v === "boolean") return v ? "yes" : "no";
  if (typeof v === "number") return fmt(v);
  return String(v);
}

/** `text` followed by `unit` (the server's, from sim_core/tuning/units.py) as the page writes units; a pure number ("1") or a figure without one: `text` alone. */
function withUnit(text, unit) {
  return unit && unit !== "1" && text !== "–" ? `${text} ${prettyUnit(unit)}` : text;
}

/** The wizard panel of the page `lab` (window.iwipLab), mounted in `root`. */
class Wizard {
  constructor(lab, root) {
    this.lab = lab;
    this.root = root;
    this.view = null; // the server's wizard view
    this.timer = 0;
    this.tuneTimer = 0;
    this.tuneJob = null;
    this.busy = false;
    this.build();
    lab.listeners.add((kind) => {
      if (kind === "batch" || kind === "reset") this.applyLocks();
    });
  }

  path(rest = "") {
    return sessionPath(this.lab.session, rest);
  }

  async call(method, rest, body) {
    try {
      this.say("");
      return await api(method, this.path(rest), body);
    } catch (err) {
      this.say(err instanceof ApiError ? err.message : String(err.message || err), true);
      throw err;
    }
  }

  say(msg, error = false) {
    this.msg.textContent = msg;
    this.msg.className = `wizard-msg small ${error ? "error" : "muted"}`;
  }

  // -------------------------------------------------------------- layout
  build() {
    const b = (text, testid, onClick, cls = "") => {
      const btn = el("button", { text, "data-testid": testid, class: cls });
      btn.addEventListener("click", () => onClick().catch(() => null));
      return btn;
    };
    this.startBtn = b("Start the 8-step wizard", "wizard-start", () => this.start(), "accent");
    this.endBtn = b("End", "wizard-end", () => this.end(), "small");
    this.stepList = el("ol", { class: "wizard-steps", "data-testid": "wizard-step-list" });
    this.stepTitle = el("div", { class: "wizard-step-title", "data-testid": "wizard-step" });
    this.instruction = el("p", { class: "wizard-instruction", "data-testid": "wizard-instruction" });
    this.metMeans = el("p", { class: "muted small", "data-testid": "wizard-met-means" });
    this.metDetails = el("details", { class: "wizard-met-details" }, el("summary", { class: "small", text: "What “met” means" }), this.metMeans);
    this.prescribedBtn = b("Use the paper's values", "wizard-prescribed", () => this.prescribed(), "small");
    this.evaluateBtn = b("Record this try", "wizard-evaluate", () => this.evaluate(), "small");
    this.trialBtn = b("Run a trial", "wizard-trial", () => this.trial(), "small accent");
    this.trialBtn.title = "reset to this step's start with the values in the sliders and run the whole scenario";
    this.searchBtn = b("Search for me", "wizard-search", () => this.search(), "small");
    this.readoutHead = el("b", { text: "Live readout " });
    this.backBtn = b("◀ Back", "wizard-back", () => this.move("back"));
    this.nextBtn = b("Next ▶", "wizard-next", () => this.next(), "accent");
    this.confirmText = el("p", { class: "small", "data-testid": "wizard-confirm-text" });
    this.confirmBox = el(
      "div",
      { class: "wizard-confirm", "data-testid": "wizard-confirm", hidden: true, role: "alertdialog" },
      this.confirmText,
      el(
        "div",
        { class: "buttons" },
        b("Go on anyway", "wizard-confirm-next", () => this.move("next"), "small"),
        b("Stay on this step", "wizard-confirm-stay", async () => (this.confirmBox.hidden = true), "small"),
      ),
    );
    this.met = el("span", { class: "wizard-met", "data-testid": "wizard-met" });
    this.explanation = el("p", { class: "wizard-explanation small", "data-testid": "wizard-explanation" });
    this.values = el("dl", { class: "wizard-values small" });
    this.tries = el("div", { class: "wizard-tries small", "data-testid": "wizard-tries" });
    this.readout = el(
      "div",
      { class: "wizard-readout", "data-testid": "wizard-readout" },
      el("div", { class: "wizard-readout-head" }, this.readoutHead, this.met),
      this.explanation,
      this.values,
      this.tries,
    );
    this.saveName = el("input", { type: "text", value: "my-tuned", "data-testid": "wizard-save-name", class: "wizard-name" });
    this.saveName.setAttribute("aria-label", "preset name");
    this.saveName.addEventListener("input", () => this.updateExport());
    this.saveBtn = b("Save as preset", "wizard-save", () => this.save(), "small");
    this.overwrite = el("input", { type: "checkbox", "data-testid": "wizard-save-overwrite" });
    this.overwriteLabel = el("label", { class: "small wizard-overwrite", title: "replace a preset of this name that the wizard saved before (never one of the paper's)" }, this.overwrite, "replace");
    this.exportLink = el("a", { class: "button small", text: "Export", "data-testid": "wizard-export" });
    this.active = el(
      "div",
      { class: "wizard-active" },
      this.stepList,
      this.stepTitle,
      this.instruction,
      this.metDetails,
      el("div", { class: "buttons" }, this.prescribedBtn, this.trialBtn, this.searchBtn, this.evaluateBtn),
      this.readout,
      el("div", { class: "buttons wizard-nav" }, this.backBtn, this.nextBtn, this.endBtn),
      this.confirmBox,
      el("div", { class: "wizard-save-line" }, this.saveName, this.overwriteLabel, this.saveBtn, this.exportLink),
    );
    this.tuneBtn = b("Tune for me", "tune-button", () => this.tune());
    this.tuneBar = el("progress", { max: 1, value: 0, "data-testid": "tune-progress-bar" });
    this.tuneText = el("span", { class: "small muted", "data-testid": "tune-message" });
    this.tuneProgress = el("div", { class: "tune-progress", "data-testid": "tune-progress", hidden: true }, this.tuneBar, this.tuneText);
    this.tuneResult = el("div", { class: "tune-result small", "data-testid": "tune-result", hidden: true });
    this.msg = el("div", { class: "wizard-msg small muted", "data-testid": "wizard-message" });
    this.root.replaceChildren(
      el("h2", { text: "Tuning wizard" }),
      el("p", { class: "muted small", text: "The paper's 8-step algorithm for the ASTW, on this session's run." }),
      el("div", { class: "buttons" }, this.startBtn, this.tuneBtn),
      this.active,
      this.tuneProgress,
      this.tuneResult,
      this.msg,
    );
    this.active.hidden = true;
  }

  // -------------------------------------------------------------- state
  async load() {
    const [view, job] = await Promise.all([this.call("GET", "/wizard"), this.call("GET", "/tune")]);
    this.render(view);
    this.showJob(job);
    if (job.state === "running") this.pollTune();
  }

  schedule() {
    clearTimeout(this.timer);
    if (!this.view?.active) return;
    this.timer = setTimeout(async () => {
      if (!this.busy) {
        try {
          this.render(await api("GET", this.path("/wizard")));
        } catch {
          /* the next poll tries again */
        }
      }
      this.schedule();
    }, POLL_MS);
  }

  async act(method, rest, body) {
    this.busy = true;
    try {
      const view = await this.call(method, rest, body);
      this.render(view);
      return view;
    } finally {
      this.busy = false;
    }
  }

  start() {
    return this.act("PUT", "/wizard", {});
  }

  async end() {
    await this.call("DELETE", "/wizard");
    this.render({ active: false, steps: this.view?.steps || [] });
  }

  prescribed() {
    return this.act("POST", "/wizard/choose", { prescribed: true });
  }

  evaluate() {
    return this.act("POST", "/wizard/evaluate", { label: `try at t = ${fmt(this.lab.status?.t ?? 0)} s` });
  }

  /** Runs tries in the session (the plots show them); the buttons wait meanwhile. */
  async running(what, method, rest, body) {
    const buttons = [this.trialBtn, this.searchBtn, this.evaluateBtn, this.nextBtn, this.backBtn];
    for (const btn of buttons) btn.disabled = true;
    this.root.dataset.running = "1";
    try {
      const view = await this.act(method, rest, body);
      this.say(`${what}: ${view.tries?.length ?? 0} tries at this step so far`);
      return view;
    } finally {
      delete this.root.dataset.running;
      if (this.view) this.render(this.view);
    }
  }

  trial() {
    this.say("running the trial from this step's start…");
    return this.running("trial run", "POST", "/wizard/trial", {});
  }

  search() {
    this.say(`${SEARCHES[this.view?.current] || "searching"}…`);
    return this.running("search done", "POST", "/wizard/search");
  }

  move(dir) {
    this.confirmBox.hidden = true;
    return this.act("POST", `/wizard/${dir}`);
  }

  /** Next: at once when the step's aim is met, else after the user confirms. */
  async next() {
    const ro = this.view?.readout;
    if (ro?.met) return this.move("next");
    const n = this.view?.current;
    this.confirmText.textContent = `Step ${n} is not met: ${ro?.explanation || "its aim is not reached"} Go on anyway? It stays marked unmet.`;
    this.confirmBox.hidden = false;
    return null;
  }

  async save() {
    const name = this.saveName.value.trim();
    const res = await this.call("POST", "/wizard/save", { name, overwrite: this.overwrite.checked });
    this.say(`saved preset ${res.name} in ${res.path} (your data folder, not the repository)`);
    this.overwrite.checked = false;
  }

  updateExport() {
    const name = this.saveName.value.trim();
    const ok = NAME_RE.test(name);
    this.saveName.classList.toggle("invalid", !ok);
    this.exportLink.href = this.path(`/wizard/export?name=${encodeURIComponent(ok ? name : "tuned")}`);
    this.exportLink.setAttribute("download", `${ok ? name : "tuned"}.toml`);
  }

  // -------------------------------------------------------------- rendering
  render(view) {
    this.view = view;
    const on = !!view.active;
    this.active.hidden = !on;
    this.startBtn.textContent = on ? "Restart the wizard" : "Start the 8-step wizard";
    this.root.classList.toggle("wizard-on", on);
    if (on) {
      const n = view.current;
      this.stepList.replaceChildren(
        ...view.steps.map((s) => {
          const verdict = view.verdicts?.[String(s.number)];
          let cls = "";
          let state = "todo";
          if (s.applies === false) [cls, state] = ["skipped", "skipped"];
          else if (s.number === n) [cls, state] = ["current", "current"];
          else if (verdict) [cls, state] = verdict.met ? ["done", "met"] : ["unmet", "unmet"];
          const li = el("li", { class: cls, "data-step": String(s.number), "data-state": state, text: s.instruction });
          if (verdict && !verdict.met) li.title = `left unmet: ${verdict.explanation}`;
          // a step that does not apply on this system (the TORA's, the Acrobot's step 4): its reason, and Next passes over it
          if (s.applies === false) li.append(el("p", { class: "wizard-skipped muted", "data-testid": "wizard-skipped", text: s.skipped }));
          return li;
        }),
      );
      const unlocks = view.unlocked.length ? `unlocks ${view.unlocked.map(short).join(", ")}` : "sets no key (the model's values)";
      this.stepTitle.textContent = `Step ${n} of ${view.steps.length} · ${unlocks}`;
      this.stepTitle.dataset.step = String(n);
      this.instruction.textContent = view.step.instruction;
      this.metMeans.textContent = view.step.met_means;
      this.prescribedBtn.hidden = Object.keys(view.prescribed || {}).length === 0;
      this.trialBtn.hidden = this.searchBtn.hidden = !view.step.needs_run;
      this.searchBtn.textContent = SEARCH_LABELS[n] || "Search for me";
      this.searchBtn.title = SEARCHES[n] || "";
      const running = !!this.root.dataset.running;
      this.trialBtn.disabled = this.searchBtn.disabled = this.evaluateBtn.disabled = running;
      this.backBtn.disabled = n <= 1 || running;
      if (this.confirmBox.dataset.step !== String(n)) this.confirmBox.hidden = true; // another step
      this.confirmBox.dataset.step = String(n);
      this.nextBtn.disabled = n >= view.steps.length || running;
      this.renderReadout(view);
      this.updateExport();
    }
    this.applyLocks();
    this.schedule();
  }

  renderReadout(view) {
    const ro = view.readout;
    const met = !!ro?.met;
    this.met.textContent = met ? "✓ met" : "✗ not met";
    this.met.dataset.met = String(met);
    this.met.className = `wizard-met ${met ? "ok" : "no"}`;
    this.readout.dataset.step = String(ro?.step ?? view.current);
    this.readout.dataset.trial = view.trial ? "1" : "0";
    this.readoutHead.textContent = view.trial ? `Trial (${view.trial.label}) ` : "Live readout ";
    this.explanation.textContent = ro?.explanation || "";
    const units = ro?.units || {};
    const rows = [];
    for (const [k, v] of Object.entries(ro?.values || {})) {
      if (v !== null && typeof v === "object") continue; // trend, checks, keep: shown below
      rows.push(el("div", { "data-key": k }, el("dt", { text: k }), el("dd", { text: withUnit(num(v), units[k]) })));
    }
    const checks = ro?.values?.checks;
    if (checks) {
      for (const [k, c] of Object.entries(checks)) {
        const text = `${withUnit(num(c.value), units[k])} (limit ${withUnit(num(c.limit), units[k])}) ${c.ok ? "✓" : "✗"}`;
        rows.push(el("div", { class: c.ok ? "ok" : "no", "data-key": k }, el("dt", { text: k }), el("dd", { text })));
      }
    }
    this.values.replaceChildren(...rows);
    this.renderTries(view);
  }

  renderTries(view) {
    const tries = view.tries || [];
    if (!tries.length) {
      this.tries.replaceChildren(el("span", { class: "muted", text: view.step.needs_run ? "No try recorded at this step yet." : "" }));
      return;
    }
    const keys = view.unlocked;
    const cols = ["settling_time", "recovery_time", "ise", "iae", "chattering"];
    const units = Object.assign({}, ...tries.map((t) => t.units || {}));
    const th = (text, unit) => el("th", { text: unit && unit !== "1" ? `${text} (${prettyUnit(unit)})` : text });
    const head = el("tr", {}, el("th", { text: "#" }), el("th", { text: "run with" }), ...keys.map((k) => th(short(k), units[k])));
    if (view.step.needs_run) head.append(...["settling", "recovery", "ISE", "IAE", "chatter"].map((t, i) => th(t, units[cols[i]])));
    head.append(el("th", { text: "met" }));
    const body = tries.map((t, i) => {
      const tr = el("tr", { "data-testid": "wizard-try" }, el("td", { text: String(i + 1) }), el("td", { text: t.label || "–" }), ...keys.map((k) => el("td", { text: num(t.values[k]) })));
      if (view.step.needs_run) tr.append(...cols.map((c) => el("td", { text: num(t.metrics?.[c]) })));
      tr.append(el("td", { text: t.readout?.met ? "✓" : "✗" }));
      return tr;
    });
    this.tries.replaceChildren(el("table", {}, el("thead", {}, head), el("tbody", {}, ...body)));
  }

  /** Lock every parameter row the current step does not unlock; highlight those it does. */
  applyLocks() {
    const view = this.view;
    const on = !!view?.active;
    const unlocked = new Set(on ? view.unlocked : []);
    for (const row of document.querySelectorAll("#params .param, #plant-params .param")) {
      const key = row.dataset.key;
      const locked = on && !unlocked.has(key);
      const lit = on && unlocked.has(key);
      const was = row.classList.contains("wizard-locked");
      row.classList.toggle("wizard-locked", locked);
      row.classList.toggle("wizard-unlocked", lit);
      const inputs = row.querySelectorAll("input, select, button");
      if (locked) {
        for (const i of inputs) i.disabled = true;
        row.title = `locked by the wizard at step ${view.current}`;
      } else if (was) {
        for (const i of inputs) {
          if (i.type === "range") {
            const text = row.querySelector(".param-number")?.value ?? "";
            i.disabled = text === "auto" || /inf/.test(text);
          } else i.disabled = false;
        }
        row.title = key;
      }
    }
  }

  // -------------------------------------------------------------- tune for me
  async tune() {
    const job = await this.call("POST", "/tune", { budget: "quick" });
    this.showJob(job);
    this.pollTune();
  }

  pollTune() {
    clearTimeout(this.tuneTimer);
    this.tuneTimer = setTimeout(async () => {
      let job;
      try {
        job = await api("GET", this.path("/tune"));
      } catch {
        this.pollTune();
        return;
      }
      this.showJob(job);
      if (job.state === "running") this.pollTune();
    }, TUNE_POLL_MS);
  }

  showJob(job) {
    this.tuneJob = job;
    if (!job || job.state === "idle") return;
    const p = job.progress || {};
    this.tuneProgress.hidden = false;
    this.tuneProgress.dataset.state = job.state;
    this.tuneBar.value = job.state === "done" ? 1 : Number(p.fraction) || 0;
    this.tuneText.textContent = job.state === "running" ? `${Math.round(100 * (Number(p.fraction) || 0))} % · ${p.message || ""}` : job.state === "done" ? "done" : `${job.state}: ${job.error || ""}`;
    this.tuneBtn.disabled = job.state === "running";
    if (job.state !== "done" || !job.result) {
      this.tuneResult.hidden = true;
      return;
    }
    const r = job.result;
    const rows = Object.entries(r.tuned).map(([k, v]) => el("tr", {}, el("td", { text: short(k) }), el("td", { text: num(v) }), el("td", { class: "muted", text: num(r.preset_values?.[k]) })));
    const apply = el("button", { class: "small", text: "Apply to this run", "data-testid": "tune-apply" });
    apply.addEventListener("click", () => this.applyTuned(r.tuned).catch(() => null));
    const blob = new Blob([r.preset_toml], { type: "application/toml" });
    const exp = el("a", { class: "button small", text: "Export tuned preset", "data-testid": "tune-export", download: "tuned.toml", href: URL.createObjectURL(blob) });
    const skipped = (r.steps || []).filter((s) => s.applies === false).map((s) => el("p", { class: "muted", "data-testid": "tune-skipped", text: `Step ${s.number}: ${s.skipped}` }));
    this.tuneResult.replaceChildren(
      ...skipped,
      el("p", { "data-testid": "tune-verdict", "data-satisfactory": String(!!r.satisfactory), text: r.satisfactory ? "Satisfactory by step 8's criteria." : "Not satisfactory by step 8's criteria." }),
      el("table", {}, el("thead", {}, el("tr", {}, el("th", { text: "gain" }), el("th", { text: "tuned" }), el("th", { text: "preset" }))), el("tbody", {}, ...rows)),
      el("div", { class: "buttons" }, apply, exp),
    );
    this.tuneResult.hidden = false;
  }

  async applyTuned(tuned) {
    const changes = Object.fromEntries(Object.entries(tuned).filter(([, v]) => v !== null));
    await this.call("PATCH", "/params", changes);
    await this.call("POST", "/control", { action: "reset" });
    this.say("tuned gains applied; the run restarted");
  }
}

/** Mount the wizard panel in `#wizard` for the page `lab`; resolves once its state is loaded. */
export async function initWizard(lab) {
  const root = document.getElementById("wizard");
  if (!root) return null;
  const wizard = new Wizard(lab, root);
  lab.wizard = wizard;
  await wizard.load().catch((err) => console.warn("the wizard did not load:", err));
  root.dataset.ready = "1";
  return wizard;
}

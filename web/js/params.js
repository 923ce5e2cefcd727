// Parameter controls generated from the API's ParamSpecs (GET /api/controllers, /api/params).
//
// Each float parameter gets a slider (logarithmic when the spec says the gain spans
// decades), a numeric entry, its symbol and unit, and a reset button (↺) that goes back to
// the preset's value (the scenario's, `SessionInfo.preset_config`; the schema's default only
// without a preset). Moving a slider PATCHes the running session at once; requests are
// coalesced so that at most one is in flight and the latest value always wins. A typed value
// is sent once per edit (Enter and the blur that follows it are one edit).

const STEPS = 1000; // slider resolution
// a log slider spans LOG_DECADES either side of its value (re-centred after each move): about
// 3 % per pixel on a 150 px slider (six decades gave 10 %, issue 30)
export const LOG_DECADES = 1;

function finite(v) {
  return typeof v === "number" && Number.isFinite(v);
}

/** Compact number for display (4 significant digits). */
export function fmt(v) {
  if (v === null || v === undefined) return "auto";
  if (typeof v !== "number") return String(v);
  if (!Number.isFinite(v)) return v > 0 ? "inf" : "-inf";
  if (v === 0) return "0";
  const a = Math.abs(v);
  if (a >= 1e5 || a < 1e-3) return v.toExponential(3).replace(/\.?0+e/, "e");
  return String(+v.toPrecision(4));
}

/** A schema's ASCII unit as the page writes it beside a Greek symbol: kg m^2 as kg m², sqrt(rad) as √rad. */
export function prettyUnit(unit) {
  const sup = { "^2": "²", "^3": "³", "^-1": "⁻¹", "^-2": "⁻²" };
  return unit.replace(/\^-?\d/g, (m) => sup[m] ?? m).replace(/sqrt\(([^)]+)\)/g, "√$1");
}

/**
 * The slider's value range for a spec and its current value: the spec's bounds where they
 * are finite and sensible, else LOG_DECADES either side of the value (log) or ten times
 * the default's size (linear); always wide enough to hold `current`.
 */
export function sliderRange(spec, current) {
  const ref = [current, spec.default].find((v) => finite(v) && v !== 0) ?? 1;
  const mag = Math.abs(ref);
  let lo;
  let hi;
  if (spec.log_scale) {
    const span = 10 ** LOG_DECADES;
    lo = finite(spec.minimum) && spec.minimum > 0 ? Math.max(spec.minimum, mag / span) : mag / span;
    hi = finite(spec.maximum) ? Math.min(spec.maximum, mag * span) : mag * span;
    if (finite(current) && current > 0) {
      lo = Math.min(lo, current);
      hi = Math.max(hi, current);
    }
    if (!(hi > lo)) hi = lo * 10;
    return { lo, hi, log: true };
  }
  lo = finite(spec.minimum) ? spec.minimum : -10 * mag;
  hi = finite(spec.maximum) ? spec.maximum : 10 * mag;
  if (hi - lo > 40 * mag) {
    lo = Math.max(lo, ref - 10 * mag);
    hi = Math.min(hi, ref + 10 * mag);
    if (finite(spec.minimum) && spec.minimum >= 0) lo = Math.max(lo, spec.minimum);
  }
  if (finite(current)) {
    lo = Math.min(lo, current);
    hi = Math.max(hi, current);
  }
  if (!(hi > lo)) hi = lo + 1;
  return { lo, hi, log: false };
}

export function toSlider(range, v) {
  if (!finite(v)) return 0;
  if (range.log) {
    if (v <= range.lo) return 0;
    return Math.round((STEPS * Math.log(v / range.lo)) / Math.log(range.hi / range.lo));
  }
  return Math.round((STEPS * (v - range.lo)) / (range.hi - range.lo));
}

export function fromSlider(range, s) {
  const f = Math.min(1, Math.max(0, s / STEPS));
  const v = range.log ? range.lo * Math.pow(range.hi / range.lo, f) : range.lo + f * (range.hi - range.lo);
  return +v.toPrecision(4);
}

/**
 * Sends parameter changes to the session: at most one PATCH in flight, later values for the
 * same keys coalesced into the next request.
 */
export class Patcher {
  constructor(send, onResult, onError) {
    this.send = send; // async (changes) => answer
    this.onResult = onResult;
    this.onError = onError;
    this.queued = {};
    this.busy = false;
  }

  set(key, value) {
    this.queued[key] = value;
    if (!this.busy) this.flush();
  }

  /** Several keys in one request (undo, reset-all). */
  setMany(changes) {
    Object.assign(this.queued, changes);
    if (!this.busy) this.flush();
  }

  async flush() {
    const changes = this.queued;
    if (!Object.keys(changes).length) return;
    this.queued = {};
    this.busy = true;
    try {
      const answer = await this.send(changes);
      this.onResult(changes, answer);
    } catch (err) {
      this.onError(changes, err);
    } finally {
      this.busy = false;
      if (Object.keys(this.queued).length) this.flush();
    }
  }
}

/** Create an element with attributes (`class`, `text`, `data-*`, properties) and children. */
export function el(tag, attrs = {}, ...kids) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "class") e.className = v;
    else if (k === "text") e.textContent = v;
    else if (k.startsWith("data-")) e.setAttribute(k, v);
    else e[k] = v;
  }
  e.append(...kids);
  return e;
}

/** Short name of a dotted key: the test hook `param-<name>` uses it. */
export function shortName(key) {
  return key.split(".").pop();
}

/**
 * One parameter row. `onChange(key, value, source)` is called on user input (`source`
 * "slider" for the moves of a slider drag, which together are one edit).
 */
class ParamRow {
  constructor(spec, value, onChange, presetValue = () => spec.default) {
    this.spec = spec;
    this.onChange = onChange;
    this.presetValue = presetValue; // () => the value ↺ goes back to
    this.committed = null; // the typed text last sent (one PATCH per edit)
    this.dragging = false;
    const name = shortName(spec.key);
    const label = spec.symbol || name;
    const unit = spec.unit && spec.unit !== "1" ? prettyUnit(spec.unit) : "";
    const title = `${spec.key}: ${spec.description}` + (spec.tuning_steps?.length ? ` (tuning steps ${spec.tuning_steps.join(", ")})` : "");
    this.root = el("div", { class: "param", title, "data-key": spec.key });
    const head = el(
      "div",
      { class: "param-head" },
      el("span", { class: "param-symbol", text: label }),
      el("span", { class: "param-unit", text: unit }),
    );
    if (spec.live === false) head.append(el("span", { class: "badge at-reset", text: "at reset", title: "takes effect at the next reset" }));
    if (spec.tuning_steps?.length) head.append(el("span", { class: "badge muted", text: `step ${spec.tuning_steps.join(",")}` }));
    this.root.append(head);

    const line = el("div", { class: "param-line" });
    if (spec.kind === "bool") {
      this.input = el("input", { type: "checkbox", "data-testid": `param-${name}` });
      this.input.setAttribute("aria-label", `${label} (${spec.key})`);
      this.input.addEventListener("change", () => this.onChange(spec.key, this.input.checked));
      line.append(this.input);
    } else if (spec.kind === "choice") {
      this.input = el("select", { "data-testid": `param-${name}` });
      this.input.setAttribute("aria-label", `${label} (${spec.key})`);
      for (const c of spec.choices) this.input.append(el("option", { value: c, text: c }));
      this.input.addEventListener("change", () => this.onChange(spec.key, this.input.value));
      line.append(this.input);
    } else {
      this.range = sliderRange(spec, value);
      this.input = el("input", {
        type: "range",
        min: 0,
        max: STEPS,
        step: 1,
        "data-testid": `param-${name}`,
        "data-key": spec.key,
      });
      this.input.setAttribute("aria-label", `${label} (${spec.key})`);
      if (this.range.log) this.input.classList.add("log");
      this.number = el("input", { type: "text", class: "param-number", "data-testid": `param-${name}-value`, inputMode: "decimal" });
      this.number.setAttribute("aria-label", `${label} value`);
      this.input.addEventListener("pointerdown", () => (this.dragging = true));
      window.addEventListener("pointerup", () => (this.dragging = false));
      this.input.addEventListener("input", () => {
        const v = fromSlider(this.range, Number(this.input.value));
        this.number.value = fmt(v);
        this.onChange(spec.key, spec.kind === "int" ? Math.round(v) : v, "slider"); // a drag: one edit
      });
      if (this.range.log) {
        // a move ended (a drag let go, a key): the range centred on the new value again
        this.input.addEventListener("change", () => {
          const v = fromSlider(this.range, Number(this.input.value));
          this.range = sliderRange(spec, v);
          this.input.value = toSlider(this.range, v);
        });
        // Home / End would jump a live gain a decade at once (a running pendulum falls): not on these
        if (spec.live !== false) {
          this.input.addEventListener("keydown", (e) => {
            if (e.key === "Home" || e.key === "End") e.preventDefault();
          });
        }
      }
      this.number.addEventListener("input", () => (this.committed = null));
      this.number.addEventListener("change", () => this.commitNumber());
      this.number.addEventListener("keydown", (e) => {
        if (e.key === "Enter") this.commitNumber();
        if (e.key === "Escape") this.show(this.value);
      });
      line.append(this.input, this.number);
    }
    const reset = el("button", { class: "icon", text: "↺", "data-testid": `param-${name}-reset` });
    reset.setAttribute("aria-label", `reset ${label} to the preset's value`);
    reset.addEventListener("mouseenter", () => (reset.title = `reset to the preset's value ${fmt(this.presetValue())}`));
    reset.addEventListener("click", () => {
      const v = this.presetValue();
      this.fail("");
      this.show(v);
      this.onChange(spec.key, v);
    });
    this.resetButton = reset;
    line.append(reset);
    this.root.append(line);
    this.error = el("div", { class: "param-error" });
    this.root.append(this.error);
    this.show(value);
  }

  commitNumber() {
    const text = this.number.value.trim();
    if (text === this.committed) return; // Enter, then the change event of the same edit
    this.committed = text;
    let v;
    if (text === "" || /^(auto|null|none)$/i.test(text)) {
      if (!this.spec.nullable) return this.fail("a value is required");
      v = null;
    } else if (/^[+-]?inf$/i.test(text)) {
      v = text.startsWith("-") ? "-inf" : "inf";
    } else {
      v = Number(text);
      if (!Number.isFinite(v)) return this.fail(`not a number: ${text}`);
      if (finite(this.spec.minimum) && v < this.spec.minimum) return this.fail(`below the minimum ${fmt(this.spec.minimum)}`);
      if (finite(this.spec.maximum) && v > this.spec.maximum) return this.fail(`above the maximum ${fmt(this.spec.maximum)}`);
    }
    this.fail("");
    if (typeof v === "number") {
      this.range = sliderRange(this.spec, v);
      this.input.value = toSlider(this.range, v);
    }
    this.onChange(this.spec.key, v);
  }

  fail(msg) {
    this.error.textContent = msg;
    this.root.classList.toggle("invalid", !!msg);
  }

  /** Display a value the server holds (unless the user is dragging this slider). */
  show(value) {
    this.value = value;
    if (this.spec.kind === "bool") {
      this.input.checked = !!value;
      return;
    }
    if (this.spec.kind === "choice") {
      this.input.value = value;
      return;
    }
    if (this.dragging) return;
    const v = value === "inf" ? Infinity : value === "-inf" ? -Infinity : value;
    if (document.activeElement !== this.number) {
      this.number.value = fmt(v);
      this.committed = null;
    }
    if (v === null || v === undefined) {
      this.input.disabled = true;
      this.input.value = 0;
      return;
    }
    this.input.disabled = !finite(v);
    if (finite(v)) {
      const out = v < this.range.lo || v > this.range.hi;
      if (out) this.range = sliderRange(this.spec, v);
      this.input.value = toSlider(this.range, v);
    }
  }
}

/** A group of parameter rows for a set of specs. */
export class ParamPanel {
  /** `presetValue(spec)`: the value a row's ↺ goes back to (default: the schema's). */
  constructor(container, onChange, presetValue = (spec) => spec.default) {
    this.container = container;
    this.onChange = onChange;
    this.presetValue = presetValue;
    this.rows = new Map();
  }

  /** Rebuild for `specs` with the values of `config`. */
  build(specs, config) {
    this.container.replaceChildren();
    this.rows.clear();
    for (const spec of specs) {
      const row = new ParamRow(spec, config[spec.key], this.onChange, () => this.presetValue(spec));
      this.rows.set(spec.key, row);
      this.container.append(row.root);
    }
  }

  /** Show values from the server (a config or an event's changes). */
  update(values) {
    for (const [key, v] of Object.entries(values)) {
      const row = this.rows.get(key);
      if (row) row.show(v);
    }
  }

  error(key, msg) {
    const row = this.rows.get(key);
    if (row) row.fail(msg);
  }

  clearError(key) {
    const row = this.rows.get(key);
    if (row) row.fail("");
  }
}

// Gains that behave (issue 11 item 3): undo/redo of the user's gain changes, reset-all to
// the preset, and a note saying where the controller's gains come from (the paper's for this
// scenario, this lab's choice, or untuned defaults: `SessionInfo.gains`).
//
// Every edit made in the parameter panels is recorded as one entry {key: [before, after]};
// the moves of one slider drag (same key, less than MERGE_MS apart) are one entry. Undo
// sends the entry's "before" values in one PATCH, redo its "after" values; a new edit clears
// the redo list. A new preset, reading, variant or controller starts a fresh history (the
// old entries belong to another scenario).

import { el, fmt, shortName } from "./params.js";

const MERGE_MS = 1500;
const LIMIT = 200;

function same(a, b) {
  return a === b || (typeof a === "number" && typeof b === "number" && Number.isNaN(a) && Number.isNaN(b));
}

/** The undo/redo lists of gain changes (pure: no DOM, no network). */
export class GainHistory {
  constructor(now = () => performance.now()) {
    this.now = now;
    this.undoList = [];
    this.redoList = [];
  }

  /** Record one edit of `key` from `before` to `after`; `drag`: a slider's move, merged into
   * the entry of the same drag (same key, less than MERGE_MS after the last move). */
  record(key, before, after, drag = false) {
    if (same(before, after)) return;
    const top = this.undoList[this.undoList.length - 1];
    const t = this.now();
    if (drag && top && top.drag && !this.redoList.length && top.single === key && t - top.t < MERGE_MS) {
      top.changes[key][1] = after;
      top.t = t;
      if (same(top.changes[key][0], after)) this.undoList.pop(); // dragged back where it was
      return;
    }
    this.push({ [key]: [before, after] }, key, t, drag);
  }

  /** Record several keys changed at once (reset-all) as one entry. */
  recordMany(changes) {
    const real = Object.fromEntries(Object.entries(changes).filter(([, [a, b]]) => !same(a, b)));
    if (Object.keys(real).length) this.push(real, null, this.now());
  }

  push(changes, single, t, drag = false) {
    this.undoList.push({ changes, single, t, drag });
    if (this.undoList.length > LIMIT) this.undoList.shift();
    this.redoList = [];
  }

  get canUndo() {
    return this.undoList.length > 0;
  }

  get canRedo() {
    return this.redoList.length > 0;
  }

  /** The values that undo the last entry ({key: before}), or null. */
  undo() {
    const e = this.undoList.pop();
    if (!e) return null;
    this.redoList.push(e);
    return Object.fromEntries(Object.entries(e.changes).map(([k, [b]]) => [k, b]));
  }

  /** The values that redo the last undone entry ({key: after}), or null. */
  redo() {
    const e = this.redoList.pop();
    if (!e) return null;
    e.drag = false; // never merged with the next edit
    this.undoList.push(e);
    return Object.fromEntries(Object.entries(e.changes).map(([k, [, a]]) => [k, a]));
  }

  /** A short text of what undo would do. */
  describeUndo() {
    const e = this.undoList[this.undoList.length - 1];
    if (!e) return "nothing to undo";
    return "undo " + Object.entries(e.changes).map(([k, [b, a]]) => `${shortName(k)} ${fmt(a)} → ${fmt(b)}`).join(", ");
  }

  clear() {
    this.undoList = [];
    this.redoList = [];
  }
}

/**
 * The gains toolbar of the page `lab` above `#params`: undo, redo, reset-all-to-preset and
 * the origin note. `apply(changes)` sends a PATCH of several keys (not recorded again);
 * `keys()` lists the keys of the panels shown (the current controller's and the plant's).
 */
export function initGains(lab, { apply, keys }) {
  const history = new GainHistory();
  lab.gainHistory = history;
  const params = document.getElementById("params");
  const undoBtn = el("button", { class: "small", text: "↶ Undo", "data-testid": "gains-undo", type: "button" });
  const redoBtn = el("button", { class: "small", text: "↷ Redo", "data-testid": "gains-redo", type: "button" });
  const resetAll = el("button", { class: "small", text: "↺ All to preset", "data-testid": "gains-reset-all", type: "button" });
  resetAll.title = "every gain and plant value of the panels back to the preset's";
  const note = el("p", { class: "gains-origin small", "data-testid": "gains-origin" });
  const bar = el("div", { class: "gains-toolbar buttons" }, undoBtn, redoBtn, resetAll);
  params.before(bar, note);

  const presetValue = (key) => {
    const pc = lab.info?.preset_config;
    return pc && key in pc ? pc[key] : lab.paramSpecs?.[key]?.default;
  };
  const current = (key) => (lab.info?.pending && key in lab.info.pending ? lab.info.pending[key] : lab.config[key]);

  function refresh() {
    undoBtn.disabled = !history.canUndo;
    redoBtn.disabled = !history.canRedo;
    undoBtn.title = history.describeUndo();
    redoBtn.title = history.canRedo ? "redo the last undone change" : "nothing to redo";
    const g = lab.info?.gains;
    note.textContent = g ? `Gains: ${g.text}.` : "";
    note.dataset.origin = g?.origin || "";
    note.title = g ? Object.entries(g.sources || {}).map(([k, s]) => `${shortName(k)}: ${s}`).join("\n") : "";
  }

  let scenarioKey = null;
  function onInfo(info) {
    const key = [info.preset, info.reading, info.variant, info.config?.["controller.name"]].join("|");
    if (scenarioKey !== null && key !== scenarioKey) history.clear();
    scenarioKey = key;
    refresh();
  }

  const api = {
    history,
    presetValue,
    /** An edit made in a panel: record it (call before it is sent). */
    edited(key, value, drag = false) {
      history.record(key, current(key), value, drag);
      refresh();
    },
    undo() {
      const changes = history.undo();
      if (changes) apply(changes);
      refresh();
      return changes;
    },
    redo() {
      const changes = history.redo();
      if (changes) apply(changes);
      refresh();
      return changes;
    },
    resetAll() {
      const changes = {};
      for (const key of keys()) {
        const v = presetValue(key);
        if (v !== undefined && !same(v, current(key))) changes[key] = [current(key), v];
      }
      history.recordMany(changes);
      const values = Object.fromEntries(Object.entries(changes).map(([k, [, v]]) => [k, v]));
      if (Object.keys(values).length) apply(values);
      refresh();
      return values;
    },
    refresh,
  };
  undoBtn.addEventListener("click", () => api.undo());
  redoBtn.addEventListener("click", () => api.redo());
  resetAll.addEventListener("click", () => api.resetAll());
  document.addEventListener("keydown", (e) => {
    if (!(e.ctrlKey || e.metaKey) || e.altKey) return;
    const t = e.target;
    if (t instanceof HTMLElement && (t.isContentEditable || t.tagName === "TEXTAREA" || (t.tagName === "INPUT" && t.type === "text"))) return;
    const k = e.key.toLowerCase();
    if (k === "z" && !e.shiftKey) {
      e.preventDefault();
      api.undo();
    } else if ((k === "z" && e.shiftKey) || k === "y") {
      e.preventDefault();
      api.redo();
    }
  });
  lab.listeners.add((kind, payload) => {
    if (kind === "info") onInfo(payload);
  });
  if (lab.info) onInfo(lab.info);
  lab.gains = api;
  return api;
}

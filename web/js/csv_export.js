// The CSV export's options (docs/api.md, docs/csv.md): the whole run, the plots' visible window
// or a time range; one row in n (decimation, so a long run fits a spreadsheet); the columns
// ticked. The link's address is built at the click, so "visible window" is the window shown
// then; the server names the file (preset, controller, date).

import { sessionPath } from "./api.js";
import { el } from "./params.js";

const EXCEL_ROWS = 1048576; // a spreadsheet's row limit (Excel)

/** The export.csv address for `opts` {range: "whole"|"window"|"range", t0, t1, every, columns, all}. */
export function csvUrl(session, opts) {
  const q = new URLSearchParams();
  if (opts.range !== "whole") {
    q.set("t0", String(Math.max(0, opts.t0)));
    q.set("t1", String(Math.max(0, opts.t1)));
  }
  if (opts.every > 1) q.set("every", String(opts.every));
  if (opts.columns.length && opts.columns.length !== opts.all.length) q.set("columns", opts.columns.join(","));
  const qs = q.toString();
  return sessionPath(session, "/export.csv") + (qs ? `?${qs}` : "");
}

/** Mount the options under the Export card's buttons; `getWindow()`: the plots' window, s. */
export function initCsvExport(lab, { getWindow }) {
  const card = document.getElementById("export");
  if (!card) return;
  const radio = (value, text, checked = false) =>
    el("label", { class: "small" }, el("input", { type: "radio", name: "csv-range", value, checked, "data-testid": `csv-range-${value}` }), ` ${text}`);
  const t0 = el("input", { type: "number", min: "0", step: "any", value: "0", class: "csv-time", "data-testid": "csv-t0" });
  const t1 = el("input", { type: "number", min: "0", step: "any", value: "10", class: "csv-time", "data-testid": "csv-t1" });
  t0.setAttribute("aria-label", "from t (s)");
  t1.setAttribute("aria-label", "to t (s)");
  const every = el("input", { type: "number", min: "1", step: "1", value: "1", class: "csv-every", "data-testid": "csv-every" });
  every.setAttribute("aria-label", "one row in");
  const columns = el("div", { class: "csv-columns small", "data-testid": "csv-columns" });
  const note = el("p", { class: "small muted", "data-testid": "csv-note" });
  const link = el("a", { class: "button", text: "Download CSV", "data-testid": "csv-download" });
  link.setAttribute("download", ""); // the server's name: iwip-<preset>-<controller>-<date>.csv
  const box = el(
    "details",
    { class: "csv-options", "data-testid": "csv-options" },
    el("summary", { class: "small", text: "CSV options (range, one row in n, columns)" }),
    el("div", { class: "csv-range" }, radio("whole", "whole run", true), radio("window", "the plots' window"), radio("range", "from"), t0, el("span", { class: "small", text: " to " }), t1, el("span", { class: "small", text: " s" })),
    el("label", { class: "small" }, "one row in ", every),
    columns,
    note,
    link,
  );
  card.append(box);

  const all = () => [...columns.querySelectorAll("input")].map((i) => i.value);
  const ticked = () => [...columns.querySelectorAll("input:checked")].map((i) => i.value);
  const options = () => {
    const range = box.querySelector("input[name=csv-range]:checked").value;
    const end = lab.tLatest ?? lab.status?.t ?? 0;
    const [a, b] = range === "window" ? [Math.max(0, end - getWindow()), end] : [Number(t0.value), Number(t1.value)];
    return { range, t0: a, t1: b, every: Math.floor(Number(every.value)), columns: ticked(), all: all() };
  };
  const problem = (o) => {
    if (!(o.every >= 1)) return "one row in n: n is a whole number from 1";
    if (!o.columns.length) return "tick at least one column";
    if (o.range !== "whole" && !(o.t1 >= o.t0 && o.t0 >= 0)) return "the range: 0 <= from <= to (s)";
    return "";
  };
  const update = () => {
    const o = options();
    const why = problem(o);
    const dt = Number(lab.config?.["sim.dt"]) || 0;
    const span = o.range === "whole" ? lab.status?.t ?? 0 : o.t1 - o.t0;
    const rows = dt > 0 ? Math.floor(span / dt / Math.max(1, o.every)) + 1 : 0;
    note.textContent = why || `about ${rows.toLocaleString("en")} rows${rows > EXCEL_ROWS ? ": more than a spreadsheet opens (1,048,576); raise n" : ""}`;
    note.classList.toggle("error", !!why);
    link.setAttribute("aria-disabled", why ? "true" : "false");
    link.href = csvUrl(lab.session, o);
    return why;
  };
  box.addEventListener("input", update);
  box.addEventListener("toggle", update);
  link.addEventListener("click", (ev) => {
    if (update()) ev.preventDefault(); // the address is built now: the visible window as shown
  });
  lab.listeners.add((kind, msg) => {
    if (kind !== "hello" || columns.childElementCount) return;
    columns.replaceChildren(
      ...(msg.all_columns || msg.columns).map((name) =>
        el("label", {}, el("input", { type: "checkbox", value: name, checked: true, "data-testid": `csv-col-${name}` }), ` ${name}`),
      ),
    );
    update();
  });
}

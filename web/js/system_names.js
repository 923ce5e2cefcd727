// The system selector (system.name; GET /api/systems): choosing a system loads its preset (tora:
// tora-rtac, acrobot: acrobot-spong, iwip: the server's default), and the plots name the system's
// coordinates and units (TORA: x [m], theta [rad]; Acrobot: q1, q2 [rad]) instead of θ1, θ2.

import { PLOT_SPECS } from "./plots.js";

/** Unit per second: "m" gives "m/s". */
const rate = (unit) => `${unit}/s`;

/**
 * `spec` (one of plots.js's PLOT_SPECS) with θ1 and θ2 named as `coords` (GET /api/systems'
 * coordinates: [{name, unit}, {name, unit}], q1 then q2): titles, units and legend labels.
 */
export function specForSystem(spec, coords) {
  const [q1, q2] = coords;
  const swap = (text) => text.replaceAll("θ1", q1.name).replaceAll("θ2", q2.name);
  const units = { theta1: q1.unit, "theta1-dot": rate(q1.unit), wheel: rate(q2.unit) };
  const title = spec.id === "wheel" ? `${q2.name} rate` : swap(spec.title);
  return { ...spec, title, unit: units[spec.id] ?? spec.unit, series: spec.series.map((s) => ({ ...s, label: swap(s.label) })) };
}

/**
 * Fill the page's system menu from GET /api/systems and keep it and the plots' names on the
 * session's `system.name`; `call(method, path)` the page's request, `control(action, extra)` its run control.
 */
export async function initSystemSelect(lab, { call, control }) {
  const menu = document.getElementById("system");
  if (!menu) return;
  const systems = await call("GET", "/api/systems");
  lab.systems = systems;
  menu.replaceChildren(...systems.map((s) => new Option(s.name, s.name)));
  menu.addEventListener("change", () => {
    const chosen = systems.find((s) => s.name === menu.value);
    if (chosen) control("reset", { preset: chosen.preset });
  });
  let shown = "iwip"; // the names the plots have (plots.js's own: the IWIP's)
  const apply = (config) => {
    const name = config?.["system.name"] ?? "iwip";
    const system = systems.find((s) => s.name === name);
    menu.value = name;
    document.body.dataset.system = name;
    lab.system = system; // the session's system ({name, coordinates, metric_units}): the panels' names and units
    if (!system || name === shown || !lab.plots) return;
    shown = name;
    for (const plot of lab.plots.list) {
      const base = PLOT_SPECS.find((s) => s.id === plot.spec.id);
      plot.rename(name === "iwip" ? base : specForSystem(base, system.coordinates));
    }
    lab.plots.dirty = true;
  };
  lab.listeners.add((kind, msg) => {
    if (kind === "info" || kind === "reset") apply(msg?.config);
  });
  apply(lab.info?.config);
}

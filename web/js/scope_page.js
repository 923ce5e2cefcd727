// The page's side of the scope tools: event markers from the stream (and, for a page that
// joins a run in progress, from the session's past events: GET .../events; the preset's
// scheduled push; after a fork, none of the discarded future), the "live" button while
// the plots are zoomed, and a one-line help of the mouse gestures.

import { api, sessionPath } from "./api.js";

/** Wire the plots' markers and the plots head's tools to the page `lab` (window.iwipLab). */
export function initScope(lab) {
  const plots = lab.plots;
  let generation = 0;
  async function pastEvents() {
    const gen = ++generation;
    try {
      const events = await api("GET", sessionPath(lab.session, "/events?limit=500"));
      if (gen !== generation || !Array.isArray(events)) return;
      const seen = new Set(plots.markers.map((m) => `${m.kind}@${m.t}`));
      for (const ev of events) if (!seen.has(`${ev.kind}@${Number(ev.t)}`)) plots.addEvent(ev);
      plots.markers.sort((a, b) => a.t - b.t);
    } catch (err) {
      console.warn("could not load the run's past events:", err);
    }
  }
  /** The preset's scheduled push (its push.t, applied without an event), as a marker. */
  function scheduled() {
    const preset = lab.info?.preset_config || {};
    const t = Number(preset["push.t"]);
    if (Number.isFinite(t) && t >= 0) plots.addEvent({ kind: "scheduled", t, changes: { "push.force": Number(preset["push.force"]) } });
  }
  lab.listeners.add((kind, payload) => {
    if (kind === "event") plots.addEvent(payload);
    else if (kind === "reset") {
      generation++;
      plots.setEvents([]);
      scheduled();
    } else if (kind === "hello") {
      plots.setEvents([]);
      scheduled();
      if (payload.first_step > 0) pastEvents();
    } else if (kind === "fork") {
      generation++; // past events being loaded may belong to the discarded future
      plots.forkAt(Number(payload.t));
      scheduled();
    } else if (kind === "info") scheduled(); // a preset switched: its own push
  });

  const head = document.querySelector(".plots-head");
  if (!head) return;
  const live = document.createElement("button");
  live.type = "button";
  live.className = "small scope-live";
  live.textContent = "⟲ live";
  live.title = "the plots are zoomed or panned: back to the live window (double click a plot)";
  live.dataset.testid = "scope-live";
  live.hidden = true;
  live.addEventListener("click", () => plots.autoscale(null));
  const help = document.createElement("span");
  help.className = "muted small scope-help";
  help.textContent = "drag: zoom · Ctrl+wheel: zoom · Shift+drag: pan · double click: autoscale";
  help.title = help.textContent; // the whole text where the head's one line cuts it
  head.insertBefore(help, head.querySelector(".spacer"));
  head.insertBefore(live, head.querySelector(".spacer"));
  plots.hooks.onZoom = (zoom) => {
    live.hidden = !zoom;
  };
}

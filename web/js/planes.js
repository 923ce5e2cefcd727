// The stability panel's planes (web/js/analysis.js, web/js/analysis_systems.js): poles drawn in
// the s-plane (signed-log axes, 1/s, the right half-plane shaded) or the z-plane (the unit
// circle), with labelled ticks on both axes, and complex numbers as text.

import { el, fmt } from "./params.js";

const SIZE = 128; // px, each plane (two side by side in the sidebar)
const TICK_FONT = "10px system-ui, sans-serif";

/** Tick values of a signed-log axis up to `r` (in slog units): ±1, ±10, ±100... */
function logTicks(r) {
  const out = [0];
  for (let v = 1; slog(v) <= r && v <= 1e6; v *= 10) out.push(-v, v);
  return out.sort((x, y) => x - y);
}

/** sign(x) log10(1 + |x|): keeps -100 and -1 apart on one axis. */
function slog(x) {
  return Math.sign(x) * Math.log10(1 + Math.abs(x));
}

/** A complex number `{re, im}` as text. */
export function cfmt(z) {
  if (Math.abs(z.im) < 1e-9 * Math.max(1, Math.abs(z.re))) return fmt(Math.abs(z.re) < 1e-9 ? 0 : z.re);
  return `${fmt(z.re)} ${z.im < 0 ? "−" : "+"} ${fmt(Math.abs(z.im))}j`;
}

/** One plane on a canvas, captioned `title`: `draw(sets, unit)`. */
export class Plane {
  constructor(parent, title, testid) {
    this.canvas = el("canvas", { width: SIZE, height: SIZE, class: "analysis-plane", "data-testid": testid, title });
    parent.append(el("figure", { class: "analysis-figure" }, this.canvas, el("figcaption", { class: "muted small", text: title })));
  }

  /** Ticks on both axes at `ticks` (values), labelled, with `map` and the scales `sx`, `sy`. */
  ticks(ctx, ticks, sx, sy, w, h) {
    ctx.strokeStyle = "#868e96";
    ctx.fillStyle = "#495057";
    ctx.font = TICK_FONT;
    ctx.lineWidth = 1;
    const label = (v) => (Math.abs(v) >= 1000 ? `${v / 1000}k` : String(v));
    ctx.beginPath();
    for (const v of ticks) {
      const x = sx(v);
      const y = sy(v);
      ctx.moveTo(x, h / 2 - 3);
      ctx.lineTo(x, h / 2 + 3);
      ctx.moveTo(w / 2 - 3, y);
      ctx.lineTo(w / 2 + 3, y);
    }
    ctx.stroke();
    ctx.textAlign = "center";
    ctx.textBaseline = "top";
    const room = (v) => Math.abs(sx(v) - w / 2) > 12; // no label crowding the origin
    for (const v of ticks) if (v !== 0 && room(v)) ctx.fillText(label(v), sx(v), h / 2 + 4);
    ctx.textAlign = "left";
    ctx.textBaseline = "middle";
    for (const v of ticks) if (v > 0 && room(v)) ctx.fillText(`${label(v)}j`, w / 2 + 4, sy(v));
    this.canvas.dataset.ticks = ticks.join(",");
  }

  /** Draw `sets` of points ({points, colour, marker}); `unit`: the unit circle, else the jω axis. */
  draw(sets, unit) {
    const ctx = this.canvas.getContext("2d");
    const w = this.canvas.width;
    const h = this.canvas.height;
    ctx.clearRect(0, 0, w, h);
    const map = unit ? (v) => v : slog;
    let r = unit ? 1.2 : 0.5;
    for (const s of sets) for (const z of s.points) r = Math.max(r, 1.1 * Math.abs(map(z.re)), 1.1 * Math.abs(map(z.im)));
    const sx = (x) => w / 2 + (map(x) / r) * (w / 2 - 4);
    const sy = (y) => h / 2 - (map(y) / r) * (h / 2 - 4);
    ctx.strokeStyle = "#ced4da";
    ctx.lineWidth = 1;
    ctx.beginPath();
    ctx.moveTo(0, h / 2);
    ctx.lineTo(w, h / 2);
    ctx.moveTo(w / 2, 0);
    ctx.lineTo(w / 2, h);
    ctx.stroke();
    ctx.strokeStyle = "#868e96";
    ctx.beginPath();
    if (unit) ctx.arc(w / 2, h / 2, (1 / r) * (w / 2 - 4), 0, 2 * Math.PI);
    else {
      ctx.fillStyle = "rgba(201, 42, 42, 0.06)"; // right half-plane: unstable
      ctx.fillRect(w / 2, 0, w / 2, h);
    }
    ctx.stroke();
    this.ticks(ctx, unit ? [-1, 0, 1] : logTicks(r), sx, sy, w, h);
    for (const s of sets) {
      ctx.strokeStyle = s.colour;
      ctx.lineWidth = 2;
      for (const z of s.points) {
        const x = sx(z.re);
        const y = sy(z.im);
        ctx.beginPath();
        if (s.marker === "o") ctx.arc(x, y, 4, 0, 2 * Math.PI);
        else {
          ctx.moveTo(x - 4, y - 4);
          ctx.lineTo(x + 4, y + 4);
          ctx.moveTo(x + 4, y - 4);
          ctx.lineTo(x - 4, y + 4);
        }
        ctx.stroke();
      }
    }
  }
}


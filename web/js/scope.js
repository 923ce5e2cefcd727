// Scope tools for the live plots, as uPlot options and plugins (uPlot's own cursor, cursor
// sync, drag selection and hooks do the work; this module only configures them):
//   - tick labels with as many digits as the tick increment needs (distinct, signed),
//   - axis sizes measured from the rendered labels (nothing clipped),
//   - finite (NaN-safe) extents,
//   - wheel zoom (Ctrl + wheel) and pan (Shift + wheel, Shift + drag) in time,
//   - event markers with their text on hover, two measurement cursors A/B,
//   - a plot as a PNG image.

/** uPlot's cursor sync key shared by every live plot: one pointer time across all plots. */
export const SYNC_KEY = "iwip-live";

/** Decimal exponent of the least significant digit of `step` (0.25 -> -2, 5000 -> 3). */
function lsdExponent(step) {
  const e = Math.floor(Math.log10(step));
  const m = step / 10 ** e; // mantissa in [1, 10)
  for (let d = 0; d <= 12; d++) {
    const s = m * 10 ** d;
    if (Math.abs(s - Math.round(s)) < 1e-6 * s) return e - d;
  }
  return e - 12;
}

/**
 * Labels for tick values `splits` spaced by `incr`: fixed notation between 1e-3 and 1e4,
 * exponential outside, with as many digits as `incr` needs and never two equal labels
 * (so 1.05e+5 and 1.1e+5 stay apart). A value within 1e-6 increments of zero is "0".
 * @param {number[]} splits
 * @param {number} incr
 * @returns {string[]}
 */
export function tickLabels(splits, incr) {
  const fin = splits.filter((v) => v !== null && Number.isFinite(v));
  if (!fin.length) return splits.map(() => "");
  const mag = Math.max(...fin.map((v) => Math.abs(v)));
  let step = Math.abs(incr);
  if (!(step > 0) || !Number.isFinite(step)) {
    const gaps = fin.slice(1).map((v, i) => Math.abs(v - fin[i])).filter((g) => g > 0);
    step = gaps.length ? Math.min(...gaps) : mag || 1;
  }
  const exp = mag >= 1e4 || (mag > 0 && mag < 1e-3);
  const lsd = lsdExponent(step);
  const base = exp ? Math.max(0, Math.floor(Math.log10(mag)) - lsd) : Math.max(0, -lsd);
  const one = (v, d) => {
    if (v === null || !Number.isFinite(v)) return "";
    if (Math.abs(v) < step * 1e-6) return "0";
    return exp ? v.toExponential(d) : v.toFixed(d);
  };
  for (let d = base; d < base + 8; d++) {
    const labels = splits.map((v) => one(v, Math.min(d, 20)));
    if (new Set(labels).size === labels.length) return labels;
  }
  return splits.map((v) => one(v, Math.min(base + 8, 20)));
}

/** uPlot axis `values` using tickLabels. */
export const axisValues = (u, splits, axisIdx, space, incr) => tickLabels(splits, incr);

/**
 * uPlot axis `size` (css px): the widest rendered label plus the tick and the gap, so a
 * sign or a first digit is never clipped (for horizontal axes: the font's height).
 */
export function axisSize(u, values, axisIdx, cycleNum) {
  const axis = u.axes[axisIdx];
  if (cycleNum > 1) return axis._size; // uPlot converges in a few cycles: keep the last size
  const ticks = axis.ticks && axis.ticks.show !== false ? axis.ticks.size || 0 : 0;
  const gap = axis.gap || 0;
  const pxRatio = window.devicePixelRatio || 1;
  const font = Array.isArray(axis.font) ? axis.font[0] : axis.font;
  if (axis.side === 0 || axis.side === 2) {
    const fontPx = Array.isArray(axis.font) ? axis.font[2] : 12;
    return Math.ceil(ticks + gap + fontPx * 1.6);
  }
  let widest = 0;
  if (values && values.length) {
    u.ctx.save();
    u.ctx.font = font;
    for (const v of values) if (v) widest = Math.max(widest, u.ctx.measureText(String(v)).width / pxRatio);
    u.ctx.restore();
  }
  return Math.ceil(ticks + gap + widest + 4);
}

/**
 * Extent [lo, hi] of the finite values of `arrays` (NaN, infinities and null ignored), or
 * null when there is none.
 */
export function finiteExtent(arrays) {
  let lo = Infinity;
  let hi = -Infinity;
  for (const a of arrays) {
    if (!a) continue;
    for (let i = 0; i < a.length; i++) {
      const v = a[i];
      if (v !== null && v > -Infinity && v < Infinity) {
        if (v < lo) lo = v;
        if (v > hi) hi = v;
      }
    }
  }
  return lo <= hi ? [lo, hi] : null;
}

/** A padded range around a finite extent (null: [-1, 1]); a flat extent gets +-10 %. */
export function paddedRange(ext) {
  if (!ext) return [-1, 1];
  const [lo, hi] = ext;
  if (hi - lo < 1e-12 * Math.max(1, Math.abs(hi))) {
    const pad = Math.max(Math.abs(hi) * 0.1, 1e-6);
    return [lo - pad, hi + pad];
  }
  const pad = (hi - lo) * 0.08;
  return [lo - pad, hi + pad];
}

/** A unit as the page writes it: "rad^2 s" (as the API gives it) as "rad² s"; "" when missing. */
export const shownUnit = (unit) => (unit ?? "").replaceAll("^2", "²");

/** A number for readouts: 4 significant digits, "–" when missing. */
export function fmtValue(v) {
  if (v === null || v === undefined || !Number.isFinite(v)) return "–";
  if (v === 0) return "0";
  const a = Math.abs(v);
  if (a >= 1e5 || a < 1e-3) return v.toExponential(3);
  return String(+v.toPrecision(4));
}

/**
 * A uPlot plugin: Ctrl + wheel zooms time about the pointer, Shift + wheel and Shift + drag
 * pan time. `onX([t0, t1])` receives the new time range (s).
 */
export function wheelPanPlugin(onX) {
  return {
    hooks: {
      ready: (u) => {
        const over = u.over;
        const range = () => [u.scales.x.min, u.scales.x.max];
        over.addEventListener(
          "wheel",
          (e) => {
            if (!e.ctrlKey && !e.shiftKey && !e.metaKey) return; // a plain wheel scrolls the page
            e.preventDefault();
            const [x0, x1] = range();
            const w = x1 - x0;
            if (e.shiftKey) {
              const d = (e.deltaY || e.deltaX) > 0 ? 0.1 * w : -0.1 * w;
              onX([x0 + d, x1 + d]);
              return;
            }
            const tc = u.posToVal(e.clientX - over.getBoundingClientRect().left, "x");
            const f = e.deltaY < 0 ? 0.8 : 1.25;
            onX([tc - (tc - x0) * f, tc + (x1 - tc) * f]);
          },
          { passive: false },
        );
        // Shift + drag pans: captured on the root so that uPlot's selection does not start
        u.root.addEventListener(
          "mousedown",
          (e) => {
            if (!e.shiftKey || e.button !== 0 || !over.contains(e.target)) return;
            e.stopPropagation();
            e.preventDefault();
            const [x0, x1] = range();
            const perPx = (x1 - x0) / (u.bbox.width / (window.devicePixelRatio || 1));
            const startX = e.clientX;
            const move = (m) => {
              const d = (startX - m.clientX) * perPx;
              onX([x0 + d, x1 + d]);
            };
            const up = () => {
              window.removeEventListener("mousemove", move);
              window.removeEventListener("mouseup", up);
            };
            window.addEventListener("mousemove", move);
            window.addEventListener("mouseup", up);
          },
          true,
        );
      },
    },
  };
}

/** Colour and text of a stream event for a marker, or null when it gets none. */
export function markerOf(ev) {
  const ch = ev.changes || {};
  const kv = (o) =>
    Object.entries(o)
      .map(([k, v]) => `${k.split(".").slice(-1)[0]} = ${typeof v === "number" ? fmtValue(v) : v}`)
      .join(", ");
  const at = `t = ${Number(ev.t).toFixed(3)} s`;
  if (ev.kind === "push") {
    const f = ch["push.force"];
    return { color: "#e8590c", text: `push ${Number.isFinite(f) ? fmtValue(f) + " N" : ""} at ${at}`.replace("  ", " ") };
  }
  if (ev.kind === "gap") return { color: "#868e96", text: ev.text }; // rows skipped by the page (behind.js)
  if (ev.kind === "scheduled") {
    // the preset's own push (push.t), applied by the kernel without an event (scope_page.js)
    const f = ch["push.force"];
    return { color: "#e8590c", text: `scheduled push${Number.isFinite(f) ? ` ${fmtValue(f)} N` : ""} at ${at} (the preset's)` };
  }
  if (ev.kind === "set") return { color: "#7048e8", text: `set ${kv(ch)} at ${at}` };
  if (ev.kind === "control") {
    if (ch.controller || ch.preset || ch.reading) {
      const what = [ch.preset && `preset ${ch.preset}`, ch.controller && `controller ${ch.controller}`, ch.reading && `reading ${ch.reading}`];
      return { color: "#0c8599", text: `switch to ${what.filter(Boolean).join(", ")} at ${at}` };
    }
    if (ch.action === "reset") return { color: "#495057", text: `reset at ${at}` };
    if (ch.state === "diverged") return { color: "#c92a2a", text: `diverged at ${at}: ${ch.reason || ""}` };
  }
  return null;
}

/**
 * A PNG of plot `u` (its canvas: series, axes, markers) with `title` above and a legend of
 * the shown series below, on white. Resolves to a Blob.
 */
export function plotPng(u, title) {
  const src = u.ctx.canvas;
  const pr = window.devicePixelRatio || 1;
  const shown = u.series.slice(1).filter((s) => s.show);
  const titleH = Math.round(22 * pr);
  const legendH = Math.round(20 * pr);
  const c = document.createElement("canvas");
  c.width = src.width;
  c.height = src.height + titleH + legendH;
  const ctx = c.getContext("2d");
  ctx.fillStyle = "#ffffff";
  ctx.fillRect(0, 0, c.width, c.height);
  ctx.fillStyle = "#212529";
  ctx.font = `600 ${Math.round(13 * pr)}px sans-serif`;
  ctx.textBaseline = "middle";
  ctx.fillText(title, 8 * pr, titleH / 2);
  ctx.drawImage(src, 0, titleH);
  ctx.font = `${Math.round(12 * pr)}px sans-serif`;
  let x = 8 * pr;
  const y = titleH + src.height + legendH / 2;
  for (const s of shown) {
    const stroke = typeof s.stroke === "function" ? s.stroke(u, u.series.indexOf(s)) : s.stroke;
    ctx.fillStyle = stroke || "#000";
    ctx.fillRect(x, y - 2 * pr, 14 * pr, 4 * pr);
    x += 18 * pr;
    ctx.fillStyle = "#212529";
    const label = String(s.label ?? "");
    ctx.fillText(label, x, y);
    x += ctx.measureText(label).width + 14 * pr;
  }
  return new Promise((resolve, reject) => c.toBlob((b) => (b ? resolve(b) : reject(new Error("no PNG"))), "image/png"));
}

/** Save `blob` as a download named `name`. */
export function download(blob, name) {
  const a = document.createElement("a");
  a.href = URL.createObjectURL(blob);
  a.download = name;
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(a.href), 10_000);
}

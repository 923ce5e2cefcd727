// Runs inside the 3D view's frame (viser's client page, served by the lab at /viser/<id>/),
// before viser's own bundle: the lab inlines it with its settings in window.IWIP_VIEW3D
// (server/viser_page.py). Not an ES module: it must run first and synchronously.
//
// - Device pixel ratio: viser reads ?fixedDpr= once at start; without it the lab sets
//   min(devicePixelRatio, maxDpr) * scale, so a 2x screen or software WebGL does not pay
//   for pixels nobody sees (viser's adaptive ratio is then off).
// - Frame rate: the frame's requestAnimationFrame is capped at `fps` (the stream's rate):
//   viser renders on demand, but each scene update keeps it drawing for 250 ms, and every
//   frame it draws is taken from the page's main thread (same origin: same renderer).
// - Keys: a key pressed while the 3D view has the focus is handed to the page first (a copy
//   dispatched on the parent document, where the lab's shortcuts listen); if the page
//   handles it (preventDefault), viser does not also see it (its WASD camera keys).
(function () {
  "use strict";
  const cfg = Object.assign({ fps: 30, maxDpr: 1, scale: 1 }, window.IWIP_VIEW3D || {});

  // ---------------------------------------------------------------- device pixel ratio
  const url = new URL(window.location.href);
  if (!url.searchParams.has("fixedDpr")) {
    const dpr = Math.min(window.devicePixelRatio || 1, cfg.maxDpr) * cfg.scale;
    url.searchParams.set("fixedDpr", String(Math.round(dpr * 1000) / 1000));
    window.history.replaceState(window.history.state, "", url.toString());
  }

  // ---------------------------------------------------------------- frame rate
  const period = 1000 / cfg.fps;
  const nativeRaf = window.requestAnimationFrame.bind(window);
  let queue = new Map();
  let nextId = 1;
  let scheduled = false;
  let last = -Infinity;
  const stats = { frames: 0, skipped: 0 };
  window.iwipView3d = { config: cfg, stats };
  function flush(now) {
    // 1 ms of slack: a 60 Hz display's frames are 16.7 ms apart, so 30 fps takes every other
    if (now - last < period - 1) {
      stats.skipped++;
      nativeRaf(flush);
      return;
    }
    scheduled = false;
    last = now;
    stats.frames++;
    const due = queue;
    queue = new Map();
    for (const cb of due.values()) {
      try {
        cb(now);
      } catch (err) {
        window.reportError(err); // as an uncaught error in a frame callback would be
      }
    }
  }
  window.requestAnimationFrame = function (cb) {
    const id = nextId++;
    queue.set(id, cb);
    if (!scheduled) {
      scheduled = true;
      nativeRaf(flush);
    }
    return id;
  };
  window.cancelAnimationFrame = function (id) {
    queue.delete(id);
  };

  // ---------------------------------------------------------------- keys to the page
  function parentDocument() {
    if (window.parent === window) return null;
    try {
      return window.parent.document; // same origin when framed by the lab's page
    } catch (err) {
      if (err && err.name === "SecurityError") return null; // framed by another origin: keep the keys
      throw err;
    }
  }
  function typing(t) {
    return t instanceof HTMLElement && (t.isContentEditable || ["INPUT", "TEXTAREA", "SELECT"].includes(t.tagName));
  }
  function forward(e) {
    if (e.ctrlKey || e.metaKey || e.altKey || typing(e.target)) return;
    const doc = parentDocument();
    if (!doc) return;
    const copy = new doc.defaultView.KeyboardEvent(e.type, {
      key: e.key,
      code: e.code,
      shiftKey: e.shiftKey,
      repeat: e.repeat,
      bubbles: true,
      cancelable: true,
    });
    if (!doc.dispatchEvent(copy)) {
      e.preventDefault();
      e.stopImmediatePropagation();
    }
  }
  window.addEventListener("keydown", forward, true);
  window.addEventListener("keyup", forward, true);
})();

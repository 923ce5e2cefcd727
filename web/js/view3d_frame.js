// Runs inside the 3D view's frame (viser's client page, served by the lab at /viser/<id>/),
// before viser's own bundle: the lab inlines it with its settings in window.IWIP_VIEW3D
// (server/view3d/viser_page.py). Not an ES module: it must run first and synchronously.
//
// - Device pixel ratio: viser reads ?fixedDpr= once at start; without it the lab sets
//   min(devicePixelRatio, maxDpr) * scale, so a 2x screen or software WebGL does not pay
//   for pixels nobody sees (viser's adaptive ratio is then off).
// - Frame rate: viser renders on demand, but each scene update keeps it drawing for 250 ms,
//   and every frame it draws costs the page's main thread (same origin: same renderer; with
//   software WebGL the compositor also reads each frame back, a stall of tens of ms). The
//   frame's requestAnimationFrame runs at most at `fps` (the stream's rate) for `activeMs`
//   (one frame slot: one frame per scene message) after something happened (a message from the server, reaching viser through its
//   socket worker, or the user's pointer, wheel or keys in the frame), and at `idleFps`
//   otherwise: what viser draws after an update comes at once, its idle tail costs little.
// - Keys: a key pressed while the 3D view has the focus is handed to the page first (a copy
//   dispatched on the parent document, where the lab's shortcuts listen); if the page
//   handles it (preventDefault), viser does not also see it (its WASD camera keys).
(function () {
  "use strict";
  const cfg = Object.assign({ fps: 30, idleFps: 2, activeMs: 41, inputMs: 600, maxDpr: 1, scale: 1 }, window.IWIP_VIEW3D || {});
  // ---------------------------------------------------------------- device pixel ratio
  const url = new URL(window.location.href);
  if (!url.searchParams.has("fixedDpr")) {
    const dpr = Math.min(window.devicePixelRatio || 1, cfg.maxDpr) * cfg.scale;
    url.searchParams.set("fixedDpr", String(Math.round(dpr * 1000) / 1000));
    window.history.replaceState(window.history.state, "", url.toString());
  }

  // ---------------------------------------------------------------- frame rate
  const nativeRaf = window.requestAnimationFrame.bind(window);
  let queue = new Map();
  let nextId = 1;
  let scheduled = false;
  let last = -Infinity;
  let activeUntil = 0; // performance.now() until which frames may come at `fps`
  const stats = { frames: 0, idleFrames: 0, messages: 0, renderMs: 0 }; // renderMs: viser's frame callbacks, total
  window.iwipView3d = { config: cfg, stats };
  let timer = 0; // a wait for the next idle frame's slot
  let rafPending = false;
  function kick() {
    // the queued callbacks run at the next animation frame (if their slot has come)
    if (timer) {
      clearTimeout(timer);
      timer = 0;
    }
    if (!rafPending) {
      rafPending = true;
      nativeRaf(flush);
    }
  }
  function wake(ms) {
    activeUntil = Math.max(activeUntil, performance.now() + ms);
    if (scheduled) kick(); // a frame waiting for its idle slot may come now
  }
  // the server's scene updates reach viser through a Worker (its WebSocket client)
  const NativeWorker = window.Worker;
  if (NativeWorker) {
    window.Worker = class extends NativeWorker {
      constructor(...args) {
        super(...args);
        this.addEventListener("message", () => {
          stats.messages++;
          wake(cfg.activeMs);
        });
      }
    };
  }
  for (const type of ["pointerdown", "pointermove", "pointerup", "wheel", "keydown", "keyup", "resize"]) {
    window.addEventListener(type, () => wake(cfg.inputMs), { capture: true, passive: true });
  }
  function schedule() {
    const now = performance.now();
    const gap = (now < activeUntil ? 1000 / cfg.fps : 1000 / cfg.idleFps) - (now - last);
    if (gap <= 20) kick();
    else if (!timer && !rafPending) {
      timer = setTimeout(() => {
        timer = 0;
        kick();
      }, gap - 10);
    }
  }
  function flush(now) {
    rafPending = false;
    const gap = now < activeUntil ? 1000 / cfg.fps : 1000 / cfg.idleFps;
    // 1 ms of slack: at 30 fps a 60 Hz display gives every other frame
    if (now - last < gap - 1) {
      schedule();
      return;
    }
    scheduled = false;
    if (now >= activeUntil) stats.idleFrames++;
    last = now;
    stats.frames++;
    const due = queue;
    queue = new Map();
    const t0 = performance.now();
    for (const cb of due.values()) {
      try {
        cb(now);
      } catch (err) {
        window.reportError(err); // as an uncaught error in a frame callback would be
      }
    }
    stats.renderMs += performance.now() - t0;
  }
  window.requestAnimationFrame = function (cb) {
    const id = nextId++;
    queue.set(id, cb);
    if (!scheduled) {
      scheduled = true;
      schedule();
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

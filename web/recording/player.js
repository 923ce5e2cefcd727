// The standalone recording's player (server/view3d/recording.py inlines it with uPlot and the data).
//
// One time for everything: the slider, play/pause and the speed move a sample index; the 3D
// view (the testbed drawn in perspective on a canvas, drag to orbit, wheel to zoom) and the
// plots' time line follow it. No network: everything is in window.IWIP_RECORDING.
// Coordinates as the lab's 3D view: metres, z up, the pendulum swings in the x-z plane
// about y, theta1 = 0 upright and positive towards +x; theta2 is the wheel's angle.
(function () {
  "use strict";
  const REC = window.IWIP_RECORDING;
  const $ = (id) => document.getElementById(id);

  function decode(b64) {
    const bin = atob(b64);
    const bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    return new Float64Array(bytes.buffer);
  }
  const col = {};
  for (const name of REC.columns) col[name] = decode(REC.data[name]);
  const T = col.t;
  const N = REC.n;
  const G = REC.geometry;

  // ------------------------------------------------------------------ time
  let index = 0;
  let playing = false;
  let tPlay = 0;
  let wallPrev = 0;
  let frames = 0;

  function indexAt(t) {
    let lo = 0;
    let hi = N - 1;
    if (N === 0 || t <= T[0]) return 0;
    if (t >= T[hi]) return hi;
    while (hi - lo > 1) {
      const mid = (lo + hi) >> 1;
      if (T[mid] <= t) lo = mid;
      else hi = mid;
    }
    return lo;
  }

  // ------------------------------------------------------------------ 3D drawing
  const canvas = $("rec-view");
  const ctx = canvas.getContext("2d");
  // the live 3D's camera (server/view3d/geometry.py's Geometry.camera): the whole testbed, the
  // swinging mass's gantry included, from the front and the side the mass comes from
  const cam = { az: Math.atan2(-0.8, -0.6), el: Math.asin(0.2 / Math.hypot(0.6, 0.8, 0.2)), dist: 1.8 * G.hammer_z };
  const LOOK = [0, 0, 0.5 * G.hammer_z];
  const STEEL = [173, 181, 189]; // server/view3d/client.py's colours
  const BOB = [201, 42, 42];
  const TORQUE = [47, 158, 68];
  const parts = { mass: null, phi: 0, arc: 0 }; // what the last frame drew: the mass's centre (px), the rod's angle and the torque arc's extent (rad)
  const LIGHT = norm([-1, -2, 3]);

  function norm(v) {
    const n = Math.hypot(v[0], v[1], v[2]) || 1;
    return [v[0] / n, v[1] / n, v[2] / n];
  }
  const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
  const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];

  /** A frame rotated by `theta` about +y, at `pos` in its parent (null: the world). */
  function frame(theta, pos, parent) {
    const c = Math.cos(theta);
    const s = Math.sin(theta);
    const rot = (v) => [c * v[0] + s * v[2], v[1], -s * v[0] + c * v[2]];
    return {
      dir: (v) => (parent ? parent.dir(rot(v)) : rot(v)),
      pt: (p) => {
        const r = rot(p);
        const q = [r[0] + pos[0], r[1] + pos[1], r[2] + pos[2]];
        return parent ? parent.pt(q) : q;
      },
    };
  }
  const WORLD = frame(0, [0, 0, 0], null);

  function camera() {
    const ce = Math.cos(cam.el);
    const eye = [LOOK[0] + cam.dist * ce * Math.cos(cam.az), LOOK[1] + cam.dist * ce * Math.sin(cam.az), LOOK[2] + cam.dist * Math.sin(cam.el)];
    const f = norm(sub(LOOK, eye));
    const r = norm(cross(f, [0, 0, 1]));
    const u = cross(r, f);
    const focal = canvas.height / (2 * Math.tan((40 * Math.PI) / 360));
    return { eye, f, r, u, focal };
  }

  function project(c, p) {
    const d = sub(p, c.eye);
    const z = dot(d, c.f);
    return [canvas.width / 2 + (c.focal * dot(d, c.r)) / z, canvas.height / 2 - (c.focal * dot(d, c.u)) / z, z];
  }

  function shade(rgb, n) {
    const k = 0.5 + 0.5 * Math.max(0, dot(n, LIGHT));
    return `rgb(${Math.round(rgb[0] * k)},${Math.round(rgb[1] * k)},${Math.round(rgb[2] * k)})`;
  }

  /** The six faces of a box (centre `c`, sizes `d`, in frame `fr`). */
  function box(faces, fr, c, d, rgb, bias = 0) {
    const h = [d[0] / 2, d[1] / 2, d[2] / 2];
    const corner = (sx, sy, sz) => fr.pt([c[0] + sx * h[0], c[1] + sy * h[1], c[2] + sz * h[2]]);
    const quads = [
      [[1, 0, 0], [corner(1, -1, -1), corner(1, 1, -1), corner(1, 1, 1), corner(1, -1, 1)]],
      [[-1, 0, 0], [corner(-1, -1, -1), corner(-1, -1, 1), corner(-1, 1, 1), corner(-1, 1, -1)]],
      [[0, 1, 0], [corner(-1, 1, -1), corner(-1, 1, 1), corner(1, 1, 1), corner(1, 1, -1)]],
      [[0, -1, 0], [corner(-1, -1, -1), corner(1, -1, -1), corner(1, -1, 1), corner(-1, -1, 1)]],
      [[0, 0, 1], [corner(-1, -1, 1), corner(1, -1, 1), corner(1, 1, 1), corner(-1, 1, 1)]],
      [[0, 0, -1], [corner(-1, -1, -1), corner(-1, 1, -1), corner(1, 1, -1), corner(1, -1, -1)]],
    ];
    for (const [n, pts] of quads) faces.push({ pts, n: fr.dir(n), rgb, bias });
  }

  /** A disc of radius `r` in the x-z plane of frame `fr` at y = `y`, facing `side` (-1: -y). */
  function disc(faces, fr, y, r, rgb, side, bias = 0, seg = 32) {
    const pts = [];
    for (let k = 0; k < seg; k++) {
      const a = (2 * Math.PI * k) / seg;
      pts.push(fr.pt([r * Math.sin(a), y, r * Math.cos(a)]));
    }
    faces.push({ pts, n: fr.dir([0, side, 0]), rgb, bias });
  }

  /** A ball of radius `r` at `c` in frame `fr`, as latitude-longitude quads. */
  function ball(faces, fr, c, r, rgb, seg = 10) {
    const at = (u, v) => [c[0] + r * Math.sin(u) * Math.cos(v), c[1] + r * Math.sin(u) * Math.sin(v), c[2] + r * Math.cos(u)];
    for (let a = 0; a < seg / 2; a++) {
      for (let b = 0; b < seg; b++) {
        const [u0, u1, v0, v1] = [(2 * Math.PI * a) / seg, (2 * Math.PI * (a + 1)) / seg, (2 * Math.PI * b) / seg, (2 * Math.PI * (b + 1)) / seg];
        const n = norm(sub(at((u0 + u1) / 2, (v0 + v1) / 2), c));
        faces.push({ pts: [at(u0, v0), at(u1, v0), at(u1, v1), at(u0, v1)].map((p) => fr.pt(p)), n: fr.dir(n), rgb, bias: 0 });
      }
    }
  }

  /** The rod angle (rad from hanging straight) at which the mass touches the body at the push
   * height, the mass coming from `side` (-1: -x): server/view3d/motion.py's Track.contact_angle. */
  function contactAngle(th1, side) {
    const h = G.push_height;
    const cx = h * Math.sin(th1) + side * (G.body_w / 2 + G.bob_r) * Math.cos(th1);
    const cz = h * Math.cos(th1) - side * (G.body_w / 2 + G.bob_r) * Math.sin(th1);
    return Math.atan2(cx - side * G.hammer_x, h + G.hammer_len - cz);
  }

  /** The swinging mass on its gantry (server/view3d/client.py's _add_hammer), posed as
   * motion.py's still_pose: against the body while the logged push force is not zero, else
   * raised and held on the side a positive push comes from. Returns the rod's angle (rad). */
  function hammer(faces, th1, force) {
    const side = force >= 0 ? -1 : 1;
    const phi = force ? contactAngle(th1, side) : side * G.hammer_raised;
    const root = frame(0, [side * G.hammer_x, G.hammer_y, G.hammer_z], null);
    const gy = G.post_y + 0.1 - G.hammer_y; // the gantry's post behind the mass's plane
    box(faces, root, [0, gy, -G.hammer_z / 2], [0.025, 0.025, G.hammer_z], STEEL);
    box(faces, root, [0, gy / 2, 0], [0.02, gy + 0.01, 0.02], STEEL);
    const swing = frame(-phi, [0, 0, 0], root);
    box(faces, swing, [0, 0, -G.hammer_len / 2], [0.008, 0.008, G.hammer_len], STEEL);
    ball(faces, swing, [0, 0, -G.hammer_len], G.bob_r, BOB);
    parts.mass = project(camera(), swing.pt([0, 0, -G.hammer_len])).slice(0, 2);
    return phi;
  }

  /** The torque arc around the wheel (server/view3d/geometry.py's torque_arc): it turns the way
   * the torque turns the wheel, its extent 0.85 turn x tanh(|tau| / (2 torque_scale)). */
  function torqueArc(c, pend, tau) {
    const extent = 0.85 * 2 * Math.PI * Math.tanh(Math.abs(tau) / (2 * G.torque_scale));
    parts.arc = Number.isFinite(extent) && extent >= 1e-3 ? Math.sign(tau) * extent : 0;
    if (!parts.arc) return;
    const r = 1.15 * G.r_outer;
    const centre = [0, G.wheel_y - G.wheel_width / 2 - 0.01, G.L1];
    const at = (a) => project(c, pend.pt([centre[0] + r * Math.sin(a), centre[1], centre[2] + r * Math.cos(a)]));
    ctx.strokeStyle = `rgb(${TORQUE.join(",")})`;
    ctx.lineWidth = 3;
    ctx.beginPath();
    for (let k = 0; k <= 24; k++) {
      const p = at((parts.arc * k) / 24);
      if (k === 0) ctx.moveTo(p[0], p[1]);
      else ctx.lineTo(p[0], p[1]);
    }
    const tip = at(parts.arc);
    const back = at(parts.arc - Math.sign(tau) * 0.25);
    const ang = Math.atan2(tip[1] - back[1], tip[0] - back[0]);
    ctx.moveTo(tip[0] - 10 * Math.cos(ang - 0.5), tip[1] - 10 * Math.sin(ang - 0.5));
    ctx.lineTo(tip[0], tip[1]);
    ctx.lineTo(tip[0] - 10 * Math.cos(ang + 0.5), tip[1] - 10 * Math.sin(ang + 0.5));
    ctx.stroke();
    ctx.lineWidth = 1;
  }

  function drawScene(i) {
    const c = camera();
    const W = canvas.width;
    const H = canvas.height;
    ctx.fillStyle = "#ffffff";
    ctx.fillRect(0, 0, W, H);
    // floor grid
    ctx.strokeStyle = "#d8dde3";
    ctx.lineWidth = 1;
    const span = Math.max(1.0, 1.5 * G.reach + 0.5);
    for (let v = -span; v <= span + 1e-9; v += 0.1) {
      for (const [a, b] of [[[v, -span, 0], [v, span, 0]], [[-span, v, 0], [span, v, 0]]]) {
        const pa = project(c, a);
        const pb = project(c, b);
        if (pa[2] <= 0.01 || pb[2] <= 0.01) continue;
        ctx.beginPath();
        ctx.moveTo(pa[0], pa[1]);
        ctx.lineTo(pb[0], pb[1]);
        ctx.stroke();
      }
    }
    const th1 = N ? col.theta1[i] : 0;
    const th2 = N ? col.theta2[i] : 0;
    const faces = [];
    const Hp = G.pivot_height;
    box(faces, WORLD, [0, G.post_y + 0.04, 0.01], [Math.max(0.4, 1.4 * G.reach), 0.3, 0.02], [73, 80, 87]);
    box(faces, WORLD, [0, G.post_y, (Hp + 0.02) / 2], [0.03, 0.03, Hp + 0.02], [173, 181, 189]);
    const pend = frame(Number.isFinite(th1) ? th1 : 0, [0, 0, Hp], null);
    box(faces, pend, [0, 0, (G.body_top + G.body_bottom) / 2], [G.body_w, G.body_d, G.body_top - G.body_bottom], [31, 111, 235]);
    if (G.l < 0) box(faces, pend, [0, 0, G.l], [G.cw_size, G.cw_size, G.cw_size], [52, 58, 64]);
    const wheel = frame(Number.isFinite(th2) ? th2 : 0, [0, G.wheel_y, G.L1], pend);
    const ww = G.wheel_width;
    disc(faces, wheel, -ww / 2, G.r_outer, [52, 58, 64], -1);
    disc(faces, wheel, ww / 2, G.r_outer, [52, 58, 64], 1);
    const hub = G.r_inner > 0 ? G.r_inner : 0.82 * G.r_outer;
    disc(faces, wheel, -ww / 2 - 0.001, hub, [206, 212, 218], -1, 0.002);
    const seg = 32;
    for (let k = 0; k < seg; k++) {
      const a0 = (2 * Math.PI * k) / seg;
      const a1 = (2 * Math.PI * (k + 1)) / seg;
      const p = (a, y) => wheel.pt([G.r_outer * Math.sin(a), y, G.r_outer * Math.cos(a)]);
      const am = (a0 + a1) / 2;
      faces.push({ pts: [p(a0, -ww / 2), p(a1, -ww / 2), p(a1, ww / 2), p(a0, ww / 2)], n: wheel.dir([Math.sin(am), 0, Math.cos(am)]), rgb: [52, 58, 64], bias: 0 });
    }
    for (let m = 0; m < 3; m++) {
      const a = (2 * Math.PI * m) / 3;
      const mark = frame(a, [0.55 * G.r_outer * Math.sin(a), -ww / 2 - 0.003, 0.55 * G.r_outer * Math.cos(a)], wheel);
      box(faces, mark, [0, 0, 0], [0.16 * G.r_outer, 0.002, 0.8 * G.r_outer], m === 0 ? [232, 89, 12] : [248, 249, 250], 0.004);
    }
    const force = N ? col.push_force[i] : 0;
    parts.phi = hammer(faces, Number.isFinite(th1) ? th1 : 0, Number.isFinite(force) ? force : 0);
    // painter's algorithm over the faces turned towards the camera
    const drawn = [];
    for (const f of faces) {
      const centre = f.pts.reduce((s, p) => [s[0] + p[0] / f.pts.length, s[1] + p[1] / f.pts.length, s[2] + p[2] / f.pts.length], [0, 0, 0]);
      if (dot(f.n, sub(c.eye, centre)) <= 0) continue;
      const pr = f.pts.map((p) => project(c, p));
      if (pr.some((p) => p[2] <= 0.01)) continue;
      drawn.push({ pr, depth: dot(sub(centre, c.eye), c.f) - f.bias, fill: shade(f.rgb, f.n) });
    }
    drawn.sort((a, b) => b.depth - a.depth);
    for (const d of drawn) {
      ctx.beginPath();
      ctx.moveTo(d.pr[0][0], d.pr[0][1]);
      for (let k = 1; k < d.pr.length; k++) ctx.lineTo(d.pr[k][0], d.pr[k][1]);
      ctx.closePath();
      ctx.fillStyle = d.fill;
      ctx.fill();
      ctx.strokeStyle = d.fill;
      ctx.stroke();
    }
    torqueArc(c, pend, N ? col.tau[i] : 0);
    // the push (the swinging mass's or a push by mouse): an arrow at its height, with its value
    if (Number.isFinite(force) && force !== 0) {
      const h = pushHeight(T[i]);
      const y = G.wheel_y - ww / 2 - 0.03;
      const at = pend.pt([0, y, h]);
      const len = Math.min(0.35, 0.02 * Math.abs(force) + 0.06) * Math.sign(force);
      const from = [at[0] - len, at[1], at[2]];
      const a = project(c, from);
      const b = project(c, at);
      ctx.strokeStyle = "#d6336c";
      ctx.fillStyle = "#d6336c";
      ctx.lineWidth = 3;
      ctx.beginPath();
      ctx.moveTo(a[0], a[1]);
      ctx.lineTo(b[0], b[1]);
      ctx.stroke();
      const ang = Math.atan2(b[1] - a[1], b[0] - a[0]);
      ctx.beginPath();
      ctx.moveTo(b[0], b[1]);
      ctx.lineTo(b[0] - 10 * Math.cos(ang - 0.4), b[1] - 10 * Math.sin(ang - 0.4));
      ctx.lineTo(b[0] - 10 * Math.cos(ang + 0.4), b[1] - 10 * Math.sin(ang + 0.4));
      ctx.fill();
      ctx.lineWidth = 1;
      ctx.font = "12px system-ui, sans-serif";
      ctx.fillText(`${force >= 0 ? "+" : ""}${force.toFixed(1)} N`, a[0] - 20, a[1] - 8);
    }
    ctx.fillStyle = "#1f2328";
    ctx.font = "13px system-ui, sans-serif";
    const t = N ? T[i] : 0;
    ctx.fillText(`t = ${t.toFixed(3)} s   θ1 = ${((th1 * 180) / Math.PI).toFixed(1)}°`, 10, 20);
    frames += 1;
  }

  // where the push acts at time t: a push by mouse at its grab height, else the configured height (m)
  const mouseEvents = REC.events.filter((e) => e.changes && "perturb.force" in e.changes);
  function pushHeight(t) {
    let held = 0;
    let h = G.push_height;
    for (const e of mouseEvents) {
      if (e.t > t) break;
      held = e.changes["perturb.force"];
      if ("perturb.height" in e.changes) h = e.changes["perturb.height"];
    }
    return held !== 0 ? h : G.push_height;
  }

  // ------------------------------------------------------------------ plots
  const plots = [];
  const timeLine = {
    hooks: {
      draw: [
        (u) => {
          if (!N) return;
          const x = u.valToPos(T[index], "x", true);
          const c2 = u.ctx;
          c2.save();
          c2.strokeStyle = "#e8590c";
          c2.lineWidth = 2 * devicePixelRatio;
          c2.beginPath();
          c2.moveTo(x, u.bbox.top);
          c2.lineTo(x, u.bbox.top + u.bbox.height);
          c2.stroke();
          c2.restore();
        },
      ],
    },
  };
  function addPlot(title, series, unit) {
    const box2 = document.createElement("div");
    const h = document.createElement("h2");
    h.textContent = title;
    const el = document.createElement("div");
    el.className = "plot";
    el.dataset.testid = `rec-plot-${series[0][0]}`;
    box2.append(h, el);
    $("rec-plots").append(box2);
    const width = Math.max(260, $("rec-plots").clientWidth - 4);
    const u = new uPlot(
      {
        width,
        height: 150,
        scales: { x: { time: false } },
        axes: [{ label: "t [s]", size: 40 }, { label: unit, size: 64, space: 18 }],
        series: [{ label: "t" }, ...series.map(([name, colour]) => ({ label: name, stroke: colour, width: 1.5 }))],
        legend: { show: true },
        plugins: [timeLine],
        cursor: { drag: { x: true, y: false } },
      },
      [T, ...series.map(([name]) => col[name])],
      el,
    );
    u.over.addEventListener("click", () => {
      if (u.cursor.left >= 0) setIndex(indexAt(u.posToVal(u.cursor.left, "x")));
    });
    plots.push(u);
  }
  const hasRef = col.theta1d.some((v) => Number.isFinite(v));
  addPlot("θ1 [rad]", hasRef ? [["theta1", "#1f6feb"], ["theta1d", "#8c959f"]] : [["theta1", "#1f6feb"]], "rad");
  addPlot("τ [N m]", [["tau", "#2f9e44"]], "N m");
  addPlot("push force [N]", [["push_force", "#d6336c"]], "N");

  // ------------------------------------------------------------------ controls
  const slider = $("rec-slider");
  slider.max = String(Math.max(0, N - 1));

  function setIndex(i) {
    index = Math.max(0, Math.min(N - 1, i | 0));
    slider.value = String(index);
    $("rec-time").textContent = N ? T[index].toFixed(3) : "0.000";
    $("rec-theta1").textContent = N ? col.theta1[index].toPrecision(6) : "0";
    drawScene(index);
    for (const u of plots) u.redraw(false, false);
  }

  function tick(now) {
    if (!playing) return;
    const speed = Number($("rec-speed").value) || 1;
    tPlay += ((now - wallPrev) / 1000) * speed;
    wallPrev = now;
    const i = indexAt(tPlay);
    setIndex(i);
    if (i >= N - 1) {
      setPlaying(false);
      return;
    }
    requestAnimationFrame(tick);
  }

  function setPlaying(on) {
    playing = on && N > 1;
    $("rec-play").textContent = playing ? "Pause" : "Play";
    if (playing) {
      if (index >= N - 1) setIndex(0);
      tPlay = T[index];
      wallPrev = performance.now();
      requestAnimationFrame(tick);
    }
  }

  slider.addEventListener("input", () => {
    setPlaying(false);
    setIndex(Number(slider.value));
  });
  $("rec-play").addEventListener("click", () => setPlaying(!playing));
  document.addEventListener("keydown", (e) => {
    if (e.target instanceof HTMLInputElement && e.target.type !== "range") return;
    if (e.key === " ") {
      e.preventDefault();
      setPlaying(!playing);
    } else if (e.key === "ArrowRight" || e.key === "ArrowLeft") {
      e.preventDefault();
      setPlaying(false);
      setIndex(index + (e.key === "ArrowRight" ? 1 : -1));
    }
  });
  // orbit and zoom
  let dragging = null;
  canvas.addEventListener("pointerdown", (e) => {
    dragging = [e.clientX, e.clientY];
    canvas.setPointerCapture(e.pointerId);
  });
  canvas.addEventListener("pointermove", (e) => {
    if (!dragging) return;
    cam.az -= (e.clientX - dragging[0]) * 0.01;
    cam.el = Math.max(-0.2, Math.min(1.4, cam.el + (e.clientY - dragging[1]) * 0.01));
    dragging = [e.clientX, e.clientY];
    drawScene(index);
  });
  canvas.addEventListener("pointerup", () => {
    dragging = null;
  });
  canvas.addEventListener(
    "wheel",
    (e) => {
      e.preventDefault();
      cam.dist = Math.max(0.3, cam.dist * Math.exp(e.deltaY * 0.001));
      drawScene(index);
    },
    { passive: false },
  );

  const m = REC.meta;
  $("rec-meta").textContent =
    `${m.preset || "custom"} · ${m.controller || ""} · ${N} samples of ${m.steps} control steps (every ${REC.stride}) · ` +
    `${(N ? T[N - 1] - T[0] : 0).toFixed(3)} s · exported ${m.exported || ""}`;
  setIndex(0);

  /** For tests and scripts: the player's state and controls. */
  window.iwipRecording = {
    n: N,
    duration: N ? T[N - 1] - T[0] : 0,
    setTime: (t) => setIndex(indexAt(t)),
    setIndex,
    play: () => setPlaying(true),
    state: () => ({ index, t: N ? T[index] : 0, theta1: N ? col.theta1[index] : 0, playing, frames, parts: { ...parts } }),
  };
})();

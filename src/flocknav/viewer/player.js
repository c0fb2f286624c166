// flocknav's browser player: hand-written, no library, one canvas for the swarm, one for the chart.
// The page's data block holds base64 typed arrays (docs/viewer.md describes the format).
(function () {
  "use strict";

  // ---- data ---------------------------------------------------------------------------------
  const data = JSON.parse(document.getElementById("flocknav-data").textContent);

  function bytes(b64) {
    if (typeof Uint8Array.fromBase64 === "function") return Uint8Array.fromBase64(b64);
    const s = atob(b64);
    const out = new Uint8Array(s.length);
    for (let i = 0; i < s.length; i++) out[i] = s.charCodeAt(i);
    return out;
  }
  function typed(b64, Type) {
    const u = bytes(b64);
    return new Type(u.buffer, u.byteOffset, u.byteLength / Type.BYTES_PER_ELEMENT);
  }

  const F = data.frames, N = data.drones, D = data.dims;
  const pos = typed(data.positions, Uint16Array);
  const dirs = typed(data.directions, Int8Array);
  const steps = typed(data.steps, Float64Array);
  const deg = typed(data.deg, Float32Array);
  const phi = typed(data.phi, Float32Array);
  const lo = data.lo, hi = data.hi;
  const q = lo.map((v, k) => (hi[k] - v) / 65535);
  const box = data.box;
  const colourings = data.colourings.map((c) => {
    const codes = Object.keys(c.codes).map(Number).sort((a, b) => a - b);
    return {
      name: c.name, codes,
      label: (k) => (c.codes[k] ? c.codes[k][0] : "code " + k),
      colour: (k) => (c.codes[k] ? c.codes[k][1] : "#888"),
      size: (k) => (c.codes[k] && c.codes[k][2]) || 1,
      values: typed(c.data, Uint8Array),
    };
  });

  // World coordinates of drone i at frame f.
  function wx(f, i) { return lo[0] + pos[(f * N + i) * D] * q[0]; }
  function wy(f, i) { return lo[1] + pos[(f * N + i) * D + 1] * q[1]; }
  function wz(f, i) { return D === 3 ? lo[2] + pos[(f * N + i) * D + 2] * q[2] : 0; }

  // ---- elements -----------------------------------------------------------------------------
  const $ = (id) => document.getElementById(id);
  const canvas = $("view"), ctx = canvas.getContext("2d");
  const chart = $("chart"), cctx = chart.getContext("2d");
  const slider = $("slider"), counter = $("counter"), playButton = $("play");
  const speedSelect = $("speed"), arrowsBox = $("arrows"), trailsBox = $("trails");
  const loopBox = $("loop"), colourSelect = $("colour-by");

  // ---- state --------------------------------------------------------------------------------
  const SPEEDS = [1, 2, 5, 10, 20, 30, 60, 120, 240];
  const state = {
    frame: 0, pos: 0, playing: false, fps: 30, max: false, last: null, dirty: true,
    colouring: 0, arrows: true, trails: false, loop: false, followed: -1,
    W: 0, H: 0, dpr: 1,
    view: { cx: 0, cy: 0, scale: 1 },              // 2D: world centre, pixels per unit
    camera: { yaw: -0.6, pitch: 0.45, zoom: 1, panX: 0, panY: 0 }, // 3D orbit
    draws: 0, drawMs: 0,
  };
  // Screen coordinates and screen directions of the shown frame.
  const sx = new Float32Array(N), sy = new Float32Array(N);
  const ux = new Float32Array(N), uy = new Float32Array(N);

  // World bounds of the scene (drones, box, path, obstacles): the 2D view fits them.
  function sceneBounds() {
    let x0 = lo[0], y0 = lo[1], x1 = hi[0], y1 = hi[1];
    const sc = data.scenario;
    if (!box && sc) {
      const more = [];
      if (sc.path && sc.path.type === "waypoints") sc.path.points.forEach((p) => more.push(p));
      (sc.obstacles || []).forEach((o) => {
        if (o.type === "disc") {
          more.push([o.center[0] - o.radius, o.center[1] - o.radius]);
          more.push([o.center[0] + o.radius, o.center[1] + o.radius]);
        } else if (o.type === "segment") { more.push(o.a); more.push(o.b); }
        else if (o.type === "half_plane") {
          // The boundary is drawn across the view; keep its point in sight if it is near.
          const p = o.point, span = Math.max(x1 - x0, y1 - y0);
          const d = Math.abs((p[0] - x0) * o.normal[0]) + Math.abs((p[1] - y0) * o.normal[1]);
          if (d < 2 * span) more.push([o.normal[0] ? p[0] : x0, o.normal[1] ? p[1] : y0]);
        }
      });
      more.forEach((p) => {
        x0 = Math.min(x0, p[0]); y0 = Math.min(y0, p[1]);
        x1 = Math.max(x1, p[0]); y1 = Math.max(y1, p[1]);
      });
    }
    return [x0, y0, x1, y1];
  }
  const bounds = sceneBounds();
  const centre3 = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), D === 3 ? 0.5 * (lo[2] + hi[2]) : 0];
  const radius3 = 0.5 * Math.hypot(hi[0] - lo[0], hi[1] - lo[1], D === 3 ? hi[2] - lo[2] : 0) || 1;

  // The 2D view fits the scene's bounds with a 4% margin each side (tests rely on this rule).
  function resetView() {
    const [x0, y0, x1, y1] = bounds;
    const w = Math.max(x1 - x0, 1e-9), h = Math.max(y1 - y0, 1e-9);
    state.view.scale = 0.92 * Math.min(state.W / w, state.H / h);
    state.view.cx = 0.5 * (x0 + x1);
    state.view.cy = 0.5 * (y0 + y1);
    state.camera = { yaw: -0.6, pitch: 0.45, zoom: 1, panX: 0, panY: 0 };
    state.dirty = true;
  }

  // ---- projection ---------------------------------------------------------------------------
  let cam = null; // the 3D camera terms of the shown frame
  function camera3() {
    const c = state.camera;
    const centre = state.followed >= 0
      ? [wx(state.frame, state.followed), wy(state.frame, state.followed), wz(state.frame, state.followed)]
      : centre3;
    const s = 0.46 * Math.min(state.W, state.H) / radius3 * c.zoom;
    return {
      cy: Math.cos(c.yaw), sy: Math.sin(c.yaw), cp: Math.cos(c.pitch), sp: Math.sin(c.pitch),
      centre, s, persp: 3 * radius3, ox: state.W / 2 + c.panX, oy: state.H / 2 + c.panY,
    };
  }
  // A world point on screen: [x, y, depth]. 2D: the view; 3D: yaw about z, pitch about x.
  function project(x, y, z) {
    if (D === 2) {
      const v = state.view;
      return [state.W / 2 + (x - v.cx) * v.scale, state.H / 2 - (y - v.cy) * v.scale, 0];
    }
    const X = x - cam.centre[0], Y = y - cam.centre[1], Z = z - cam.centre[2];
    const x1 = cam.cy * X - cam.sy * Y, y1 = cam.sy * X + cam.cy * Y;
    const up = cam.sp * y1 + cam.cp * Z, depth = cam.cp * y1 - cam.sp * Z;
    const k = cam.s * cam.persp / Math.max(cam.persp + depth, 0.05 * cam.persp);
    return [cam.ox + x1 * k, cam.oy - up * k, depth];
  }
  function unproject2(px, py) {
    const v = state.view;
    return [v.cx + (px - state.W / 2) / v.scale, v.cy - (py - state.H / 2) / v.scale];
  }

  function projectFrame(f) {
    if (D === 3) cam = camera3();
    else if (state.followed >= 0) {
      state.view.cx = wx(f, state.followed);
      state.view.cy = wy(f, state.followed);
    }
    const base = f * N * D;
    if (D === 2) {
      const v = state.view, hw = state.W / 2, hh = state.H / 2, s = v.scale;
      const ox = hw + (lo[0] - v.cx) * s, oy = hh - (lo[1] - v.cy) * s;
      const qx = q[0] * s, qy = q[1] * s;
      for (let i = 0, j = base; i < N; i++, j += 2) {
        sx[i] = ox + pos[j] * qx;
        sy[i] = oy - pos[j + 1] * qy;
        ux[i] = dirs[j] / 127;
        uy[i] = -dirs[j + 1] / 127;
      }
      return;
    }
    const c = cam;
    for (let i = 0, j = base; i < N; i++, j += 3) {
      const X = lo[0] + pos[j] * q[0] - c.centre[0];
      const Y = lo[1] + pos[j + 1] * q[1] - c.centre[1];
      const Z = lo[2] + pos[j + 2] * q[2] - c.centre[2];
      const x1 = c.cy * X - c.sy * Y, y1 = c.sy * X + c.cy * Y;
      const up = c.sp * y1 + c.cp * Z, depth = c.cp * y1 - c.sp * Z;
      const k = c.s * c.persp / Math.max(c.persp + depth, 0.05 * c.persp);
      sx[i] = c.ox + x1 * k;
      sy[i] = c.oy - up * k;
      const a = dirs[j] / 127, b = dirs[j + 1] / 127, e = dirs[j + 2] / 127;
      ux[i] = c.cy * a - c.sy * b;
      uy[i] = -(c.sp * (c.sy * a + c.cy * b) + c.cp * e);
    }
  }

  // ---- drawing ------------------------------------------------------------------------------
  // Arrow size in pixels: about 0.6 of the mean spacing on screen, from 3 to 12 px.
  function arrowSize() {
    let span;
    if (D === 2) {
      const [x0, y0, x1, y1] = bounds;
      span = Math.max(x1 - x0, y1 - y0) * state.view.scale;
    } else span = 2 * radius3 * cam.s;
    const spacing = span / Math.sqrt(Math.max(N, 1));
    return Math.min(12, Math.max(3, 0.6 * spacing));
  }

  const CHUNK = 1024;
  // Fill the path so far (outlined for the codes drawn larger, the alpha drones).
  function flush(outline) {
    ctx.fill();
    if (outline) ctx.stroke();
  }
  function drawDrones(f) {
    const col = colourings[state.colouring];
    const codes = col.values, base = f * N;
    const counts = new Map();
    for (let i = 0; i < N; i++) { const k = codes[base + i]; counts.set(k, (counts.get(k) || 0) + 1); }
    // The rarest codes on top (the alpha drones over the crowd).
    const order = Array.from(counts.keys()).sort((a, b) => counts.get(b) - counts.get(a) || b - a);
    const a0 = arrowSize();
    for (const k of order) {
      if (k === 0) continue; // padding: not drawn
      const a = a0 * col.size(k), outline = col.size(k) > 1;
      ctx.fillStyle = col.colour(k);
      ctx.strokeStyle = "#000";
      ctx.lineWidth = 1;
      ctx.beginPath();
      if (state.arrows) {
        // Paths of at most CHUNK arrows: the rasteriser fills several small paths faster.
        for (let i = 0, n = 0; i < N; i++) {
          if (codes[base + i] !== k) continue;
          if (++n % CHUNK === 0) { flush(outline); ctx.beginPath(); }
          let dx = ux[i], dy = uy[i];
          const len = Math.hypot(dx, dy);
          if (len < 1e-6) { dx = 1; dy = 0; } else { dx /= len; dy /= len; }
          const l = a * Math.max(len, 0.35), x = sx[i], y = sy[i];
          const bx = x - dx * l * 0.5, by = y - dy * l * 0.5, w = a * 0.42;
          ctx.moveTo(x + dx * l, y + dy * l);
          ctx.lineTo(bx - dy * w, by + dx * w);
          ctx.lineTo(bx + dy * w, by - dx * w); // no closePath: fill closes it (and is ~50x faster)
        }
      } else {
        const r = Math.max(1, a * 0.3);
        for (let i = 0; i < N; i++) {
          if (codes[base + i] === k) ctx.rect(sx[i] - r, sy[i] - r, 2 * r, 2 * r);
        }
      }
      flush(outline);
    }
    return counts;
  }

  function periodicJump(x0, y0, x1, y1, z0, z1) {
    return box && (Math.abs(x1 - x0) > box / 2 || Math.abs(y1 - y0) > box / 2 ||
                   Math.abs((z1 || 0) - (z0 || 0)) > box / 2);
  }

  function drawTrails(f) {
    const col = colourings[state.colouring];
    const T = N > 2000 ? 8 : 20, start = Math.max(0, f - T);
    if (f === 0) return;
    ctx.lineWidth = 1;
    ctx.globalAlpha = 0.35;
    const base = f * N;
    for (const k of col.codes) {
      ctx.beginPath();
      for (let i = 0; i < N; i++) {
        if (col.values[base + i] !== k) continue;
        trail(i, start, f);
      }
      ctx.strokeStyle = col.colour(k);
      ctx.stroke();
    }
    ctx.globalAlpha = 1;
  }
  function trail(i, start, f) {
    let px = wx(start, i), py = wy(start, i), pz = wz(start, i), p = project(px, py, pz);
    ctx.moveTo(p[0], p[1]);
    for (let g = start + 1; g <= f; g++) {
      const x = wx(g, i), y = wy(g, i), z = wz(g, i);
      p = project(x, y, z);
      if (periodicJump(px, py, x, y, pz, z)) ctx.moveTo(p[0], p[1]);
      else ctx.lineTo(p[0], p[1]);
      px = x; py = y; pz = z;
    }
  }

  function line(points, closed) {
    ctx.beginPath();
    points.forEach((p, k) => {
      const s = project(p[0], p[1], p[2] || 0);
      if (k === 0) ctx.moveTo(s[0], s[1]); else ctx.lineTo(s[0], s[1]);
    });
    if (closed) ctx.closePath();
  }

  function drawScene() {
    ctx.lineWidth = 1;
    ctx.setLineDash([]);
    if (D === 3) {
      const b = box ? [0, 0, 0, box, box, box] : [lo[0], lo[1], lo[2], hi[0], hi[1], hi[2]];
      const c = (i, j, k) => [b[3 * i], b[1 + 3 * j], b[2 + 3 * k]];
      ctx.strokeStyle = box ? "#333" : "#bbb";
      const edges = [];
      for (let i = 0; i < 2; i++) for (let j = 0; j < 2; j++) {
        edges.push([c(i, j, 0), c(i, j, 1)], [c(i, 0, j), c(i, 1, j)], [c(0, i, j), c(1, i, j)]);
      }
      ctx.beginPath();
      edges.forEach(([p, r]) => {
        const s = project(p[0], p[1], p[2]), t = project(r[0], r[1], r[2]);
        ctx.moveTo(s[0], s[1]); ctx.lineTo(t[0], t[1]);
      });
      ctx.stroke();
    } else if (box) {
      ctx.strokeStyle = "#333";
      line([[0, 0], [box, 0], [box, box], [0, box]], true);
      ctx.stroke();
    }
    const sc = data.scenario;
    if (!sc) return;
    (sc.obstacles || []).forEach(D === 2 ? drawObstacle : drawObstacle3);
    if (sc.path && sc.path.type === "waypoints") {
      ctx.strokeStyle = "#2a9d8f";
      ctx.lineWidth = 1.5;
      ctx.setLineDash([6, 4]);
      line(sc.path.points, sc.path.closed);
      ctx.stroke();
      ctx.setLineDash([]);
      ctx.fillStyle = "#2a9d8f";
      sc.path.points.forEach((p) => {
        const s = project(p[0], p[1], p[2] || 0);
        ctx.fillRect(s[0] - 3, s[1] - 3, 6, 6);
      });
    }
  }

  function drawObstacle(o) {
    const s = state.view.scale;
    ctx.fillStyle = "rgba(90, 90, 90, 0.22)";
    ctx.strokeStyle = "#555";
    if (o.type === "half_plane") {
      const [px, py] = o.point, [nx, ny] = o.normal, tx = -ny, ty = nx;
      const v = state.view;
      const R = Math.hypot(v.cx - px, v.cy - py) + Math.hypot(state.W, state.H) / s;
      line([[px + tx * R, py + ty * R], [px - tx * R, py - ty * R],
            [px - tx * R - nx * R, py - ty * R - ny * R], [px + tx * R - nx * R, py + ty * R - ny * R]], true);
      ctx.fill();
      ctx.lineWidth = 2;
      line([[px + tx * R, py + ty * R], [px - tx * R, py - ty * R]], false);
      ctx.stroke();
      ctx.setLineDash([4, 4]);
      ctx.lineWidth = 1;
      const d = o.detection;
      line([[px + tx * R + nx * d, py + ty * R + ny * d], [px - tx * R + nx * d, py - ty * R + ny * d]], false);
      ctx.stroke();
      ctx.setLineDash([]);
    } else if (o.type === "disc") {
      const c = project(o.center[0], o.center[1], 0);
      ctx.beginPath();
      ctx.arc(c[0], c[1], o.radius * s, 0, 2 * Math.PI);
      ctx.fill();
      ctx.lineWidth = 2;
      ctx.stroke();
      ctx.setLineDash([4, 4]);
      ctx.lineWidth = 1;
      ctx.beginPath();
      ctx.arc(c[0], c[1], (o.radius + o.detection) * s, 0, 2 * Math.PI);
      ctx.stroke();
      ctx.setLineDash([]);
    } else if (o.type === "segment") {
      ctx.lineWidth = 3;
      line([o.a, o.b], false);
      ctx.stroke();
    }
  }

  // 3D obstacles in grey: a half-space as its plane clipped to the scene's box [lo, hi]
  // (the polygon where the plane crosses the box's edges), a sphere as its outline and
  // wireframe, a vertical cylinder as its rims and sides over the box's height.
  function planePolygon(p, n) {
    const corner = (k) => [0, 1, 2].map((a) => ((k >> a) & 1 ? hi[a] : lo[a]));
    const dist = (c) => (c[0] - p[0]) * n[0] + (c[1] - p[1]) * n[1] + (c[2] - p[2]) * n[2];
    const pts = [];
    for (let a = 0; a < 8; a++) {
      const ca = corner(a), da = dist(ca);
      if (da === 0) pts.push(ca);
      for (let b = a + 1; b < 8; b++) {
        const x = a ^ b;
        if (x & (x - 1)) continue; // not an edge
        const cb = corner(b), db = dist(cb);
        if (da * db < 0) {
          const t = da / (da - db);
          pts.push([0, 1, 2].map((k) => ca[k] + t * (cb[k] - ca[k])));
        }
      }
    }
    if (pts.length < 3) return [];
    const c = [0, 1, 2].map((k) => pts.reduce((s, q) => s + q[k], 0) / pts.length);
    const u = [0, 1, 2].map((k) => pts[0][k] - c[k]);
    const w = [n[1] * u[2] - n[2] * u[1], n[2] * u[0] - n[0] * u[2], n[0] * u[1] - n[1] * u[0]];
    const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    const angle = (q) => { const d = [0, 1, 2].map((k) => q[k] - c[k]); return Math.atan2(dot(d, w), dot(d, u)); };
    return pts.sort((a, b) => angle(a) - angle(b));
  }
  function ring(cx, cy, cz, r, axis) {
    const pts = [];
    for (let k = 0; k < 48; k++) {
      const t = 2 * Math.PI * k / 48, a = r * Math.cos(t), b = r * Math.sin(t);
      pts.push(axis === 2 ? [cx + a, cy + b, cz] : axis === 1 ? [cx + a, cy, cz + b] : [cx, cy + a, cz + b]);
    }
    return pts;
  }
  function drawObstacle3(o) {
    ctx.fillStyle = "rgba(90, 90, 90, 0.22)";
    ctx.strokeStyle = "#555";
    ctx.lineWidth = 1;
    if (o.type === "half_space") {
      const poly = planePolygon(o.point, o.normal);
      if (!poly.length) return;
      line(poly, true);
      ctx.fill();
      ctx.lineWidth = 2;
      ctx.stroke();
    } else if (o.type === "sphere") {
      const [x, y, z] = o.center, r = o.radius, c = project(x, y, z);
      const k = cam.s * cam.persp / Math.max(cam.persp + c[2], 0.05 * cam.persp);
      ctx.beginPath();
      ctx.arc(c[0], c[1], r * k, 0, 2 * Math.PI);
      ctx.fill();
      ctx.stroke();
      ctx.globalAlpha = 0.6;
      [ring(x, y, z, r, 2), ring(x, y, z, r, 1), ring(x, y, z, r, 0)].forEach((pts) => {
        line(pts, true);
        ctx.stroke();
      });
      ctx.globalAlpha = 1;
    } else if (o.type === "cylinder") {
      const [x, y] = o.center_xy, r = o.radius;
      const bottom = ring(x, y, lo[2], r, 2), top = ring(x, y, hi[2], r, 2);
      [bottom, top].forEach((pts) => { line(pts, true); ctx.fill(); ctx.stroke(); });
      ctx.beginPath();
      for (let k = 0; k < 48; k += 6) {
        const s = project(...bottom[k]), t = project(...top[k]);
        ctx.moveTo(s[0], s[1]); ctx.lineTo(t[0], t[1]);
      }
      ctx.stroke();
    }
  }

  function drawFollowed(f) {
    const i = state.followed;
    if (i < 0) return;
    if (state.trails) {
      ctx.beginPath();
      trail(i, 0, f);
      ctx.lineWidth = 2;
      ctx.strokeStyle = "rgba(0, 0, 0, 0.7)";
      ctx.stroke();
    }
    ctx.beginPath();
    ctx.arc(sx[i], sy[i], arrowSize() * 1.6 + 4, 0, 2 * Math.PI);
    ctx.lineWidth = 2;
    ctx.strokeStyle = "#ff7f0e";
    ctx.stroke();
  }

  function draw() {
    const t0 = performance.now();
    const f = state.frame;
    ctx.setTransform(state.dpr, 0, 0, state.dpr, 0, 0);
    ctx.fillStyle = "#fff";
    ctx.fillRect(0, 0, state.W, state.H);
    projectFrame(f);
    drawScene();
    if (state.trails) drawTrails(f);
    const counts = drawDrones(f);
    drawFollowed(f);
    updateLabels(f, counts);
    drawChart(f);
    state.draws += 1;
    state.drawMs += performance.now() - t0;
    state.dirty = false;
  }

  // ---- labels, legend, follow panel -------------------------------------------------------
  const legendItems = $("legend-items");
  let legendCounts = [];
  function buildLegend() {
    const col = colourings[state.colouring];
    legendItems.textContent = "";
    legendCounts = col.codes.map((k) => {
      const li = document.createElement("li");
      const sw = document.createElement("span");
      sw.className = "swatch";
      sw.style.background = col.colour(k);
      const name = document.createElement("span");
      name.textContent = col.label(k);
      const count = document.createElement("span");
      count.className = "count";
      li.append(sw, name, count);
      li.dataset.code = String(k);
      legendItems.append(li);
      return [k, count];
    });
    const scene = $("scene-items");
    scene.textContent = "";
    const add = (text, style) => {
      const li = document.createElement("li");
      const sw = document.createElement("span");
      sw.className = style[0];
      sw.style.cssText = style[1];
      const t = document.createElement("span");
      t.textContent = text;
      li.append(sw, t);
      scene.append(li);
    };
    if (box) add("periodic box L = " + fmt(box), ["line-swatch", "border-top: 1px solid #333"]);
    const sc = data.scenario;
    if (sc && sc.path && sc.path.type === "waypoints") add("path (waypoints)", ["line-swatch", "color: #2a9d8f"]);
    if (sc && sc.path && sc.path.type === "constant") {
      const climb = D === 3 && sc.path.elevation ? ", elevation " + fmt(sc.path.elevation) + " rad" : "";
      add("path: constant heading " + fmt(sc.path.heading) + " rad" + climb, ["swatch", "background: none"]);
    }
    if (sc && (sc.obstacles || []).length) {
      add(D === 3 ? "obstacle" : "obstacle (dashed: detection)", ["swatch", "background: rgba(90,90,90,0.4)"]);
    }
    add("followed drone", ["swatch", "border: 2px solid #ff7f0e; border-radius: 50%"]);
  }
  function fmt(v) { return Number(v).toPrecision(4).replace(/\.?0+$/, ""); }

  const followInfo = $("follow-info");
  function updateLabels(f, counts) {
    slider.value = String(f);
    counter.textContent = "step " + steps[f] + " \u00b7 frame " + (f + 1) + " / " + F;
    for (const [k, el] of legendCounts) {
      const text = String(counts.get(k) || 0);
      if (el.textContent !== text) el.textContent = text;
    }
    const i = state.followed;
    followInfo.hidden = i < 0;
    if (i >= 0) {
      const col = colourings[state.colouring];
      const j = (f * N + i) * D;
      let where = "(" + fmt(wx(f, i)) + ", " + fmt(wy(f, i)) + (D === 3 ? ", " + fmt(wz(f, i)) : "") + ")";
      const h = Math.atan2(dirs[j + 1], dirs[j]) * 180 / Math.PI;
      followInfo.textContent = "Following drone " + i + " (" + col.label(col.values[f * N + i]) + ") at "
        + where + ", heading " + h.toFixed(0) + "\u00b0. Esc or click empty space to stop.";
    }
  }

  // ---- chart ------------------------------------------------------------------------------
  const CH = { left: 42, right: 12, top: 24, bottom: 24 };
  let chartCache = null, chartW = 0, chartH = 0;
  const s0 = steps[0], s1 = F > 1 ? steps[F - 1] : steps[0] + 1;
  function chartX(step) { return CH.left + (step - s0) / (s1 - s0) * (chartW - CH.left - CH.right); }
  function chartY(v) { return CH.top + (1 - v) * (chartH - CH.top - CH.bottom); }
  function buildChart() {
    const dpr = state.dpr;
    chartW = chart.clientWidth; chartH = chart.clientHeight;
    chart.width = Math.round(chartW * dpr); chart.height = Math.round(chartH * dpr);
    chartCache = document.createElement("canvas");
    chartCache.width = chart.width; chartCache.height = chart.height;
    const g = chartCache.getContext("2d");
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.fillStyle = "#fff"; g.fillRect(0, 0, chartW, chartH);
    g.strokeStyle = "#ccc"; g.lineWidth = 1; g.font = "11px system-ui, sans-serif"; g.fillStyle = "#555";
    g.textAlign = "right"; g.textBaseline = "middle";
    [0, 0.25, 0.5, 0.75, 1].forEach((v) => {
      g.beginPath(); g.moveTo(CH.left, chartY(v)); g.lineTo(chartW - CH.right, chartY(v)); g.stroke();
      g.fillText(v.toFixed(2), CH.left - 4, chartY(v));
    });
    g.textAlign = "center"; g.textBaseline = "top";
    for (let t = 0; t <= 5; t++) {
      const st = s0 + (s1 - s0) * t / 5;
      g.fillText(String(Math.round(st)), chartX(st), chartH - CH.bottom + 4);
    }
    g.textAlign = "left";
    g.fillText("step", 4, chartH - CH.bottom + 4);
    const series = [[deg, "#222", "Deg(k)"], [phi, "#2ca02c", "\u03c6(k)"]];
    series.forEach(([values, colour], n) => {
      g.beginPath();
      for (let f = 0; f < F; f++) {
        const x = chartX(steps[f]), y = chartY(values[f]);
        if (f === 0) g.moveTo(x, y); else g.lineTo(x, y);
      }
      g.strokeStyle = colour; g.lineWidth = n === 0 ? 1.6 : 1.2; g.stroke();
    });
    g.textBaseline = "middle"; g.textAlign = "left";
    series.forEach(([, colour, label], n) => {
      const x = chartW - CH.right - 150 + 75 * n, y = 11;
      g.strokeStyle = colour; g.lineWidth = 2;
      g.beginPath(); g.moveTo(x, y); g.lineTo(x + 18, y); g.stroke();
      g.fillStyle = colour; g.fillText(label, x + 22, y);
    });
  }
  function drawChart(f) {
    if (!chartCache) return;
    cctx.setTransform(1, 0, 0, 1, 0, 0);
    cctx.drawImage(chartCache, 0, 0);
    cctx.setTransform(state.dpr, 0, 0, state.dpr, 0, 0);
    const x = Math.round(chartX(steps[f])) + 0.5;
    cursorX = x;
    cctx.strokeStyle = "#ff7f0e"; cctx.lineWidth = 2;
    cctx.beginPath(); cctx.moveTo(x, CH.top); cctx.lineTo(x, chartH - CH.bottom); cctx.stroke();
    cctx.fillStyle = "#222"; cctx.font = "11px system-ui, sans-serif";
    cctx.textAlign = "left"; cctx.textBaseline = "middle";
    cctx.fillText("step " + steps[f] + ":  Deg " + deg[f].toFixed(4) + "   \u03c6 " + phi[f].toFixed(4), CH.left, 11);
  }
  let cursorX = -1;
  function frameAtChart(px) {
    const st = s0 + (px - CH.left) / (chartW - CH.left - CH.right) * (s1 - s0);
    let a = 0, b = F - 1;
    while (b - a > 1) { const m = (a + b) >> 1; if (steps[m] <= st) a = m; else b = m; }
    return Math.abs(steps[b] - st) < Math.abs(steps[a] - st) ? b : a;
  }

  // ---- playback ---------------------------------------------------------------------------
  function seek(f) {
    f = Math.max(0, Math.min(F - 1, Math.round(f)));
    state.frame = f; state.pos = f; state.dirty = true;
  }
  function play() {
    if (state.frame >= F - 1) seek(0);
    state.playing = true; state.last = null; playButton.textContent = "Pause";
  }
  function pause() { state.playing = false; playButton.textContent = "Play"; }
  function tick(t) {
    if (state.playing) {
      if (state.max) state.pos += 1;
      else if (state.last !== null) state.pos += (t - state.last) / 1000 * state.fps;
      state.last = t;
      if (state.pos >= F - 1) {
        if (state.loop && F > 1) state.pos = state.pos % (F - 1);
        else { state.pos = F - 1; pause(); }
      }
      const f = Math.floor(state.pos);
      if (f !== state.frame) { state.frame = f; state.dirty = true; }
    }
    if (state.dirty) draw();
    requestAnimationFrame(tick);
  }

  // ---- controls ---------------------------------------------------------------------------
  SPEEDS.forEach((v) => speedSelect.add(new Option(v + " frames/s", String(v), false, v === 30)));
  speedSelect.add(new Option("every display frame", "max"));
  speedSelect.addEventListener("change", () => {
    state.max = speedSelect.value === "max";
    if (!state.max) state.fps = Number(speedSelect.value);
  });
  colourings.forEach((c, k) => colourSelect.add(new Option(c.name, String(k))));
  colourSelect.disabled = colourings.length < 2;
  colourSelect.addEventListener("change", () => {
    state.colouring = Number(colourSelect.value); buildLegend(); state.dirty = true;
  });
  slider.max = String(F - 1);
  slider.addEventListener("input", () => seek(Number(slider.value)));
  playButton.addEventListener("click", () => (state.playing ? pause() : play()));
  arrowsBox.addEventListener("change", () => { state.arrows = arrowsBox.checked; state.dirty = true; });
  trailsBox.addEventListener("change", () => { state.trails = trailsBox.checked; state.dirty = true; });
  loopBox.addEventListener("change", () => { state.loop = loopBox.checked; });
  const followAlpha = $("follow-alpha");
  followAlpha.disabled = data.alpha < 0;
  followAlpha.addEventListener("click", () => follow(data.alpha));
  $("reset").addEventListener("click", () => { follow(-1); resetView(); });

  function follow(i) {
    if (D === 2 && i < 0 && state.followed >= 0) {
      // Stay where the followed drone was.
      state.view.cx = wx(state.frame, state.followed); state.view.cy = wy(state.frame, state.followed);
    }
    if (D === 3) { state.camera.panX = 0; state.camera.panY = 0; }
    state.followed = i; state.dirty = true;
  }

  // The drone nearest a point of the canvas, within 12 px, or -1.
  function pick(px, py) {
    let best = -1, bestD = 144;
    for (let i = 0; i < N; i++) {
      const d = (sx[i] - px) ** 2 + (sy[i] - py) ** 2;
      if (d < bestD) { bestD = d; best = i; }
    }
    return best;
  }

  let drag = null;
  canvas.addEventListener("pointerdown", (e) => {
    canvas.setPointerCapture(e.pointerId);
    drag = { x: e.offsetX, y: e.offsetY, moved: false, pan: e.shiftKey || e.button === 2 };
  });
  canvas.addEventListener("pointermove", (e) => {
    if (!drag) return;
    const dx = e.offsetX - drag.x, dy = e.offsetY - drag.y;
    if (!drag.moved && dx * dx + dy * dy < 9) return;
    drag.moved = true;
    drag.x = e.offsetX; drag.y = e.offsetY;
    if (D === 3 && !drag.pan) {
      state.camera.yaw += dx * 0.01;
      state.camera.pitch = Math.max(-1.55, Math.min(1.55, state.camera.pitch + dy * 0.01));
    } else if (D === 3) {
      state.camera.panX += dx; state.camera.panY += dy;
    } else {
      if (state.followed >= 0) follow(-1);
      state.view.cx -= dx / state.view.scale; state.view.cy += dy / state.view.scale;
    }
    state.dirty = true;
  });
  canvas.addEventListener("pointerup", (e) => {
    if (drag && !drag.moved) follow(pick(e.offsetX, e.offsetY));
    drag = null;
  });
  canvas.addEventListener("contextmenu", (e) => e.preventDefault());
  canvas.addEventListener("wheel", (e) => {
    e.preventDefault();
    const k = Math.exp(-e.deltaY * 0.0015);
    if (D === 3) state.camera.zoom *= k;
    else {
      const v = state.view;
      const [x, y] = state.followed >= 0 ? [v.cx, v.cy] : unproject2(e.offsetX, e.offsetY);
      v.scale *= k;
      if (state.followed < 0) {
        v.cx = x - (e.offsetX - state.W / 2) / v.scale;
        v.cy = y + (e.offsetY - state.H / 2) / v.scale;
      }
    }
    state.dirty = true;
  }, { passive: false });

  let chartDrag = false;
  chart.addEventListener("pointerdown", (e) => {
    chartDrag = true; chart.setPointerCapture(e.pointerId); seek(frameAtChart(e.offsetX));
  });
  chart.addEventListener("pointermove", (e) => { if (chartDrag) seek(frameAtChart(e.offsetX)); });
  chart.addEventListener("pointerup", () => { chartDrag = false; });

  window.addEventListener("keydown", (e) => {
    const tag = e.target && e.target.tagName;
    if (tag === "SELECT" || tag === "BUTTON" || (tag === "INPUT" && e.target.type !== "range")) {
      if (e.key === " ") return;
    }
    if (e.key === " ") { e.preventDefault(); state.playing ? pause() : play(); }
    else if (tag === "INPUT" && e.target.type === "range") return;
    else if (e.key === "ArrowRight") { pause(); seek(state.frame + 1); }
    else if (e.key === "ArrowLeft") { pause(); seek(state.frame - 1); }
    else if (e.key === "Home") seek(0);
    else if (e.key === "End") seek(F - 1);
    else if (e.key === "Escape") follow(-1);
    else if (e.key === "f" && data.alpha >= 0) follow(data.alpha);
    else if (e.key === "r") { follow(-1); resetView(); }
  });

  // ---- layout -----------------------------------------------------------------------------
  function layout() {
    state.dpr = Math.min(window.devicePixelRatio || 1, 2);
    const w = canvas.parentElement.clientWidth;
    const h = Math.max(280, Math.min(w * 0.75, window.innerHeight - 300));
    const first = state.W === 0;
    state.W = w; state.H = Math.round(h);
    canvas.style.height = state.H + "px";
    canvas.width = Math.round(w * state.dpr); canvas.height = Math.round(state.H * state.dpr);
    if (first) resetView();
    buildChart();
    state.dirty = true;
  }
  window.addEventListener("resize", layout);

  // ---- start ------------------------------------------------------------------------------
  const facts = data.facts || {};
  const parts = [data.kind, N + " drones", D === 3 ? "3D" : "2D"];
  if (facts.model) parts.push("model " + facts.model);
  parts.push("trial " + facts.trial, "seed " + facts.seed);
  parts.push(F + " frames" + (data.every > 1 ? " (every " + data.every + "th of " + facts.snapshots + " snapshots)" : ""));
  if (facts.reference !== undefined) parts.push("reference " + fmt(facts.reference) + " rad");
  $("facts").textContent = parts.join(" \u00b7 ");
  $("help").textContent = "Space: play/pause \u00b7 \u2190 \u2192: step \u00b7 wheel: zoom \u00b7 "
    + (D === 3 ? "drag: rotate \u00b7 shift-drag: pan" : "drag: pan")
    + " \u00b7 click a drone: follow it \u00b7 f: follow alpha \u00b7 r: reset \u00b7 click the chart: seek";
  buildLegend();
  layout();

  // For scripts and tests: the player's state, read-only, and its controls.
  window.flocknav = {
    frames: F, drones: N, dims: D,
    frame: () => state.frame, step: () => steps[state.frame], playing: () => state.playing,
    seek: (f) => { seek(f); draw(); }, play, pause, follow, followed: () => state.followed,
    camera: () => Object.assign({}, state.camera), view: () => Object.assign({}, state.view),
    cursorX: () => cursorX, chartX: (step) => chartX(step),
    stats: () => ({ draws: state.draws, drawMs: state.drawMs }),
    setSpeed: (v) => { speedSelect.value = String(v); speedSelect.dispatchEvent(new Event("change")); },
  };
  draw();
  requestAnimationFrame(tick);
})();

// cnerf view: the page's camera, frame requests and overlays. No build step, no dependencies.
//
// The camera orbits `target` at `dist`, azimuth `az` and elevation `el` (radians) about +Z, with a
// vertical field of view `fov` (degrees); it is sent as nerfstudio's row-major camera_to_world
// (OpenGL: the camera looks down -Z, +Y up). Every camera change takes a new sequence number and
// asks for a coarse frame; when the camera has rested STILL_MS a refined frame is asked for with
// another. A frame is shown only if its number is at least that of the latest camera change and
// above the one shown, so a stale frame never replaces a newer camera's.
"use strict";
(() => {
  const STILL_MS = 150, POLL_MS = 300;
  const $ = (id) => document.getElementById(id);
  const frame = $("frame"), overlay = $("overlay"), stage = $("stage");
  const cam = { target: [0, 0, 0], dist: 4, az: 0.6, el: 0.35, fov: 40 };
  let S = null;             // the server's state
  let seq = 0;              // last sequence number used
  let camSeq = 0;           // sequence number of the latest camera change
  let shownSeq = 0, shownQuality = "", shownVersion = -1, refinedSeq = 0;
  let stillTimer = null, lastMs = { coarse: null, fine: null };
  const picks = [];

  const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
  const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
  const mul = (a, s) => [a[0] * s, a[1] * s, a[2] * s];
  const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
  const norm = (a) => mul(a, 1 / Math.hypot(a[0], a[1], a[2]));
  const f = (v) => Number(v.toFixed(4));

  function basis() {
    const d = [Math.cos(cam.el) * Math.cos(cam.az), Math.cos(cam.el) * Math.sin(cam.az), Math.sin(cam.el)];
    const eye = add(cam.target, mul(d, cam.dist));
    const fwd = norm(sub(cam.target, eye));
    const right = norm(cross(fwd, [0, 0, 1]));
    const up = cross(right, fwd);
    return { eye, fwd, right, up };
  }
  // row-major camera_to_world: columns right, up, -forward, eye
  function matrix() {
    const { eye, fwd, right, up } = basis();
    return [right[0], up[0], -fwd[0], eye[0], right[1], up[1], -fwd[1], eye[1], right[2], up[2], -fwd[2], eye[2], 0, 0, 0, 1];
  }
  function setFromMatrix(m, fov) {
    const eye = [m[3], m[7], m[11]], back = [m[2], m[6], m[10]];
    const c = S && S.range ? S.range.centre : cam.target;
    // keep the target on the view axis, at the distance of the centre along it
    const t = Math.max(0.1, dot(sub(eye, c), back));
    cam.target = sub(eye, mul(back, t));
    cam.dist = t;
    cam.el = Math.asin(Math.max(-1, Math.min(1, back[2])));
    cam.az = Math.atan2(back[1], back[0]);
    cam.fov = fov;
  }
  function project(p, W, H) {
    const { eye, fwd, right, up } = basis();
    const d = sub(p, eye), z = dot(d, fwd);
    const fpx = 0.5 * H / Math.tan(0.5 * cam.fov * Math.PI / 180);
    return [W / 2 + fpx * dot(d, right) / z, H / 2 - fpx * dot(d, up) / z, z];
  }

  function camQuery() {
    return "m=" + matrix().map((v) => v.toPrecision(9)).join(",") + "&fov=" + cam.fov.toPrecision(9) + "&view=" + ($("before").checked ? "before" : "after");
  }
  async function request(quality) {
    const n = ++seq;
    const t0 = performance.now();
    let r;
    try { r = await fetch(`/api/frame?seq=${n}&q=${quality}&${camQuery()}`); } catch (e) { return; }
    if (r.status !== 200) return;
    const blob = await r.blob();
    const bmp = await createImageBitmap(blob);
    if (n < camSeq || n <= shownSeq) return; // stale: a newer camera or frame is already there
    const ctx = frame.getContext("2d");
    ctx.imageSmoothingEnabled = quality === "coarse";
    ctx.clearRect(0, 0, frame.width, frame.height);
    ctx.drawImage(bmp, 0, 0, frame.width, frame.height);
    shownSeq = n; shownQuality = quality; shownVersion = Number(r.headers.get("X-Version"));
    if (quality === "fine") refinedSeq = n;
    lastMs[quality] = { server: Number(r.headers.get("X-Render-Ms")), total: performance.now() - t0 };
    info();
  }
  function changed() {
    camSeq = seq + 1;
    request("coarse");
    drawOverlay();
    clearTimeout(stillTimer);
    stillTimer = setTimeout(() => request("fine"), STILL_MS);
  }
  function info() {
    const ms = (q) => lastMs[q] ? `${lastMs[q].server.toFixed(0)} ms render, ${lastMs[q].total.toFixed(0)} ms round trip` : "–";
    $("info").textContent = `frame #${shownSeq} ${shownQuality}  coarse: ${ms("coarse")}  fine: ${ms("fine")}\n` +
      `az ${(cam.az * 180 / Math.PI).toFixed(1)}° el ${(cam.el * 180 / Math.PI).toFixed(1)}° dist ${cam.dist.toFixed(3)}`;
  }

  function drawOverlay() {
    const ctx = overlay.getContext("2d"), W = overlay.width, H = overlay.height;
    ctx.clearRect(0, 0, W, H);
    if (!S) return;
    const line = (s, colour, width) => {
      let a = project([s[0], s[1], s[2]], W, H), b = project([s[3], s[4], s[5]], W, H);
      if (a[2] <= 1e-3 || b[2] <= 1e-3) return;
      ctx.strokeStyle = colour; ctx.lineWidth = width;
      ctx.beginPath(); ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]); ctx.stroke();
    };
    if ($("box").checked && S.box) {
      const [lo, hi] = S.box;
      for (let k = 0; k < 8; k++) for (const bit of [1, 2, 4]) if (!(k & bit)) {
        const c = (q) => [[lo[0], hi[0]][q & 1], [lo[1], hi[1]][(q >> 1) & 1], [lo[2], hi[2]][q >> 2]];
        line([...c(k), ...c(k | bit)], "rgba(90,90,90,0.7)", 1);
      }
    }
    if ($("wires").checked) {
      const colours = { region: "#e08000", region_bounds: "rgba(224,128,0,0.6)", placement: "#0070e0", axes: null };
      for (const w of S.wires) {
        w.segments.forEach((s, i) => line(s, w.kind === "axes" ? ["#d00", "#0a0", "#00d"][i % 3] : colours[w.kind], w.kind === "axes" ? 2 : 1.5));
      }
    }
    for (const p of picks.slice(-2)) {
      const q = project(p, W, H);
      if (q[2] > 0) { ctx.fillStyle = "#e00"; ctx.beginPath(); ctx.arc(q[0], q[1], 4, 0, 7); ctx.fill(); }
    }
  }

  // ---- controls: mouse, wheel / trackpad, touch (pointer events) ----
  const pointers = new Map();
  let drag = null, moved = false;
  function pan(dx, dy) {
    const { right, up } = basis();
    const s = cam.dist * 2 * Math.tan(0.5 * cam.fov * Math.PI / 180) / frame.height;
    cam.target = add(cam.target, add(mul(right, -dx * s), mul(up, dy * s)));
  }
  stage.addEventListener("contextmenu", (e) => e.preventDefault());
  stage.addEventListener("pointerdown", (e) => {
    stage.setPointerCapture(e.pointerId);
    pointers.set(e.pointerId, [e.offsetX, e.offsetY]);
    drag = { x: e.offsetX, y: e.offsetY, panning: e.button === 2 || e.shiftKey, x0: e.offsetX, y0: e.offsetY };
    moved = false;
  });
  stage.addEventListener("pointermove", (e) => {
    if (!pointers.has(e.pointerId) || !drag) return;
    const prev = pointers.get(e.pointerId);
    pointers.set(e.pointerId, [e.offsetX, e.offsetY]);
    if (pointers.size === 2) {
      // two fingers: pinch to zoom, move to pan
      const [a, b] = [...pointers.values()];
      const other = [...pointers.entries()].find(([id]) => id !== e.pointerId)[1];
      const before = Math.hypot(prev[0] - other[0], prev[1] - other[1]), after = Math.hypot(a[0] - b[0], a[1] - b[1]);
      if (before > 0 && after > 0) cam.dist *= before / after;
      pan((e.offsetX - prev[0]) / 2, (e.offsetY - prev[1]) / 2);
    } else {
      const dx = e.offsetX - drag.x, dy = e.offsetY - drag.y;
      if (drag.panning) pan(dx, dy);
      else { cam.az -= dx * 0.008; cam.el = Math.max(-1.55, Math.min(1.55, cam.el + dy * 0.008)); }
      drag.x = e.offsetX; drag.y = e.offsetY;
    }
    if (Math.hypot(e.offsetX - drag.x0, e.offsetY - drag.y0) > 3) moved = true;
    changed();
  });
  const up = (e) => {
    pointers.delete(e.pointerId);
    if (drag && !moved && pointers.size === 0 && e.button === 0) pick(e.offsetX, e.offsetY);
    if (pointers.size === 0) drag = null;
  };
  stage.addEventListener("pointerup", up);
  stage.addEventListener("pointercancel", up);
  stage.addEventListener("wheel", (e) => {
    e.preventDefault();
    // trackpad pinch arrives as ctrl+wheel; both zoom
    cam.dist *= Math.exp(e.deltaY * (e.ctrlKey ? 0.01 : 0.0015));
    changed();
  }, { passive: false });

  document.querySelectorAll("[data-preset]").forEach((b) => b.addEventListener("click", () => {
    const p = b.dataset.preset;
    const c = S && S.box ? S.box[0].map((v, i) => 0.5 * (v + S.box[1][i])) : [0, 0, 0];
    cam.target = c;
    cam.el = p[1] === "z" ? (p[0] === "+" ? 1.55 : -1.55) : 0;
    if (p[1] === "x") cam.az = p[0] === "+" ? 0 : Math.PI;
    if (p[1] === "y") cam.az = p[0] === "+" ? Math.PI / 2 : -Math.PI / 2;
    changed();
  }));
  $("train").addEventListener("click", () => { toStart(); changed(); });
  let orbitTimer = null;
  $("orbit").addEventListener("click", () => {
    if (orbitTimer) { clearInterval(orbitTimer); orbitTimer = null; return; }
    const r = S && S.range;
    const a0 = r ? r.azimuth_deg[0] : 0, a1 = r ? r.azimuth_deg[1] : 360;
    if (r) { cam.target = r.centre; cam.dist = r.distance[1]; cam.el = r.elevation_deg[1] * Math.PI / 180; }
    let t = 0;
    orbitTimer = setInterval(() => {
      t += 0.01;
      // back and forth over an arc of training cameras, round and round a full circle
      const u = r && !r.full ? 0.5 - 0.5 * Math.cos(Math.PI * t) : t % 1;
      cam.az = (a0 + (a1 - a0) * u) * Math.PI / 180;
      changed();
    }, 120);
  });
  $("before").addEventListener("change", () => changed());
  $("wires").addEventListener("change", drawOverlay);
  $("box").addEventListener("change", drawOverlay);

  // ---- reading coordinates, RON ----
  async function pick(x, y) {
    const i = Math.floor(x * S.width / frame.width), j = Math.floor(y * S.height / frame.height);
    const r = await (await fetch(`/api/pick?${camQuery()}&x=${i}&y=${j}`)).json();
    if (!r.hit) { $("pick").textContent = `pixel (${i}, ${j}): no surface`; return; }
    picks.push(r.point);
    $("pick").textContent = `pixel (${i}, ${j}): (${r.point.map(f).join(", ")})  opacity ${r.opacity.toFixed(2)}`;
    $("ron").value = `(${r.point.map(f).join(", ")})`;
    drawOverlay();
  }
  const tuple = (p) => `(${p.map(f).join(", ")})`;
  const last2 = () => picks.length >= 2 ? [picks[picks.length - 2], picks[picks.length - 1]] : null;
  const copy = (text) => { $("ron").value = text; if (navigator.clipboard) navigator.clipboard.writeText(text).catch(() => {}); };
  $("copy-point").addEventListener("click", () => picks.length && copy(tuple(picks[picks.length - 1])));
  $("copy-box").addEventListener("click", () => { const q = last2(); if (q) copy(`Box(min: ${tuple(q[0].map((v, i) => Math.min(v, q[1][i])))}, max: ${tuple(q[0].map((v, i) => Math.max(v, q[1][i])))})`); });
  $("copy-sphere").addEventListener("click", () => { const q = last2(); if (q) copy(`Sphere(center: ${tuple(q[0])}, radius: ${f(Math.hypot(...sub(q[1], q[0])))})`); });
  $("copy-move").addEventListener("click", () => { const q = last2(); if (q) copy(`(translate: ${tuple(sub(q[1], q[0]))})`); });

  // ---- camera path, screenshot ----
  function cameraPath() {
    return {
      camera_type: "perspective", render_width: S.width, render_height: S.height, fps: 24, seconds: 1,
      camera_path: [{ camera_to_world: matrix(), fov: cam.fov, aspect: S.width / S.height }],
    };
  }
  function download(name, href) { const a = document.createElement("a"); a.href = href; a.download = name; a.click(); }
  $("export").addEventListener("click", () => {
    const text = JSON.stringify(cameraPath(), null, 1);
    $("campath").value = text;
    download("camera_path.json", URL.createObjectURL(new Blob([text], { type: "application/json" })));
  });
  $("shot").addEventListener("click", () => {
    const c = document.createElement("canvas");
    c.width = S.width; c.height = S.height;
    const ctx = c.getContext("2d");
    ctx.drawImage(frame, 0, 0, c.width, c.height);
    ctx.drawImage(overlay, 0, 0, c.width, c.height);
    download("cnerf_view.png", c.toDataURL("image/png"));
  });

  // ---- state ----
  function toStart() {
    if (S.start) { setFromMatrix(S.start.m, S.start.fov); return; }
    const lo = S.box[0], hi = S.box[1];
    cam.target = lo.map((v, i) => 0.5 * (v + hi[i]));
    cam.dist = 1.1 * 0.5 * Math.hypot(...sub(hi, lo)) / Math.sin(0.5 * cam.fov * Math.PI / 180);
  }
  async function poll() {
    try {
      const s = await (await fetch("/api/state")).json();
      const first = !S || (!S.box && s.box);
      const newer = !S || s.version !== S.version;
      S = s;
      if (first) {
        frame.width = overlay.width = s.width; frame.height = overlay.height = s.height;
        stage.style.width = s.width + "px"; stage.style.height = s.height + "px";
        if (s.box) toStart();
      }
      $("title").textContent = s.title || "(no scene yet)";
      $("errors").textContent = s.errors.join("\n");
      $("before").disabled = !s.before;
      if (newer && s.box) changed();
    } catch (e) { /* the server restarts: keep polling */ }
    setTimeout(poll, POLL_MS);
  }
  // for tests and scripting: what is on screen
  window.cnerfViewer = {
    status: () => ({ seq, camSeq, shownSeq, shownQuality, refinedSeq, shownVersion, version: S ? S.version : -1, errors: S ? S.errors : [], lastMs }),
    cameraPath,
    frameDataUrl: () => frame.toDataURL("image/png"),
  };
  poll();
})();

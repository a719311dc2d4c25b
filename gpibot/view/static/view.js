// gpibot view: the page. Plain canvas drawing, no library; everything comes from this
// server (/api/events, /api/state, /api/timeline, /api/frame.jpg).
"use strict";

const WINDOW_S = 30;            // plots and paths: the last 30 s
const IMAGE_CSS_PX = 704;       // the image's width on the page (view.css), px
const PLOT_PERIOD_MS = 200;     // plots and figures redrawn at most 5 times a second: the
                                // browser shares the cores with the loop
const COLORS = { reference: "#2ca02c", estimate: "#ff7f0e", measured: "#1f77b4",
                 truth: "#999999", left: "#1f77b4", right: "#d62728" };
// A group: each robot drawn in its own colour (robot 1 first), its reference dashed; where
// the safety layer changed a robot's input, a red dot on its path and a red ring.
const ROBOT_COLORS = ["#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b",
                      "#e377c2", "#bcbd22"];
const INTERVENED = "#e00000";
const robotColor = (k) => ROBOT_COLORS[(k - 1) % ROBOT_COLORS.length];

const view = {
  scene: null, points: [], overlay: null, state: null, image: null, imageFrame: -1,
  now: null, replay: null, playing: false, dirty: true, plotsDirty: true, stateDirty: true,
  fresh: true, robots: [1], selected: 1,
};
window.gpibotView = view;        // for the browser tests

const $ = (id) => document.getElementById(id);

// ---- data in ------------------------------------------------------------------------

function onMessage(msg) {
  if (msg.scene) setScene(msg.scene);
  if (msg.points && msg.points.length && !view.replay) {
    // A new connection (after an error, or the tab was hidden) is sent the whole 30 s again.
    if (view.fresh) view.points = [];
    for (const p of msg.points) view.points.push(p);
    const last = view.points[view.points.length - 1].t;
    let cut = 0;
    while (cut < view.points.length && last - view.points[cut].t > WINDOW_S) cut++;
    if (cut) view.points.splice(0, cut);
    view.plotsDirty = true;
  }
  view.fresh = false;
  // The overlay is drawn with the image it belongs to: the canvas changes only when a new
  // image has been decoded (or, with no image, with the plots).
  const overlays = msg.overlays || (msg.overlay ? [msg.overlay] : null);
  if (msg.jpeg) showJpeg(Promise.resolve(base64Blob(msg.jpeg)), msg.jpeg_frame, overlays);
  if (msg.state) {
    view.state = msg.state;
    if (msg.state.robots) setRobots(msg.state.robots.map((r) => r.robot));
    if (!view.replay && msg.state.t !== null) view.now = msg.state.t;
    view.stateDirty = true;
  }
  schedule();
}

// A group's robots: a choice of whose figures, wheels, pulses and latency are shown (the
// tracking error is plotted for every robot, and the image shows them all).
function setRobots(robots) {
  if (robots.join() === view.robots.join()) return;
  view.robots = robots;
  if (!robots.includes(view.selected)) view.selected = robots[0];
  const select = $("robot");
  select.replaceChildren(...robots.map((k) => {
    const o = document.createElement("option");
    o.value = k; o.textContent = "robot " + k; o.selected = k === view.selected; return o;
  }));
  select.hidden = robots.length < 2;
  $("legend-group").hidden = robots.length < 2;
  view.dirty = view.plotsDirty = view.stateDirty = true;
}

const group = () => view.robots.length > 1;
const ofRobot = (pts, k) => pts.filter((p) => (p.robot ?? 1) === k);

function base64Blob(text) {
  let bytes;
  if (Uint8Array.fromBase64) bytes = Uint8Array.fromBase64(text);
  else {
    const bin = atob(text);
    bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
  }
  return new Blob([bytes], { type: "image/jpeg" });
}

// One JPEG is decoded at a time, off the page's main thread (createImageBitmap); one that
// arrives meanwhile waits in a single slot, replaced by any newer one.
let decoding = false, waiting = null;

async function showJpeg(blob, frame, overlay) {
  if (decoding) { waiting = [blob, frame, overlay]; return; }
  decoding = true;
  try {
    const bitmap = await createImageBitmap(await blob);
    if (view.image) view.image.close();
    view.image = bitmap; view.imageFrame = frame; view.overlay = overlay; view.dirty = true;
    schedule();
  } catch (e) {
    // a frame that does not decode is skipped; the next one replaces it
  } finally {
    decoding = false;
    if (waiting) { const next = waiting; waiting = null; showJpeg(...next); }
  }
}

function setScene(scene) {
  view.scene = scene;
  $("mode").textContent = { run: "run", setup: "camera setup", replay: "replay" }[scene.mode] || scene.mode;
  $("stop").hidden = scene.mode !== "run";
  $("plots").hidden = scene.mode === "setup";
  if (scene.mode === "replay" && !view.loading) { view.loading = true; loadTimeline(); }
}

async function loadTimeline() {
  const r = await fetch("/api/timeline");
  const tl = await r.json();
  view.replay = tl;
  view.points = tl.points;
  setRobots([...new Set(tl.points.map((p) => p.robot ?? 1))].sort((a, b) => a - b));
  const slider = $("slider");
  slider.min = tl.t0; slider.max = tl.t1; slider.step = 1 / 30; slider.value = tl.t0;
  view.now = tl.t0;
  $("replay").hidden = false;
  view.dirty = view.plotsDirty = view.stateDirty = true;
  schedule();
}

// ---- status -------------------------------------------------------------------------

function fmt(v, digits = 1, unit = "") {
  if (v === null || v === undefined) return "--";
  if (typeof v === "number") return v.toFixed(digits) + (unit ? " " + unit : "");
  return String(v);
}

function showState(s) {
  const pill = $("state");
  const label = s.mode === "run" ? s.state : s.mode;
  setText(pill, s.stop_requested && s.state !== "stopped" ? "stopping" : label);
  if (pill.className !== "pill " + label) pill.className = "pill " + label;
  if (s.state === "stopped") $("stop").disabled = true;
  const rows = [["frame", fmt(s.frame, 0)], ["time", fmt(s.t, 2, "s")]];
  if (s.robots) {
    // One line per robot, then the chosen robot's figures.
    for (const r of s.robots) {
      const err = fmt(r.tracking_error_mm, 1, "mm");
      const where = r.found ? "tracked" : (r.reason || "not found");
      const link = r.connected === false ? ", link DOWN" : "";
      const steer = r.interventions + " safety interventions" + (r.intervened ? " (now)" : "");
      rows.push(["robot " + r.robot, err + ", " + where + link + ", " + steer,
                 !r.found || r.connected === false]);
    }
    const chosen = s.robots.find((r) => r.robot === view.selected);
    if (chosen) s = { ...s, ...chosen };
    rows.push(["shown below", "robot " + view.selected]);
  }
  if (s.mode !== "setup") {
    rows.push(["tracking error", fmt(s.tracking_error_mm, 1, "mm")],
      ["wheels", s.wheel_rad_s ? s.wheel_rad_s.map((v) => v.toFixed(2)).join(" / ") + " rad/s" : "--"],
      ["pulses", s.pulses ? s.pulses.join(" / ") : "--"],
      ["latency", fmt(s.latency_ms, 1, "ms")], ["host time", fmt(s.host_ms, 2, "ms")]);
  }
  rows.push(["marker", s.found ? "found" : (s.reason || "not found"), !s.found]);
  if (s.link) {
    const l = s.link;
    rows.push(["link", s.connected ? "connected" : "DOWN", !s.connected],
      ["sent / acked", l.frames_sent + " / " + l.frames_acked],
      ["lost / late", l.frames_lost + " / " + l.frames_late, l.frames_lost > 0],
      ["check failures", l.check_failures, l.check_failures > 0],
      ["reconnects", l.reconnects, l.reconnects > 0],
      ["robot resets", l.robot_resets, l.robot_resets > 0]);
  }
  for (const [key, label, digits, unit] of [["sharpness", "sharpness", 0, ""],
      ["brightness", "brightness (0-255)", 0, ""], ["saturated_pct", "saturated pixels", 2, "%"],
      ["frame_interval_ms", "frame interval", 1, "ms"]]) {
    if (key in s) rows.push([label, fmt(s[key], digits, unit)]);
  }
  rows.push(["view: frames dropped", s.frames_dropped_by_view + " of " + s.frames_published]);
  setRows($("figures"), rows);
  const events = $("events"), list = s.events || [];
  if (list.join("\n") !== shown.events) {
    shown.events = list.join("\n");
    events.replaceChildren(...list.map((e) => {
      const li = document.createElement("li"); li.textContent = e; return li;
    }));
    events.scrollTop = events.scrollHeight;
  }
  if (s.summary && !shown.summary) {
    shown.summary = true;
    $("summary-title").hidden = false; $("summary").hidden = false;
    $("summary").textContent = JSON.stringify(s.summary, null, 1);
  }
  setText($("clock"), s.t !== null ? "t " + s.t.toFixed(1) + " s" : "");
}

// The figures change a few cells at a time: only those are written, so the page is laid
// out again only where text changed.
const shown = { events: null, summary: false };

function setText(element, text) {
  if (element.textContent !== text) element.textContent = text;
}

function setRows(table, rows) {
  while (table.rows.length > rows.length) table.deleteRow(-1);
  while (table.rows.length < rows.length) { const tr = table.insertRow(); tr.insertCell(); tr.insertCell(); }
  rows.forEach(([k, v, bad], i) => {
    const [a, b] = table.rows[i].cells;
    setText(a, k); setText(b, String(v));
    const cls = bad ? "bad" : "";
    if (b.className !== cls) b.className = cls;
  });
}

function replayState() {
  // A replay's figures are those of the point at the slider (of each robot in a group).
  const all = visiblePoints(), pts = ofRobot(all, view.selected), p = pts[pts.length - 1] || {};
  const robots = !group() ? undefined : view.robots.map((k) => {
    const mine = ofRobot(all, k), q = mine[mine.length - 1] || {};
    return { robot: k, tracking_error_mm: q.error_mm ?? null, found: q.found,
             reason: q.reason, intervened: !!q.intervened,
             interventions: mine.filter((x) => x.intervened).length };
  });
  return { ...view.state, robots, frame: p.frame ?? null, t: p.t ?? null,
           tracking_error_mm: p.error_mm ?? null, wheel_rad_s: p.wheel_rad_s || null,
           pulses: p.pulses || null, latency_ms: p.latency_ms ?? null, host_ms: p.host_ms ?? null,
           found: p.found, reason: p.reason };
}

// ---- the image and its overlays ------------------------------------------------------

function visiblePoints() {
  if (view.now === null) return [];
  return view.points.filter((p) => p.t <= view.now && p.t > view.now - WINDOW_S);
}

function drawImage() {
  const canvas = $("image"), ctx = canvas.getContext("2d");
  const scene = view.scene;
  const pts = visiblePoints();
  const hasImage = view.image && scene && scene.size;
  if (hasImage) {
    // The canvas has the JPEG's own pixels (at most 640 wide) and the page scales it to
    // IMAGE_CSS_PX: the browser draws and composites no more pixels than it was sent.
    const img = view.image;
    if (canvas.width !== img.width || canvas.height !== img.height) {
      canvas.width = img.width; canvas.height = img.height;
    }
    const k = img.width / scene.size[0];           // canvas px per camera px
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.drawImage(img, 0, 0);
    ctx.setTransform(k, 0, 0, k, 0, 0);
    drawPixelOverlays(ctx, scene, pts, img.width / IMAGE_CSS_PX / k);
    canvas.dataset.frame = view.imageFrame;
  } else {
    drawFloorMap(ctx, canvas, scene, pts);
  }
}

function polyline(ctx, pts, color, width) {
  if (pts.length < 2) return;
  ctx.strokeStyle = color; ctx.lineWidth = width; ctx.beginPath();
  let pen = false;
  for (const p of pts) {
    if (!p) { pen = false; continue; }
    if (pen) ctx.lineTo(p[0], p[1]); else ctx.moveTo(p[0], p[1]);
    pen = true;
  }
  ctx.stroke();
}

function drawPixelOverlays(ctx, scene, pts, px) {
  // Drawn in camera px; `px` camera px make one px on the screen (widths are screen px).
  for (const line of scene.grid || []) polyline(ctx, line, "rgba(102,204,255,0.45)", 1.4 * px);
  polyline(ctx, scene.arena || [], "rgba(102,204,255,0.95)", 2 * px);
  drawPaths(ctx, pts, (p, name) => p[name + "_px"], px);
  for (const o of view.replay ? [] : view.overlay || []) {
    const color = group() ? robotColor(o.robot) : "#ff00ff";
    if (o.window) {
      const [u0, v0, u1, v1] = o.window;
      ctx.strokeStyle = group() ? color : "#e0e000"; ctx.lineWidth = 1.5 * px;
      ctx.setLineDash([4 * px, 3 * px]);
      ctx.strokeRect(u0, v0, u1 - u0, v1 - v0); ctx.setLineDash([]);
    }
    if (o.marker) {
      const [u, v] = o.marker;
      ctx.strokeStyle = color; ctx.lineWidth = 2 * px;
      ctx.beginPath(); ctx.arc(u, v, 6, 0, 2 * Math.PI); ctx.stroke();
      if (o.heading) { ctx.beginPath(); ctx.moveTo(u, v); ctx.lineTo(o.heading[0], o.heading[1]); ctx.stroke(); }
      if (group()) robotLabel(ctx, o.robot, [u, v], o.intervened, px);
    }
  }
  if (view.replay) {
    for (const k of view.robots) {
      const mine = ofRobot(pts, k), last = mine[mine.length - 1];
      if (!last || !last.measured_px) continue;
      ctx.fillStyle = group() ? robotColor(k) : COLORS.measured; ctx.beginPath();
      ctx.arc(last.measured_px[0], last.measured_px[1], 4, 0, 2 * Math.PI); ctx.fill();
      if (group()) robotLabel(ctx, k, last.measured_px, last.intervened, px);
    }
  }
}

// Every robot's paths, `at(point, name)` giving a point's position on the canvas. One robot:
// reference, estimate, measured and truth in their own colours. A group: each robot in its
// colour, the reference dashed, where it was (truth, else measured) solid, and a red dot
// wherever the safety layer changed its input.
function drawPaths(ctx, pts, at, px) {
  if (!group()) {
    for (const name of ["truth", "reference", "estimate", "measured"]) {
      polyline(ctx, pts.map((p) => at(p, name)), COLORS[name], 2 * px);
    }
    return;
  }
  for (const k of view.robots) {
    const mine = ofRobot(pts, k), color = robotColor(k);
    const where = mine.some((p) => p.truth) ? "truth" : "measured";
    ctx.setLineDash([5 * px, 4 * px]);
    polyline(ctx, mine.map((p) => at(p, "reference")), color, 1.5 * px);
    ctx.setLineDash([]);
    polyline(ctx, mine.map((p) => at(p, where)), color, 2.5 * px);
    ctx.fillStyle = INTERVENED;
    for (const p of mine) {
      const q = p.intervened && at(p, where);
      if (q) { ctx.beginPath(); ctx.arc(q[0], q[1], 2.5 * px, 0, 2 * Math.PI); ctx.fill(); }
    }
  }
}

function robotLabel(ctx, k, at, intervened, px) {
  if (intervened) {
    ctx.strokeStyle = INTERVENED; ctx.lineWidth = 3 * px;
    ctx.beginPath(); ctx.arc(at[0], at[1], 11 * px, 0, 2 * Math.PI); ctx.stroke();
  }
  ctx.fillStyle = robotColor(k); ctx.font = "bold " + Math.round(13 * px) + "px sans-serif";
  ctx.fillText(String(k), at[0] + 9 * px, at[1] - 9 * px);
}

function drawFloorMap(ctx, canvas, scene, pts) {
  // No image (a replay without stored video): the paths on the floor, metres, y up.
  ctx.setTransform(1, 0, 0, 1, 0, 0);
  ctx.fillStyle = "#fff"; ctx.fillRect(0, 0, canvas.width, canvas.height);
  let box = scene && scene.arena_m;
  if (!box) {
    const xy = pts.flatMap((p) => [p.reference, p.measured, p.estimate]).filter(Boolean);
    if (!xy.length) return;
    box = [Math.min(...xy.map((q) => q[0])), Math.max(...xy.map((q) => q[0])),
           Math.min(...xy.map((q) => q[1])), Math.max(...xy.map((q) => q[1]))];
  }
  const [x0, x1, y0, y1] = box, pad = 20;
  const s = Math.min((canvas.width - 2 * pad) / (x1 - x0 || 1), (canvas.height - 2 * pad) / (y1 - y0 || 1));
  const map = (q) => q && [pad + (q[0] - x0) * s, canvas.height - pad - (q[1] - y0) * s];
  ctx.strokeStyle = "#dde"; ctx.lineWidth = 1;
  for (let x = Math.ceil(x0 * 10) / 10; x <= x1 + 1e-9; x += 0.1) polyline(ctx, [map([x, y0]), map([x, y1])], "#dde", 1);
  for (let y = Math.ceil(y0 * 10) / 10; y <= y1 + 1e-9; y += 0.1) polyline(ctx, [map([x0, y]), map([x1, y])], "#dde", 1);
  polyline(ctx, [map([x0, y0]), map([x1, y0]), map([x1, y1]), map([x0, y1]), map([x0, y0])], "#669", 2);
  drawPaths(ctx, pts, (p, name) => map(p[name]), 1);
  if (group()) {
    for (const k of view.robots) {
      const mine = ofRobot(pts, k), last = mine[mine.length - 1];
      const q = last && map(last.truth || last.measured);
      if (q) robotLabel(ctx, k, q, last.intervened, 1);
    }
  }
  ctx.fillStyle = "#444"; ctx.font = "12px sans-serif";
  ctx.fillText("floor (m), 10 cm grid; no stored video", pad, 14);
}

// ---- plots --------------------------------------------------------------------------

function plot(id, pts, series, minSpan) {
  const canvas = $(id), ctx = canvas.getContext("2d");
  const W = canvas.width, H = canvas.height, L = 44, R = 8, T = 8, B = 18;
  ctx.setTransform(1, 0, 0, 1, 0, 0);
  ctx.fillStyle = "#fff"; ctx.fillRect(0, 0, W, H);
  const t1 = view.now === null ? 0 : view.now, t0 = t1 - WINDOW_S;
  // A series may bring its own points (`s.pts`: one robot's of a group), else `pts`.
  let lo = Infinity, hi = -Infinity, n = 0;
  for (const s of series) for (const p of s.pts || pts) {
    const v = s.get(p);
    if (v !== null && v !== undefined && isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); n++; }
  }
  canvas.dataset.points = n;
  if (!n) { lo = 0; hi = minSpan; }
  if (hi - lo < minSpan) { const m = (hi + lo) / 2; lo = m - minSpan / 2; hi = m + minSpan / 2; }
  const x = (t) => L + (t - t0) / WINDOW_S * (W - L - R);
  const y = (v) => T + (hi - v) / (hi - lo) * (H - T - B);
  ctx.strokeStyle = "#ccc"; ctx.lineWidth = 1; ctx.strokeRect(L, T, W - L - R, H - T - B);
  ctx.fillStyle = "#555"; ctx.font = "11px sans-serif";
  ctx.fillText(hi.toPrecision(3), 2, T + 9); ctx.fillText(lo.toPrecision(3), 2, H - B);
  ctx.fillText("-30 s", L, H - 4); ctx.fillText("now", W - R - 20, H - 4);
  for (const s of series) {
    ctx.strokeStyle = s.color; ctx.lineWidth = 1; ctx.beginPath();   // hairlines: cheapest
    let pen = false;
    for (const p of s.pts || pts) {
      const v = s.get(p);
      if (v === null || v === undefined || !isFinite(v)) { pen = false; continue; }
      if (pen) ctx.lineTo(x(p.t), y(v)); else ctx.moveTo(x(p.t), y(v));
      pen = true;
    }
    ctx.stroke();
  }
}

function drawPlots() {
  const all = visiblePoints(), pts = group() ? ofRobot(all, view.selected) : all;
  const pick = (key, i) => (p) => (p[key] ? p[key][i] : null);
  if (group()) {
    plot("plot-error", all, view.robots.map((k) => ({
      pts: ofRobot(all, k), get: (p) => p.error_mm, color: robotColor(k) })), 5);
  } else plot("plot-error", pts, [{ get: (p) => p.error_mm, color: "#222" }], 5);
  plot("plot-wheels", pts, [{ get: pick("wheel_rad_s", 0), color: COLORS.left },
                            { get: pick("wheel_rad_s", 1), color: COLORS.right }], 1);
  plot("plot-pulses", pts, [{ get: pick("pulses", 0), color: COLORS.left },
                            { get: pick("pulses", 1), color: COLORS.right }], 20);
  plot("plot-latency", pts, [{ get: (p) => p.latency_ms, color: "#8c564b" }], 20);
}

// ---- replay -------------------------------------------------------------------------

let lastTick = null, lastPlot = -Infinity, frameRequested = false, plotTimer = null;

function replayFrame() {
  const tl = view.replay;
  if (!tl || !tl.video) return;
  const pts = visiblePoints();
  const p = pts[pts.length - 1];
  if (!p || p.frame === view.imageFrame || decoding) return;
  showJpeg(fetch("/api/frame.jpg?frame=" + p.frame).then((r) => r.blob()), p.frame, null);
}

// Nothing is drawn unless something changed: each change asks for one animation frame
// (coalescing all messages since the last), and the plots and figures wait for their period.
function schedule() {
  if (!frameRequested && !document.hidden) { frameRequested = true; requestAnimationFrame(tick); }
}

function tick(ts) {
  frameRequested = false;
  if (view.replay && view.playing) {
    if (lastTick !== null) {
      view.now = Math.min(view.replay.t1, view.now + (ts - lastTick) / 1000);
      $("slider").value = view.now;
      if (view.now >= view.replay.t1) togglePlay(false);
    }
    lastTick = ts;
    view.plotsDirty = view.stateDirty = true;
    schedule();
  }
  if (view.replay) {
    replayFrame();
    $("replay-time").textContent = (view.now - view.replay.t0).toFixed(2) + " / " +
      (view.replay.t1 - view.replay.t0).toFixed(1) + " s";
  }
  const slow = view.plotsDirty || view.stateDirty || (view.dirty && !view.image);
  if (view.dirty && view.image) { view.dirty = false; drawImage(); }
  if (!slow) return;
  const wait = PLOT_PERIOD_MS - (ts - lastPlot);
  const final = view.state && view.state.state === "stopped";
  if (wait > 0 && !final) {
    if (plotTimer === null) plotTimer = setTimeout(() => { plotTimer = null; schedule(); }, wait);
    return;
  }
  lastPlot = ts;
  if (!view.image) { view.dirty = false; drawImage(); }
  if (view.plotsDirty) { view.plotsDirty = false; drawPlots(); }
  if (view.state && view.stateDirty) {
    view.stateDirty = false;
    showState(view.replay ? replayState() : view.state);
  }
}

function togglePlay(on) {
  view.playing = on;
  lastTick = null;
  $("play").textContent = on ? "Pause" : "Play";
  schedule();
}

// ---- wiring -------------------------------------------------------------------------

// The button stays disabled while the request is out; a refusal or an unreachable server
// is said in the events list, and the button comes back so the user can try again.
$("stop").addEventListener("click", async () => {
  const button = $("stop");
  button.disabled = true;
  let failure = null;
  try {
    const r = await fetch("/api/stop", { method: "POST" });
    if (!r.ok) {
      const body = await r.json().catch(() => ({}));
      failure = body.error || ("HTTP " + r.status);
    }
  } catch (e) {
    failure = "the server did not answer (" + e.message + ")";
  }
  if (failure !== null) {
    setText($("stop-error"), "Stop failed: " + failure +
      "; press Stop again, or Ctrl-C in the terminal");
    button.disabled = false;
  }
  $("stop-error").hidden = failure === null;
});
$("slider").addEventListener("input", (e) => {
  view.now = Number(e.target.value);
  view.dirty = view.plotsDirty = view.stateDirty = true;
  schedule();
});
$("play").addEventListener("click", () => togglePlay(!view.playing));
$("robot").addEventListener("change", (e) => {
  view.selected = Number(e.target.value);
  view.dirty = view.plotsDirty = view.stateDirty = true;
  schedule();
});

// A hidden tab draws nothing and closes its stream, so the server stops encoding for it.
let events = null;

function connect() {
  events = new EventSource("/api/events");
  events.onopen = () => { view.fresh = true; };   // on every (re)connection
  events.onmessage = (e) => onMessage(JSON.parse(e.data));
  events.onerror = () => {
    if (!view.state || view.state.state !== "stopped") {
      $("state").textContent = "disconnected"; $("state").className = "pill";
    }
  };
}

document.addEventListener("visibilitychange", () => {
  if (document.hidden && events) { events.close(); events = null; }
  else if (!document.hidden) {
    if (!events && !(view.state && view.state.state === "stopped")) connect();
    view.dirty = view.plotsDirty = view.stateDirty = true;
    schedule();
  }
});
if (!document.hidden) connect();

// The live view: draws the snapshots the server pushes over /ws on two canvases and keeps
// one badge per robot. Trails and the last minute of errors are kept here, in the page.
// window.swarmView exposes the latest state for tests and the browser console.
"use strict";

const FOOTPRINT_M = 0.105;
const TRAIL_S = 30;
const ERROR_WINDOW_S = 60;
const COLOURS = ["#4fc3f7", "#ffb74d", "#81c784", "#e57373", "#ba68c8", "#fff176", "#4db6ac",
  "#f06292", "#a1887f", "#90a4ae", "#dce775", "#7986cb"];

const view = {
  connected: false, snapshots: 0, frames: 0, fps: 0, lastSnapshotAt: 0,
  arena: null, robots: {}, formation: null, edges: [], swarm: "",
};
window.swarmView = view;
const trails = new Map();   // name -> [[t, x, y], ...]
const errors = new Map();   // name -> [[t, e], ...]
const colourOf = new Map();
let latest = null;
let dirty = false;

function colour(name) {
  if (!colourOf.has(name)) colourOf.set(name, COLOURS[colourOf.size % COLOURS.length]);
  return colourOf.get(name);
}

function connect() {
  const ws = new WebSocket(`ws://${location.host}/ws`);
  ws.onopen = () => { view.connected = true; setLink(true); };
  ws.onclose = () => {
    view.connected = false; setLink(false);
    setTimeout(connect, 1000);  // the server restarted or the link dropped: try again
  };
  ws.onmessage = (ev) => {
    const msg = JSON.parse(ev.data);
    if (msg.type === "hello") {
      view.arena = msg.arena; view.swarm = msg.swarm;
      document.getElementById("swarm").textContent = msg.swarm;
    } else if (msg.type === "snapshot") {
      ingest(msg);
    }
  };
}

function setLink(up) {
  const el = document.getElementById("link");
  el.textContent = up ? "live" : "view server unreachable, retrying";
  el.className = up ? "up" : "down";
}

function ingest(s) {
  latest = s;
  view.snapshots += 1;
  view.lastSnapshotAt = performance.now();
  view.formation = s.formation;
  view.edges = s.edges;
  view.busAge = s.bus_age_s;
  const robots = {};
  for (const r of s.robots) {
    robots[r.name] = r;
    if (r.x !== null) {
      const trail = trails.get(r.name) || [];
      const last = trail[trail.length - 1];
      if (!last || Math.hypot(last[1] - r.x, last[2] - r.y) > 0.005) trail.push([s.t, r.x, r.y]);
      while (trail.length && trail[0][0] < s.t - TRAIL_S) trail.shift();
      trails.set(r.name, trail);
    }
    if (r.error !== null) {
      const hist = errors.get(r.name) || [];
      hist.push([s.t, r.error]);
      while (hist.length && hist[0][0] < s.t - ERROR_WINDOW_S) hist.shift();
      errors.set(r.name, hist);
    }
  }
  view.robots = robots;
  const bus = document.getElementById("bus");
  const quiet = s.bus_age_s === null || s.bus_age_s > 1.0;
  bus.textContent = s.bus_age_s === null ? "bus: nothing received yet"
    : quiet ? `bus: quiet for ${s.bus_age_s.toFixed(1)} s` : "bus: live";
  bus.className = quiet ? "quiet" : "";
  document.getElementById("formation").textContent =
    s.formation_name ? `formation ${s.formation_name}${s.leader_alive ? "" : " (leader gone)"}` : "";
  updateBadges(s);
  dirty = true;
}

function updateBadges(s) {
  const box = document.getElementById("badges");
  for (const r of s.robots) {
    let el = box.querySelector(`[data-robot="${r.name}"]`);
    if (!el) {
      el = document.createElement("div");
      el.className = "badge";
      el.dataset.robot = r.name;
      el.style.setProperty("--c", colour(r.name));
      el.innerHTML = `<div class="name"></div><div class="row state"></div><div class="row info"></div>`;
      box.appendChild(el);
    }
    const stale = r.pose_age_ms === null || r.pose_age_ms > 500;
    el.classList.toggle("dead", !r.alive);
    el.classList.toggle("stale", r.alive && stale);
    el.dataset.alive = String(r.alive);
    el.dataset.mode = r.mode;
    el.querySelector(".name").textContent = r.name + (r.informed ? " ★" : "");
    const state = r.alive ? `alive · ${r.mode || "?"}` : "NOT ALIVE";
    const reason = r.stop_reason ? ` · <span class="reason">${r.stop_reason}</span>` : "";
    el.querySelector(".state").innerHTML = state + reason;
    const parts = [];
    parts.push(r.pose_age_ms === null ? "no pose" : `pose ${r.pose_age_ms.toFixed(0)} ms`);
    if (r.error !== null) parts.push(`error ${(r.error * 1000).toFixed(0)} mm`);
    for (const [k, v] of Object.entries(r.battery || {})) {
      parts.push(k.includes("percent") ? `battery ${v.toFixed(0)} %` : `battery ${v.toFixed(2)} V`);
    }
    el.querySelector(".info").textContent = parts.join(" · ");
  }
}

function bounds() {
  const a = view.arena;
  if (a) return { x0: a.x_min, x1: a.x_max, y0: a.y_min, y1: a.y_max };
  let x0 = -1, x1 = 1, y0 = -1, y1 = 1;
  for (const r of Object.values(view.robots)) {
    for (const p of [[r.x, r.y], r.target || [null, null]]) {
      if (p[0] === null) continue;
      x0 = Math.min(x0, p[0]); x1 = Math.max(x1, p[0]);
      y0 = Math.min(y0, p[1]); y1 = Math.max(y1, p[1]);
    }
  }
  return { x0: x0 - 0.4, x1: x1 + 0.4, y0: y0 - 0.4, y1: y1 + 0.4 };
}

function drawArena() {
  const c = document.getElementById("arena");
  const g = c.getContext("2d");
  g.clearRect(0, 0, c.width, c.height);
  const b = bounds();
  const scale = Math.min(c.width / (b.x1 - b.x0), c.height / (b.y1 - b.y0));
  const ox = (c.width - scale * (b.x1 - b.x0)) / 2, oy = (c.height - scale * (b.y1 - b.y0)) / 2;
  const X = (x) => ox + (x - b.x0) * scale;
  const Y = (y) => c.height - oy - (y - b.y0) * scale;
  // 0.5 m grid
  g.strokeStyle = "#2a3038"; g.lineWidth = 1;
  for (let x = Math.ceil(b.x0 * 2) / 2; x <= b.x1; x += 0.5) { g.beginPath(); g.moveTo(X(x), Y(b.y0)); g.lineTo(X(x), Y(b.y1)); g.stroke(); }
  for (let y = Math.ceil(b.y0 * 2) / 2; y <= b.y1; y += 0.5) { g.beginPath(); g.moveTo(X(b.x0), Y(y)); g.lineTo(X(b.x1), Y(y)); g.stroke(); }
  const a = view.arena;
  if (a) {
    g.strokeStyle = "#8899aa"; g.lineWidth = 2;
    g.strokeRect(X(a.x_min), Y(a.y_max), (a.x_max - a.x_min) * scale, (a.y_max - a.y_min) * scale);
    g.fillStyle = "#3a3f47";
    for (const o of a.circles) { g.beginPath(); g.arc(X(o.center[0]), Y(o.center[1]), o.radius * scale, 0, 2 * Math.PI); g.fill(); }
    for (const poly of a.polygons) {
      g.beginPath(); poly.forEach((p, i) => (i ? g.lineTo(X(p[0]), Y(p[1])) : g.moveTo(X(p[0]), Y(p[1])))); g.closePath(); g.fill();
    }
  }
  const robots = view.robots;
  // graph edges
  g.strokeStyle = "rgba(180,180,200,0.35)"; g.lineWidth = 1.5; g.setLineDash([4, 4]);
  for (const [i, j] of view.edges) {
    const p = robots[i], q = robots[j];
    if (!p || !q || p.x === null || q.x === null) continue;
    g.beginPath(); g.moveTo(X(p.x), Y(p.y)); g.lineTo(X(q.x), Y(q.y)); g.stroke();
  }
  g.setLineDash([]);
  // formation frame
  const f = view.formation;
  if (f) {
    const len = 0.3 * Math.max(f.scale, 0.3);
    g.lineWidth = 2;
    g.strokeStyle = "#ef5350"; g.beginPath(); g.moveTo(X(f.x), Y(f.y));
    g.lineTo(X(f.x + len * Math.cos(f.theta)), Y(f.y + len * Math.sin(f.theta))); g.stroke();
    g.strokeStyle = "#66bb6a"; g.beginPath(); g.moveTo(X(f.x), Y(f.y));
    g.lineTo(X(f.x - len * Math.sin(f.theta)), Y(f.y + len * Math.cos(f.theta))); g.stroke();
  }
  for (const [name, r] of Object.entries(robots)) {
    const col = r.alive ? colour(name) : "#777";
    const trail = trails.get(name) || [];
    if (trail.length > 1) {
      g.strokeStyle = col; g.globalAlpha = 0.45; g.lineWidth = 1.5; g.beginPath();
      trail.forEach((p, k) => (k ? g.lineTo(X(p[1]), Y(p[2])) : g.moveTo(X(p[1]), Y(p[2]))));
      g.stroke(); g.globalAlpha = 1;
    }
    if (r.target) {
      const tx = X(r.target[0]), ty = Y(r.target[1]);
      g.strokeStyle = col; g.lineWidth = 2;
      g.beginPath(); g.moveTo(tx - 6, ty - 6); g.lineTo(tx + 6, ty + 6); g.moveTo(tx + 6, ty - 6); g.lineTo(tx - 6, ty + 6); g.stroke();
    }
    if (r.x === null) continue;
    const px = X(r.x), py = Y(r.y), rad = FOOTPRINT_M * scale;
    g.fillStyle = col; g.globalAlpha = r.alive ? 0.8 : 0.35;
    g.beginPath(); g.arc(px, py, rad, 0, 2 * Math.PI); g.fill(); g.globalAlpha = 1;
    g.strokeStyle = r.alive ? "#fff" : "#ff5252"; g.lineWidth = r.alive ? 1 : 2.5;
    g.beginPath(); g.arc(px, py, rad, 0, 2 * Math.PI); g.stroke();
    g.strokeStyle = "#111"; g.lineWidth = 3; g.beginPath(); g.moveTo(px, py);
    g.lineTo(px + rad * 1.2 * Math.cos(r.yaw), py - rad * 1.2 * Math.sin(r.yaw)); g.stroke();
    g.fillStyle = "#eee"; g.font = "12px system-ui"; g.fillText(name, px + rad + 3, py - rad);
  }
}

function drawErrors() {
  const c = document.getElementById("errors");
  const g = c.getContext("2d");
  g.clearRect(0, 0, c.width, c.height);
  if (!latest) return;
  const t1 = latest.t, t0 = t1 - ERROR_WINDOW_S;
  let top = 0.05;
  for (const h of errors.values()) for (const [, e] of h) top = Math.max(top, e);
  const L = 44, R = 8, T = 8, B = 20, w = c.width - L - R, h = c.height - T - B;
  const X = (t) => L + ((t - t0) / ERROR_WINDOW_S) * w;
  const Y = (e) => T + h - (e / top) * h;
  g.strokeStyle = "#444"; g.strokeRect(L, T, w, h);
  g.fillStyle = "#99a"; g.font = "11px system-ui";
  g.fillText(`${(top * 1000).toFixed(0)} mm`, 2, T + 10); g.fillText("0", L - 12, T + h);
  g.fillText("error, last 60 s", L + 6, T + 12);
  g.strokeStyle = "#666"; g.setLineDash([3, 3]); g.beginPath(); g.moveTo(L, Y(0.05)); g.lineTo(L + w, Y(0.05)); g.stroke(); g.setLineDash([]);
  for (const [name, hist] of errors) {
    if (hist.length < 2) continue;
    g.strokeStyle = colour(name); g.lineWidth = 1.4; g.beginPath();
    hist.forEach(([t, e], k) => (k ? g.lineTo(X(t), Y(e)) : g.moveTo(X(t), Y(e))));
    g.stroke();
  }
}

let fpsCount = 0, fpsSince = performance.now();
function frame() {
  if (dirty) {
    drawArena(); drawErrors(); dirty = false;
    view.frames += 1; fpsCount += 1;
  }
  const now = performance.now();
  if (now - fpsSince >= 1000) {
    view.fps = (fpsCount * 1000) / (now - fpsSince);
    document.getElementById("fps").textContent = `${view.fps.toFixed(0)} fps`;
    fpsCount = 0; fpsSince = now;
  }
  requestAnimationFrame(frame);
}

connect();
requestAnimationFrame(frame);

// meshslam console UI: plain JavaScript, no build step. Live updates arrive as
// Server-Sent Events carrying only what changed (see console/src/state.rs).
"use strict";

const S = {
  robots: new Map(),      // id -> robot view
  traj: new Map(),        // id -> [[x, y], ...]
  links: new Map(),       // "a|b" -> link view
  relays: new Map(),
  oois: new Map(),
  marks: new Map(),       // id -> mark view
  mapImage: null,         // global map geometry (resolution, tile list)
  tiles: new Map(),       // "tx,ty" -> the tile's decoded PNG image
  alerts: [],
  scans: new Map(),       // id -> latest scan points, robot frame
  constraints: null,      // the master's inter-robot constraints (merge review)
  coverage: null,
  partitions: [],         // the mesh's connected parts (node names), from reported links
  placements: {},         // robot id -> global_from_local [x, y, θ] (the master's summary)
  master: null,
  map: null,
  session: { logged_in: false, csrf_token: null, read_only_view: false },
  selected: null,
  view: { scale: 30, cx: 0, cy: 0 }, // pixels per metre; map point at the canvas centre
  nowNs: 0,
};

const $ = (id) => document.getElementById(id);

async function api(path, body) {
  const opts = { method: body === undefined ? "GET" : "POST", credentials: "same-origin", headers: {} };
  if (body !== undefined) {
    opts.headers["Content-Type"] = "application/json";
    if (S.session.csrf_token) opts.headers["X-CSRF-Token"] = S.session.csrf_token;
    opts.body = JSON.stringify(body);
  }
  const r = await fetch(path, opts);
  let data = null;
  try { data = await r.json(); } catch (_) { /* empty body */ }
  return { ok: r.ok, status: r.status, data };
}

async function refreshSession() {
  const r = await api("/api/session");
  if (r.ok) S.session = r.data;
  $("login-panel").hidden = S.session.logged_in;
  $("who").textContent = S.session.logged_in ? `operator: ${S.session.operator}` : "not logged in";
  $("replay-banner").hidden = !S.session.replay_of;
  $("replay-file").textContent = S.session.replay_of || "";
  const canCommand = S.session.logged_in && !S.session.replay_of;
  document.querySelectorAll("#control button, #estop-all").forEach((b) => { b.disabled = !canCommand; });
  if (S.session.logged_in || S.session.read_only_view) connectEvents();
}

$("login-form").addEventListener("submit", async (e) => {
  e.preventDefault();
  const r = await api("/api/login", { operator: $("login-operator").value, password: $("login-password").value });
  $("login-password").value = "";
  if (!r.ok) { $("login-error").textContent = (r.data && r.data.error) || `login failed (${r.status})`; return; }
  $("login-error").textContent = "";
  await refreshSession();
});

let events = null;
function connectEvents() {
  if (events) return;
  events = new EventSource("/api/events");
  events.addEventListener("delta", (e) => { apply(JSON.parse(e.data)); $("conn").textContent = "live"; $("conn").className = "good"; });
  events.onerror = () => { $("conn").textContent = "reconnecting…"; $("conn").className = "bad"; };
}

function apply(d) {
  if (d.full) {
    S.robots.clear(); S.traj.clear(); S.links.clear(); S.relays.clear(); S.oois.clear(); S.alerts = [];
    S.marks.clear(); S.tiles.clear(); S.mapImage = null; S.scans.clear(); S.constraints = null; S.coverage = null; S.partitions = []; S.placements = {};
  }
  for (const [id, pts] of Object.entries(d.scans)) S.scans.set(Number(id), pts);
  if (d.constraints) S.constraints = d.constraints;
  if (d.coverage) S.coverage = d.coverage;
  if (d.partitions) S.partitions = d.partitions;
  if (d.placements) S.placements = d.placements;
  if (d.map_image) {
    if (S.mapImage && S.mapImage.resolution_m !== d.map_image.resolution_m) S.tiles.clear();
    S.mapImage = d.map_image;
    const keep = new Set(d.map_image.tiles.map(([tx, ty]) => `${tx},${ty}`));
    for (const k of [...S.tiles.keys()]) if (!keep.has(k)) S.tiles.delete(k);
  }
  for (const t of d.tiles) S.tiles.set(`${t.tx},${t.ty}`, tileImage(t.png_b64));
  for (const m of d.marks) { if (m.removed) S.marks.delete(m.id); else S.marks.set(m.id, m); }
  S.nowNs = d.now_ns;
  S.master = d.master;
  if (d.map) S.map = d.map;
  for (const r of d.robots) S.robots.set(r.id, r);
  // Pose-only updates: the robot was heard when the console sent this event.
  for (const [id, p] of Object.entries(d.poses)) {
    const r = S.robots.get(Number(id));
    if (r) { r.pose = p; r.last_seen_ns = d.now_ns; }
  }
  for (const [id, [from, pts]] of Object.entries(d.trajectories)) {
    const t = from === 0 ? [] : (S.traj.get(Number(id)) || []).slice(0, from);
    S.traj.set(Number(id), t.concat(pts));
  }
  for (const l of d.links) S.links.set(`${l.a}|${l.b}`, l);
  for (const r of d.relays) S.relays.set(r.id, r);
  for (const o of d.oois) S.oois.set(`${o.robot}/${o.id}`, o);
  S.alerts = S.alerts.concat(d.alerts).slice(-200);
  if (S.selected === null && S.robots.size > 0) S.selected = Math.min(...S.robots.keys());
  renderTables();
  draw();
}

// One tile: a 2-bit indexed PNG from the console (free dark, occupied light, unknown
// transparent, top row first), decoded by the browser; the map is redrawn once it is.
function tileImage(b64) {
  const img = new Image();
  img.onload = () => { renderTables(); draw(); };
  img.src = "data:image/png;base64," + b64;
  return img;
}

// Sets an element's markup only when it changed: a table rebuilt on every update would
// replace a button between the press and the release of a click (and lose the click).
const shownHtml = new WeakMap();
function setHtml(el, html) { if (shownHtml.get(el) !== html) { el.innerHTML = html; shownHtml.set(el, html); } }

function ago(ns) { return ns ? `${Math.max(0, (S.nowNs - ns) / 1e9).toFixed(1)} s` : "–"; }
function esc(s) { return String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c])); }

function renderTables() {
  $("map-version").textContent = S.map ? `v${S.map.version} ${S.map.digest_hex.slice(0, 12)}…` : "no global map yet";
  $("master").textContent = S.master === null ? "none" : `robot ${S.master}`;
  const rows = [...S.robots.values()].sort((a, b) => a.id - b.id).map((r) =>
    `<tr data-robot="${r.id}" class="${r.id === S.selected ? "selected" : ""} ${r.lost ? "lost" : ""}">` +
    `<td>${r.id}${r.carries_relay ? " (relay)" : ""}</td><td>${esc(r.role || "?")}</td><td>${esc(r.mode || "?")}${r.goal_mark === null || r.goal_mark === undefined ? "" : " (mark " + r.goal_mark + ")"}</td>` +
    `<td>${r.battery_pct === null ? "?" : r.battery_pct.toFixed(0) + " %"}</td>` +
    `<td>${r.min_rssi_dbm === null ? "–" : r.min_rssi_dbm.toFixed(0) + " dBm"}</td><td>${r.lost ? "LOST " : ""}${ago(r.last_seen_ns)}</td></tr>`);
  $("robots").tBodies[0].innerHTML = rows.join("");
  $("selected").textContent = S.selected === null ? "(select a robot)" : `robot ${S.selected}`;
  $("links").tBodies[0].innerHTML = [...S.links.values()].map((l) =>
    `<tr><td>${esc(l.a)} – ${esc(l.b)}</td><td>${l.rssi_dbm.toFixed(0)} dBm</td><td>${(l.loss * 100).toFixed(0)} %</td>` +
    `<td class="${l.up ? "good" : "bad"}">${l.up ? "up" : "DOWN"}</td></tr>`).join("");
  const parts = S.partitions || [];
  $("partitions").textContent = parts.length === 0 ? "" : parts.length === 1 ? `mesh: one part (${parts[0].length} nodes)` : `MESH SPLIT into ${parts.length} parts: ${parts.map((p) => p.join(", ")).join(" | ")}`;
  $("partitions").className = parts.length > 1 ? "bad" : "good";
  renderTopology();
  $("relays").textContent = [...S.relays.values()].map((r) => `relay ${r.id}: ${r.alive ? "alive" : "gone"}, ${r.neighbours} neighbours`).join(" · ");
  $("oois").tBodies[0].innerHTML = [...S.oois.values()].map((o) =>
    `<tr><td>${o.robot}/${o.id}</td><td>${esc(o.kind)}</td><td>${esc(o.status)}</td><td>${o.x_m.toFixed(1)}, ${o.y_m.toFixed(1)}</td></tr>`).join("");
  renderMarkRobots();
  setHtml($("marks").tBodies[0], [...S.marks.values()].map((m) =>
    `<tr data-mark="${m.id}"><td>${m.id}</td><td>${esc(m.kind)}${m.label ? " " + esc(m.label) : ""}</td><td>${m.x_m.toFixed(1)}, ${m.y_m.toFixed(1)}</td>` +
    `<td class="mark-robot">${markRobotText(m)}</td>` +
    `<td><button data-remove-mark="${m.id}" ${S.session.logged_in && !S.session.replay_of ? "" : "disabled"}>remove</button></td></tr>`).join(""));
  $("map-stats").textContent = S.mapImage ? `global map v${S.mapImage.version}: ${[...S.tiles.values()].filter((i) => i.naturalWidth > 0).length}/${S.mapImage.tiles.length} tiles, ${S.mapImage.resolution_m} m/cell, ${S.mapImage.submap_count} sub-maps, ${S.mapImage.constraint_count} constraints` : "";
  renderCoverage();
  renderConstraints();
  $("alerts").innerHTML = S.alerts.slice().reverse().slice(0, 50).map((a) => `<li class="${a.kind}">${esc(a.text)}</li>`).join("");
}

// Who a mark is for (docs/console.md "Map marks"): a danger zone is for every robot; a
// goal for no robot goes to the one robot the master's task split hands it to (shown as
// "any → robot N"; two robots only in a split mesh, one per part); a home or dock for
// none is every robot's.
function markRobotText(m) {
  if (m.kind === "danger_zone") return "all";
  if (m.for_robot !== null) return `robot ${m.for_robot}`;
  if (m.kind !== "goal") return "any";
  const takers = m.taken_by || [];
  if (takers.length === 0) return "any (waiting for the task split)";
  return `any → robot ${takers.join(" and robot ")}${takers.length > 1 ? " (split mesh)" : ""}`;
}

// The marks form's "for" choice: "any robot" or a known robot. For a goal it follows the
// robot selected for commands until the operator picks one here; for a home or dock it
// starts at "any robot"; a danger zone is for every robot, so the choice is off.
let markRobotPicked = false;
$("mark-robot").addEventListener("change", () => { markRobotPicked = true; });
$("mark-kind").addEventListener("change", () => { markRobotPicked = false; renderMarkRobots(); });
function renderMarkRobots() {
  const sel = $("mark-robot"), kind = $("mark-kind").value;
  const ids = [...S.robots.keys()].sort((a, b) => a - b).map(String);
  let want = markRobotPicked ? sel.value : kind === "goal" && S.selected !== null ? String(S.selected) : "";
  setHtml(sel, '<option value="">any robot</option>' + ids.map((id) => `<option value="${id}">robot ${id}</option>`).join(""));
  if (!ids.includes(want)) want = "";
  if (sel.value !== want) sel.value = want;
  sel.disabled = kind === "danger_zone";
}

// A radio link's colour by RSSI: green strong, amber fair, red weak (map and topology).
function rssiColor(dbm) { return dbm > -70 ? "#3c3" : dbm > -85 ? "#db3" : "#d33"; }

// The mesh topology (#topology): every robot, relay, this console and every node a link
// names, on a circle (robots by id, then relays, then consoles, then the rest by name).
// A node is filled by its connected part (grey: in none; a lost robot hollow), a link
// coloured by RSSI and dashed when down. Redrawn when the drawing changes.
const NODE_RANK = { robot: 0, relay: 1, console: 2 };
function nodeKey(name) {
  const m = /^(robot|relay|console)-(\d+)$/.exec(name);
  return m ? [NODE_RANK[m[1]], Number(m[2]), name] : [3, 0, name];
}
function nodeLabel(name) {
  const m = /^(robot|relay|console)-(\d+)$/.exec(name);
  return m ? `${{ robot: "r", relay: "R", console: "C" }[m[1]]}${m[2]}` : name.slice(0, 6);
}
// Part k's colour: distinct hues (golden angle), the first blue.
const partColor = (k) => `hsl(${(200 + k * 137.5) % 360}, 70%, 60%)`;
function renderTopology() {
  const names = new Set();
  for (const id of S.robots.keys()) names.add(`robot-${id}`);
  for (const id of S.relays.keys()) names.add(`relay-${id}`);
  if (S.session.node) names.add(S.session.node);
  for (const l of S.links.values()) { names.add(l.a); names.add(l.b); }
  const part = new Map();
  (S.partitions || []).forEach((p, k) => p.forEach((n) => { part.set(n, k); names.add(n); }));
  const nodes = [...names].sort((x, y) => {
    const a = nodeKey(x), b = nodeKey(y);
    return a[0] - b[0] || a[1] - b[1] || (a[2] < b[2] ? -1 : a[2] > b[2] ? 1 : 0);
  });
  const cx = 160, cy = 110, radius = 85;
  const at = new Map(nodes.map((n, i) => {
    const t = -Math.PI / 2 + (2 * Math.PI * i) / nodes.length;
    return [n, [(cx + radius * Math.cos(t)).toFixed(1), (cy + radius * Math.sin(t)).toFixed(1)]];
  }));
  const lines = [...S.links.values()].map((l) => {
    const [x1, y1] = at.get(l.a), [x2, y2] = at.get(l.b);
    return `<line data-link="${esc(l.a)}|${esc(l.b)}" x1="${x1}" y1="${y1}" x2="${x2}" y2="${y2}" stroke="${rssiColor(l.rssi_dbm)}" stroke-width="2"` +
      `${l.up ? "" : ' stroke-dasharray="5 4"'}><title>${esc(l.a)} – ${esc(l.b)}: ${l.rssi_dbm.toFixed(0)} dBm${l.up ? "" : ", DOWN"}</title></line>`;
  });
  const circles = nodes.map((n) => {
    const [x, y] = at.get(n), k = part.get(n);
    const m = /^robot-(\d+)$/.exec(n), r = m && S.robots.get(Number(m[1]));
    const lost = Boolean(r && r.lost);
    const fill = lost ? "none" : k === undefined ? "#666" : partColor(k);
    return `<g class="node${lost ? " lost" : ""}" data-node="${esc(n)}" data-part="${k === undefined ? "none" : k}">` +
      `<title>${esc(n)}${lost ? " (LOST)" : ""}${k === undefined ? ", in no part" : `, part ${k + 1}`}</title>` +
      `<circle cx="${x}" cy="${y}" r="${m ? 12 : 9}" fill="${fill}" stroke="${lost ? "#888" : "#000"}" stroke-width="${lost ? 2 : 1}"/>` +
      `<text x="${x}" y="${(Number(y) + 3.5).toFixed(1)}">${esc(nodeLabel(n))}</text></g>`;
  });
  const empty = S.links.size === 0 ? '<text x="160" y="214">no radio links reported</text>' : "";
  setHtml($("topology"), lines.join("") + circles.join("") + empty);
}

function renderCoverage() {
  const c = S.coverage;
  if (!c) return;
  $("coverage-pct").textContent = c.coverage_pct === null ? "– (set ui.site_area_m2)" : `${c.coverage_pct.toFixed(1)} %`;
  $("coverage-area").textContent = `${c.free_area_m2.toFixed(1)} m²`;
  $("coverage-driven").textContent = `${c.driven_m.toFixed(1)} m`;
  $("coverage-kq").textContent = c.kq_m2_per_m === null ? "–" : `${c.kq_m2_per_m.toFixed(2)} m²/m`;
}

const STATUS_TEXT = { accepted: "accepted", rejected_by_operator: "rejected (operator)", outlier_consistency: "outlier (consistency)", outlier_graph: "outlier (graph)" };
function renderConstraints() {
  const l = S.constraints;
  if (!l) return;
  const canCommand = S.session.logged_in && !S.session.replay_of;
  $("constraints-version").textContent = `(map v${l.version} ${l.digest_hex.slice(0, 12)}…)`;
  const accepted = l.constraints.filter((c) => c.status === "accepted").length;
  $("constraints-summary").textContent = `${l.total} inter-robot constraints from master robot ${l.master}, ${accepted} accepted` +
    (l.total > l.constraints.length ? ` (${l.constraints.length} listed)` : "");
  setHtml($("constraints").tBodies[0], l.constraints.map((c) => {
    const action = c.status === "rejected_by_operator" ? "restore" : "reject";
    return `<tr data-constraint="${esc(c.id)}" class="c-${esc(c.status)}"><td>r${c.a[0]}/${c.a[1]} – r${c.b[0]}/${c.b[1]}</td>` +
      `<td>${c.a_from_b[0].toFixed(2)}, ${c.a_from_b[1].toFixed(2)}, ${c.a_from_b[2].toFixed(2)}</td><td>${c.score.toFixed(2)}</td>` +
      `<td>${esc(STATUS_TEXT[c.status] || c.status)}</td>` +
      `<td><button data-decide="${action}" data-id="${esc(c.id)}" ${canCommand ? "" : "disabled"}>${action}</button></td></tr>`;
  }).join(""));
}
$("constraints").addEventListener("click", async (e) => {
  const b = e.target.closest("button[data-decide]");
  if (!b) return;
  const r = await api(`/api/constraints/${encodeURIComponent(b.dataset.id)}/${b.dataset.decide}`, {});
  $("command-status").textContent = r.ok ? `constraint ${b.dataset.id}: ${b.dataset.decide} sent (the master's next version shows it)` : `${b.dataset.decide}: ${(r.data && r.data.error) || r.status}`;
});

$("robots").addEventListener("click", (e) => {
  const tr = e.target.closest("tr[data-robot]");
  if (tr) { S.selected = Number(tr.dataset.robot); renderTables(); draw(); }
});

// ---- map drawing ----
const canvas = $("map");
const ctx = canvas.getContext("2d");
const COLORS = ["#4cf", "#fc4", "#f6c", "#6f6", "#f84", "#c9f", "#9ff", "#ff9"];
// A robot's local-frame point on the global map: through the master's placement of its
// local frame (global_from_local) once it is merged; as it is otherwise.
function placed(r, x, y, th = 0) {
  const p = r.frame === "local" ? S.placements[r.id] : undefined;
  if (!p) return [x, y, th];
  const [px, py, pt] = p, c = Math.cos(pt), s = Math.sin(pt);
  return [px + c * x - s * y, py + s * x + c * y, th + pt];
}
const onGlobalMap = (r) => r.frame === "global" || (r.frame === "local" && S.placements[r.id] !== undefined);

function toPx(x, y) { return [canvas.width / 2 + (x - S.view.cx) * S.view.scale, canvas.height / 2 - (y - S.view.cy) * S.view.scale]; }
function toMap(px, py) { return [S.view.cx + (px - canvas.width / 2) / S.view.scale, S.view.cy - (py - canvas.height / 2) / S.view.scale]; }

function draw() {
  ctx.fillStyle = "#000"; ctx.fillRect(0, 0, canvas.width, canvas.height);
  // 1 m grid
  ctx.strokeStyle = "#1a1a1a"; ctx.lineWidth = 1;
  const [x0, y1] = toMap(0, 0), [x1, y0] = toMap(canvas.width, canvas.height);
  // the global map: tiles of 64 x 64 cells, tile (tx, ty) covering [tx, tx+1) * side * res in x
  if (S.mapImage) {
    const res = S.mapImage.resolution_m, side = S.mapImage.tile_side, span = side * res;
    ctx.imageSmoothingEnabled = false;
    for (const [k, c] of S.tiles) {
      if (!c.complete || c.naturalWidth === 0) continue; // not decoded (yet)
      const [tx, ty] = k.split(",").map(Number);
      const [px, py] = toPx(tx * span, (ty + 1) * span);
      ctx.drawImage(c, px, py, span * S.view.scale, span * S.view.scale);
    }
  }
  if (S.view.scale > 4) {
    for (let x = Math.floor(x0); x <= x1; x++) { const [px] = toPx(x, 0); ctx.beginPath(); ctx.moveTo(px, 0); ctx.lineTo(px, canvas.height); ctx.stroke(); }
    for (let y = Math.floor(y0); y <= y1; y++) { const [, py] = toPx(0, y); ctx.beginPath(); ctx.moveTo(0, py); ctx.lineTo(canvas.width, py); ctx.stroke(); }
  }
  // Radio links between robots placed in the global frame (each local frame is the
  // robot's own), coloured by RSSI (green strong, amber fair, red weak; dashed when down).
  for (const l of S.links.values()) {
    const ra = /^robot-(\d+)$/.exec(l.a), rb = /^robot-(\d+)$/.exec(l.b);
    const a = ra && S.robots.get(Number(ra[1])), b = rb && S.robots.get(Number(rb[1]));
    if (!a || !b || !a.pose || !b.pose || !onGlobalMap(a) || !onGlobalMap(b)) continue;
    const [ax, ay] = toPx(...placed(a, a.pose[0], a.pose[1])), [bx, by] = toPx(...placed(b, b.pose[0], b.pose[1]));
    ctx.strokeStyle = rssiColor(l.rssi_dbm);
    ctx.setLineDash(l.up ? [] : [4, 4]); ctx.globalAlpha = 0.5;
    ctx.beginPath(); ctx.moveTo(ax, ay); ctx.lineTo(bx, by); ctx.stroke();
    ctx.setLineDash([]); ctx.globalAlpha = 1;
  }
  for (const [id, r] of S.robots) {
    const color = COLORS[id % COLORS.length];
    const t = S.traj.get(id) || [];
    ctx.strokeStyle = color; ctx.globalAlpha = 0.6; ctx.beginPath();
    t.forEach(([tx, ty], i) => { const [gx, gy] = placed(r, tx, ty); const [px, py] = toPx(gx, gy); if (i === 0) ctx.moveTo(px, py); else ctx.lineTo(px, py); });
    ctx.stroke(); ctx.globalAlpha = 1;
    if (!r.pose) continue;
    const [x, y, th] = placed(r, r.pose[0], r.pose[1], r.pose[2]);
    // latest scan, robot frame -> map frame
    ctx.fillStyle = color;
    for (const [sx, sy] of S.scans.get(id) || []) {
      const mx = x + Math.cos(th) * sx - Math.sin(th) * sy, my = y + Math.sin(th) * sx + Math.cos(th) * sy;
      const [px, py] = toPx(mx, my); ctx.fillRect(px - 1, py - 1, 2, 2);
    }
    const [px, py] = toPx(x, y);
    ctx.save(); ctx.translate(px, py); ctx.rotate(-th);
    ctx.fillStyle = r.lost ? "#666" : color; ctx.strokeStyle = id === S.selected ? "#fff" : "#000"; ctx.lineWidth = 2;
    ctx.beginPath(); ctx.moveTo(12, 0); ctx.lineTo(-8, 7); ctx.lineTo(-8, -7); ctx.closePath(); ctx.fill(); ctx.stroke();
    ctx.restore();
    ctx.fillStyle = "#fff"; ctx.fillText(`${id}${r.role === "master" ? " ★" : ""}`, px + 10, py - 10);
  }
  for (const m of S.marks.values()) {
    const [px, py] = toPx(m.x_m, m.y_m);
    const color = { goal: "#4f4", dock: "#4cf", home: "#ff4", danger_zone: "#f44" }[m.kind] || "#fff";
    ctx.strokeStyle = color; ctx.fillStyle = color; ctx.lineWidth = 2;
    if (m.radius_m > 0) { ctx.globalAlpha = 0.25; ctx.beginPath(); ctx.arc(px, py, m.radius_m * S.view.scale, 0, 2 * Math.PI); ctx.fill(); ctx.globalAlpha = 1; }
    ctx.beginPath(); ctx.moveTo(px - 6, py - 6); ctx.lineTo(px + 6, py + 6); ctx.moveTo(px + 6, py - 6); ctx.lineTo(px - 6, py + 6); ctx.stroke();
    ctx.fillText(`${m.kind}${m.for_robot !== null ? " r" + m.for_robot : (m.taken_by || []).map((r) => " →r" + r).join("")}${m.label ? " " + m.label : ""}`, px + 8, py - 8);
  }
  for (const o of S.oois.values()) {
    const [px, py] = toPx(o.x_m, o.y_m);
    // The 2-sigma uncertainty ellipse: semi-axes 2*sqrt(eigenvalues) of the position
    // covariance, the major axis along the first eigenvector (screen y points down).
    const [xx, xy, yy] = o.covariance; const tr = xx + yy, det = xx * yy - xy * xy;
    const disc = Math.sqrt(Math.max(0, tr * tr / 4 - det));
    const l1 = tr / 2 + disc, l2 = Math.max(0, tr / 2 - disc);
    const major = Math.atan2(l1 - xx, xy); // the eigenvector (xy, l1 - xx); 0 for a circle
    ctx.strokeStyle = o.status === "resolved" ? "#6f6" : "#f44";
    ctx.beginPath();
    ctx.ellipse(px, py, Math.max(4, 2 * Math.sqrt(l1) * S.view.scale), Math.max(4, 2 * Math.sqrt(l2) * S.view.scale), -major, 0, 2 * Math.PI);
    ctx.stroke();
    ctx.fillStyle = "#f44"; ctx.fillText(o.kind, px + 6, py + 12);
  }
}

let drag = null;
canvas.addEventListener("mousedown", (e) => { drag = { x: e.offsetX, y: e.offsetY, cx: S.view.cx, cy: S.view.cy, moved: false }; });
canvas.addEventListener("mousemove", (e) => {
  if (!drag) return;
  const k = canvas.width / canvas.clientWidth;
  const dx = (e.offsetX - drag.x) * k, dy = (e.offsetY - drag.y) * k;
  if (Math.abs(dx) + Math.abs(dy) > 3) drag.moved = true;
  S.view.cx = drag.cx - dx / S.view.scale; S.view.cy = drag.cy + dy / S.view.scale; draw();
});
canvas.addEventListener("mouseup", async (e) => {
  const wasClick = drag && !drag.moved; drag = null;
  if (wasClick && e.ctrlKey) {
    const k = canvas.width / canvas.clientWidth;
    const [x, y] = toMap(e.offsetX * k, e.offsetY * k);
    const kind = $("mark-kind").value, robot = $("mark-robot").value;
    const forRobot = kind !== "danger_zone" && robot !== "" ? Number(robot) : null;
    const body = { kind, x_m: x, y_m: y, radius_m: kind === "danger_zone" ? Number($("mark-radius").value) : 0, label: $("mark-label").value, for_robot: forRobot };
    const r = await api("/api/marks", body);
    const forText = forRobot !== null ? ` for robot ${forRobot}` : kind === "goal" ? " for any robot (the master hands it to one)" : "";
    $("command-status").textContent = r.ok ? `${kind} mark placed${forText}` : `mark: ${(r.data && r.data.error) || r.status}`;
    if (r.ok && r.data) { S.marks.set(r.data.id, r.data); renderTables(); draw(); }
    return;
  }
  if (wasClick && e.shiftKey && S.selected !== null) {
    const k = canvas.width / canvas.clientWidth;
    const [x, y] = toMap(e.offsetX * k, e.offsetY * k);
    await mission(S.selected, "go_to", { x_m: x, y_m: y });
  }
});
canvas.addEventListener("wheel", (e) => { e.preventDefault(); S.view.scale = Math.min(400, Math.max(1, S.view.scale * (e.deltaY < 0 ? 1.2 : 1 / 1.2))); draw(); }, { passive: false });

// ---- commands ----
async function mission(id, command, extra) {
  const r = await api(`/api/robots/${id}/mission`, Object.assign({ command }, extra || {}));
  $("command-status").textContent = r.ok ? `robot ${id}: ${command} sent` : `robot ${id}: ${(r.data && r.data.error) || r.status}`;
}
document.querySelectorAll("[data-mission]").forEach((b) => b.addEventListener("click", () => { if (S.selected !== null) mission(S.selected, b.dataset.mission); }));
$("marks").addEventListener("click", async (e) => {
  const b = e.target.closest("button[data-remove-mark]");
  if (!b) return;
  const id = Number(b.dataset.removeMark);
  const r = await api(`/api/marks/${id}/remove`, {});
  $("command-status").textContent = r.ok ? `mark ${id} removed` : `remove mark: ${(r.data && r.data.error) || r.status}`;
  if (r.ok) { S.marks.delete(id); renderTables(); draw(); }
});
$("estop-all").addEventListener("click", async () => {
  const r = await api("/api/estop_all", {});
  $("command-status").textContent = r.ok ? `E-STOP sent to ${r.data.robots.length} robots` : `E-STOP ALL: ${(r.data && r.data.error) || r.status}`;
});

// Teleop: while a drive key or button is held, a twist goes out every 100 ms; each expires
// after the console's teleop.ttl_ms, so the robot stops by itself when they stop coming.
const held = new Set();
const KEYS = { ArrowUp: "fwd", w: "fwd", W: "fwd", ArrowDown: "back", s: "back", S: "back", ArrowLeft: "left", a: "left", A: "left", ArrowRight: "right", d: "right", D: "right" };
function twist() {
  let v = 0, w = 0;
  if (held.has("fwd")) v += 0.5; if (held.has("back")) v -= 0.3;
  if (held.has("left")) w += 1.0; if (held.has("right")) w -= 1.0;
  return { v_mps: v, omega_radps: w };
}
async function sendTwist() {
  if (S.selected === null || !S.session.logged_in || held.size === 0) return;
  const r = await api(`/api/robots/${S.selected}/teleop`, twist());
  if (!r.ok) $("command-status").textContent = `teleop: ${(r.data && r.data.error) || r.status}`;
}
setInterval(sendTwist, 100);
document.addEventListener("keydown", (e) => { const k = KEYS[e.key]; if (k && e.target.tagName !== "INPUT" && e.target.tagName !== "SELECT") { e.preventDefault(); if (!held.has(k)) { held.add(k); sendTwist(); } } });
document.addEventListener("keyup", (e) => { const k = KEYS[e.key]; if (k) held.delete(k); });
window.addEventListener("blur", () => held.clear());
document.querySelectorAll("[data-drive]").forEach((b) => {
  const k = b.dataset.drive;
  if (k === "stop") { b.addEventListener("click", () => { held.clear(); if (S.selected !== null) api(`/api/robots/${S.selected}/teleop`, { v_mps: 0, omega_radps: 0 }); }); return; }
  b.addEventListener("pointerdown", () => { held.add(k); sendTwist(); });
  b.addEventListener("pointerup", () => held.delete(k));
  b.addEventListener("pointerleave", () => held.delete(k));
});

refreshSession();
draw();

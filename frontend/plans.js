// Autonomous motion: pick a goal, plan (POST /api/plans), preview the path (here in 2D, in
// the 3D view as a ghost arm), approve (POST /api/plans/{id}/execute), watch the progress.
import { ensureSession, showLoginBox } from "./session.js";

const $ = (id) => document.getElementById(id);
const RAD = Math.PI / 180;
const JOINTS = ["base", "shoulder", "elbow", "pitch", "roll"];
let plan = null;

function log(text, isError = false) {
  const line = document.createElement("div");
  line.textContent = `${new Date().toLocaleTimeString()} ${text}`;
  if (isError) line.className = "err";
  $("log").prepend(line);
}

async function api(method, path, body) {
  const headers = {}; // the session cookie goes with every same-origin request
  if (body !== undefined) headers["Content-Type"] = "application/json";
  const r = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
  const data = await r.json().catch(() => null);
  if (!r.ok) {
    const d = data?.detail;
    const text = typeof d === "string" ? d : JSON.stringify(d ?? r.statusText);
    log(`${r.status} ${text}`, true);
    throw new Error(text);
  }
  return data;
}

function goal() {
  const kind = document.querySelector("input[name=kind]:checked").value;
  const body = { look_at_tcp: $("look").checked };
  if (kind === "pose") body.pose = $("pose").value;
  else if (kind === "joints") body.q_rad = JOINTS.map((j) => Number($(`j-${j}`).value) * RAD);
  else {
    body.tcp_m = ["tx", "ty", "tz"].map((id) => Number($(id).value));
    body.pitch_rad = Number($("tp").value) * RAD;
    body.roll_rad = Number($("tr").value) * RAD;
  }
  return body;
}

const fmt = (v, unit, k = 1, digits = 1) => (v == null ? "-" : `${(v * k).toFixed(digits)} ${unit}`);

function showSummary(p) {
  const rows = [
    ["plan", `#${p.id} (${p.status})`], ["duration", fmt(p.duration_s, "s", 1, 2)],
    ["path length", `${fmt(p.path_length_rad, "rad", 1, 2)} (raw ${fmt(p.raw_path_length_rad, "rad", 1, 2)})`],
    ["TCP path", fmt(p.tcp_path_length_m, "m", 1, 3)],
    ["min clearance", p.min_clearance_m == null ? `beyond ${fmt(p.beyond_horizon_m, "mm", 1000, 0)}` : `${fmt(p.min_clearance_m, "mm", 1000, 0)} (${p.min_clearance_link})`],
    ["required", fmt(p.margin_m, "mm", 1000, 0)], ["planning time", fmt(p.planning_time_ms, "ms", 1, 1)],
    ["waypoints", String(p.waypoints_rad.length)], ["map", `${p.map_points} points, version ${p.world_version}`],
  ];
  $("summary").replaceChildren(...rows.map(([k, v]) => {
    const tr = document.createElement("tr");
    for (const text of [k, v]) { const td = document.createElement("td"); td.textContent = text; tr.append(td); }
    return tr;
  }));
}

function drawPath(canvas, pts, project, range) {
  const g = canvas.getContext("2d");
  const { width: w, height: h } = canvas;
  g.clearRect(0, 0, w, h);
  const [x0, x1, y0, y1] = range;
  const map = (p) => { const [a, b] = project(p); return [((a - x0) / (x1 - x0)) * w, h - ((b - y0) / (y1 - y0)) * h]; };
  g.strokeStyle = "#333"; g.beginPath(); const [ox, oy] = map([0, 0, 0]); g.moveTo(ox, 0); g.lineTo(ox, h); g.moveTo(0, oy); g.lineTo(w, oy); g.stroke();
  if (!pts?.length) return;
  g.strokeStyle = "#6cf"; g.lineWidth = 2; g.beginPath();
  pts.forEach((p, i) => { const [a, b] = map(p); if (i) g.lineTo(a, b); else g.moveTo(a, b); });
  g.stroke();
  const [sa, sb] = map(pts[0]); const [ea, eb] = map(pts[pts.length - 1]);
  g.fillStyle = "#6f6"; g.fillRect(sa - 3, sb - 3, 6, 6); g.fillStyle = "#f66"; g.fillRect(ea - 3, eb - 3, 6, 6);
}

function preview(p) {
  const pts = p?.tcp_path_m;
  drawPath($("side"), pts, (q) => [Math.hypot(q[0], q[1]), q[2]], [-0.1, 0.7, -0.05, 0.8]);
  drawPath($("top"), pts, (q) => [q[0], q[1]], [-0.7, 0.7, -0.7, 0.7]);
}

async function loadPoses() {
  const { poses } = await api("GET", "/api/poses");
  $("pose").replaceChildren(...Object.entries(poses).map(([name, p]) => {
    const o = document.createElement("option"); o.value = name; o.textContent = `${name} (${p.source})`; return o;
  }));
}

async function poll() {
  try {
    const s = await api("GET", "/api/state");
    const p = s.plan;
    $("progress").textContent = p ? `plan #${p.id}: ${p.status} ${(p.progress * 100).toFixed(0)} %${p.reason ? ` (${p.reason})` : ""}` : "no plan yet";
    if (plan && p && p.id === plan.id && p.status !== "planned") $("execute").disabled = true;
  } catch (_) { /* logged */ }
  setTimeout(poll, 250);
}

$("joints").replaceChildren(...JOINTS.map((j) => {
  const span = document.createElement("span");
  span.innerHTML = `${j} <input id="j-${j}" type="number" step="5" value="0"> `;
  return span;
}));
$("plan").onclick = async () => {
  try {
    plan = await api("POST", "/api/plans", goal());
    showSummary(plan); preview(plan); $("execute").disabled = false;
    log(`plan #${plan.id}: ${plan.duration_s.toFixed(2)} s, planned in ${plan.planning_time_ms.toFixed(1)} ms`);
  } catch (_) { $("execute").disabled = true; }
};
$("execute").onclick = async () => {
  if (!plan) return;
  try { await api("POST", `/api/plans/${plan.id}/execute`); log(`executing plan #${plan.id}`); } catch (_) { /* logged */ }
};
$("stop").onclick = () => api("POST", "/api/robot/stop").then(() => log("stop")).catch(() => {});
$("save").onclick = async () => {
  const name = $("save-name").value.trim();
  if (!name) return;
  try { await api("POST", "/api/poses", { name }); log(`saved pose ${name}`); await loadPoses(); } catch (_) { /* logged */ }
};
async function main() {
  const { session, error } = await ensureSession(); // '#token=' once, then the cookie
  if (!session) {
    if (error) log(error, true);
    showLoginBox({ box: $("login"), field: $("login-token"), button: $("login-go"), onError: (e) => log(e, true) });
    return;
  }
  $("viz").src = "/viz/";
  preview(null);
  loadPoses().catch(() => {});
  poll();
}

main().catch((e) => log(`page failed: ${e.message}`, true));

// Replay a flight recording (GET /api/recordings/{name}/timeline and /frame): the arm (side
// and top views of its DH frames), the HUD, the clearance plot and both eyes, in sync, with
// play/pause/seek, speed, markers and the event list linked to the timeline.
import { ensureSession, showLoginBox } from "./session.js";

const $ = (id) => document.getElementById(id);
const rp = { tl: null, name: null, t: 0, playing: false, last: 0, pending: [false, false], shown: [-1, -1] };
window.__replay = rp;

function log(text, isError = false) {
  const line = document.createElement("div");
  line.textContent = text;
  if (isError) line.className = "err";
  $("log").prepend(line);
}

async function api(path) {
  const r = await fetch(path);
  const data = await r.json().catch(() => null);
  if (!r.ok) { log(`${r.status} ${data?.detail ?? r.statusText}`, true); throw new Error(String(r.status)); }
  return data;
}

const duration = () => (rp.tl ? Math.max(1, rp.tl.end_unix_ns - rp.tl.start_unix_ns) : 1);

function nearest(list, t) { // the last sample at or before t (binary search)
  let lo = 0, hi = list.length - 1;
  if (hi < 0) return null;
  while (lo < hi) { const mid = (lo + hi + 1) >> 1; if (list[mid].t_ns <= t) lo = mid; else hi = mid - 1; }
  return list[lo];
}

function drawArm(s) {
  const c = $("arm"), g = c.getContext("2d");
  g.fillStyle = "#000"; g.fillRect(0, 0, c.width, c.height);
  if (!s) return;
  const half = c.width / 2, scale = 300, floor = c.height - 30;
  const views = [[(p) => [half / 2 + p[0] * scale, floor - p[2] * scale], "side (x, z)"],
                 [(p) => [half + half / 2 + p[0] * scale * 0.8, c.height / 2 - p[1] * scale * 0.8], "top (x, y)"]];
  for (const [proj, label] of views) {
    g.strokeStyle = s.status === "running" ? "#6cf" : "#fa5"; g.lineWidth = 6; g.beginPath();
    s.frames_m.forEach((p, i) => { const [x, y] = proj(p); if (i) g.lineTo(x, y); else g.moveTo(x, y); });
    g.stroke();
    g.fillStyle = "#fff";
    for (const p of s.frames_m) { const [x, y] = proj(p); g.fillRect(x - 3, y - 3, 6, 6); }
    g.fillStyle = "#888"; g.fillText(label, proj([0, 0, 0])[0] - 20, 14);
  }
  g.strokeStyle = "#555"; g.lineWidth = 1; g.beginPath(); g.moveTo(0, floor); g.lineTo(half, floor); g.stroke();
}

function drawPlot() {
  const c = $("plot"), g = c.getContext("2d");
  g.fillStyle = "#000"; g.fillRect(0, 0, c.width, c.height);
  const guard = rp.tl?.guard ?? [];
  const y = (m) => c.height - 4 - Math.min(m ?? 0.5, 0.5) / 0.5 * (c.height - 8);
  for (const [key, color] of [["clearance_m", "#4c4"], ["margin_m", "#e44"]]) {
    g.strokeStyle = color; g.beginPath();
    guard.forEach((s, i) => { const x = s.t_ns / duration() * c.width; if (i) g.lineTo(x, y(s[key])); else g.moveTo(x, y(s[key])); });
    g.stroke();
  }
  const x = rp.t / duration() * c.width;
  g.strokeStyle = "#fc3"; g.beginPath(); g.moveTo(x, 0); g.lineTo(x, c.height); g.stroke();
}

function showEyes() {
  if (!rp.tl?.video.length) return;
  const t = rp.tl.start_unix_ns + Math.round(rp.t / 1e8) * 1e8; // 100 ms steps: cached
  for (const eye of [0, 1]) {
    if (rp.pending[eye] || rp.shown[eye] === t) continue;
    rp.pending[eye] = true;
    const img = $(`eye${eye}`);
    img.onload = img.onerror = () => { rp.pending[eye] = false; rp.shown[eye] = t; };
    img.src = `/api/recordings/${rp.name}/frame?eye=${eye}&t_unix_ns=${t}`;
  }
}

function render() {
  if (!rp.tl) return;
  const s = nearest(rp.tl.servo, rp.t), gd = nearest(rp.tl.guard, rp.t);
  drawArm(s);
  drawPlot();
  showEyes();
  const deg = (v) => (v * 180 / Math.PI).toFixed(1).padStart(7);
  $("hud").textContent = s ? [
    `t ${(rp.t / 1e9).toFixed(2)} s   ${s.phase}   servo ${s.status}   mode ${s.mode}`,
    `joints (deg) ${s.q_rad.map(deg).join(" ")}`,
    `TCP (m) ${s.tcp_m.map((v) => v.toFixed(3)).join(" ")}`,
    gd ? `guard ${gd.status}   clearance ${gd.clearance_m?.toFixed(3) ?? "—"} m   margin ${gd.margin_m.toFixed(3)} m` : "guard —",
  ].join("\n") : "—";
  $("clock").textContent = `${(rp.t / 1e9).toFixed(2)} / ${(duration() / 1e9).toFixed(2)} s`;
  $("timeline").value = String(Math.round(rp.t / duration() * 1000));
  const now = nearest(rp.tl.events, rp.t);
  for (const div of $("events").children) div.classList.toggle("now", now !== null && Number(div.dataset.t) === now.t_ns);
}

function seek(t_ns) { rp.t = Math.max(0, Math.min(duration(), t_ns)); render(); }

function frame(now) {
  if (rp.playing) {
    rp.t += (now - rp.last) * 1e6 * Number($("speed").value);
    if (rp.t >= duration()) { rp.t = duration(); rp.playing = false; $("play").textContent = "Play"; }
    render();
  }
  rp.last = now;
  requestAnimationFrame(frame);
}

async function load() {
  rp.name = $("file").value;
  if (!rp.name) return;
  rp.tl = await api(`/api/recordings/${rp.name}/timeline`);
  $("download").href = `/api/recordings/${rp.name}`;
  $("marks").replaceChildren(...rp.tl.markers.map((m) => {
    const span = document.createElement("span");
    span.style.left = `${m.t_ns / duration() * 100}%`; span.title = m.label; span.className = "marker";
    span.onclick = () => seek(m.t_ns);
    return span;
  }));
  $("events").replaceChildren(...rp.tl.events.map((e) => {
    const div = document.createElement("div");
    div.dataset.t = String(e.t_ns);
    div.textContent = `${(e.t_ns / 1e9).toFixed(2)} s  ${e.kind}  ${e.message}`;
    div.onclick = () => seek(e.t_ns);
    return div;
  }));
  rp.shown = [-1, -1];
  seek(0);
  log(`${rp.name}: ${rp.tl.servo.length} samples, ${rp.tl.events.length} events, ${rp.tl.markers.length} markers`);
}

async function main() {
  const { session, error } = await ensureSession(); // '#token=' once, then the cookie
  if (!session) {
    if (error) log(error, true);
    showLoginBox({ box: $("login"), field: $("login-token"), button: $("login-go"), onError: (e) => log(e, true) });
    return;
  }
  const files = await api("/api/recordings");
  $("file").replaceChildren(...files.map((f) => {
    const o = document.createElement("option"); o.value = f.name;
    o.textContent = `${f.name} (${(f.bytes / 1e6).toFixed(1)} MB${f.recording ? ", recording" : ""})`;
    return o;
  }));
  $("load").onclick = () => load().catch(() => {});
  $("play").onclick = () => { rp.playing = !rp.playing; $("play").textContent = rp.playing ? "Pause" : "Play"; };
  $("timeline").oninput = () => seek(Number($("timeline").value) / 1000 * duration());
  const wanted = new URLSearchParams(location.search).get("file");
  if (wanted) $("file").value = wanted;
  if ($("file").value) await load();
  requestAnimationFrame(frame);
}

main().catch((e) => log(`page failed: ${e.message}`, true));

// The operator console: wires the teleop channel, gamepad/keyboard input, head tracking, the
// HUD, the status panel and the buttons. Supervisor tokens get the same page read-only.
import { Teleop } from "./teleop.js";
import { GamepadInput, loadMapping } from "./gamepad.js";
import { KeyboardInput } from "./keyboard.js";
import { drawHud } from "./hud.js";
import { ClearancePlot } from "./plot.js";
import { HeadTracker } from "./headtrack.js";
import { renderRemap } from "./remap.js";
import { ensureSession, logout, showLoginBox, stillLoggedIn } from "./session.js";
import { setupRecorder } from "./recorder.js";
import { showContextBanner } from "./context.js";

const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.search);
const deg = (r) => ((r * 180) / Math.PI).toFixed(1);
const clamp = (v, lo, hi) => Math.max(lo, Math.min(hi, v));
const HOLD_ACTIONS = new Set(["override", "unmapped"]);

const ui = {
  mode: "joint", frame: "base", state: null, lease: null, role: null, connected: false, video: null,
  deadman: false, notice: null, noticeUntil: 0, cfg: null, lastStateAt: 0, degradedUntil: 0,
};
let teleop, pad, keys, head, plot, remap, mapping;

function log(text, isError = false) {
  const line = document.createElement("div");
  line.textContent = `${new Date().toLocaleTimeString()} ${text}`;
  if (isError) line.className = "err";
  const box = $("log");
  box.prepend(line);
  while (box.childElementCount > 60) box.lastChild.remove();
  if (isError) { ui.notice = text.slice(0, 90); ui.noticeUntil = performance.now() + 4000; }
}

async function api(method, path, body) {
  const headers = {}; // the session cookie goes with every same-origin request
  if (teleop?.welcome) headers["X-Client-Id"] = teleop.welcome.client_id;
  if (body !== undefined) headers["Content-Type"] = "application/json";
  const r = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
  let data = null;
  try { data = await r.json(); } catch (_) { /* no body */ }
  if (!r.ok) {
    const d = data?.detail;
    const text = typeof d === "string" ? d : d ? JSON.stringify(d) : r.statusText;
    log(`${method} ${path}: ${r.status} ${text}`, true);
    throw new Error(text);
  }
  return data;
}

// ---- actions: every button, gamepad button and key lands here ---------------------------
const actions = {
  initialize: () => api("POST", "/api/robot/initialize").then(() => log("initializing")),
  home: () => api("POST", "/api/robot/home").then(() => log("homing")),
  scan_position: () => api("POST", "/api/robot/goto", { pose: "scan" }).then(() => log("to scan position")),
  main_scan: () => api("POST", "/api/scans", { kind: "main" }).then((r) => log(`main scan #${r.id} started`)),
  local_scan: () => api("POST", "/api/scans", { kind: "local" }).then((r) => log(`local scan #${r.id} started`)),
  load_map: async () => {
    const list = await api("GET", "/api/scans");
    const done = (list.scans ?? list).filter((s) => s.status === "complete");
    if (!done.length) { log("no stored scan to load", true); return; }
    const last = done.reduce((a, b) => (a.id > b.id ? a : b));
    const r = await api("PUT", "/api/map", { scan_ids: [last.id] });
    log(`map loaded: scan #${last.id}, ${r.point_count} points`);
  },
  // the mode button (gamepad X, key M) cycles joint -> xyz in the base, tool, camera frame
  mode: () => {
    const i = JOG_MODES.findIndex(([m, f]) => m === ui.mode && f === ui.frame);
    [ui.mode, ui.frame] = JOG_MODES[(i + 1) % JOG_MODES.length];
    log(`mode ${modeLabel()}`);
  },
  speed_up: () => setSpeed(+1),
  speed_down: () => setSpeed(-1),
  gripper: () => {
    const open = (ui.state?.robot?.gripper_m ?? 0) > 0.005;
    return api("POST", "/api/robot/gripper", { action: open ? "close" : "open" });
  },
  reset_heading: () => { head.reset(); return api("POST", "/api/ptu/reset-heading").then(() => log("PTU heading reset")); },
  head_tracking: () => toggleHead(),
  stop: () => { teleop.send("stop", { reason: "operator" }); return api("POST", "/api/robot/stop").then(() => log("stop")); },
  override: (down) => api("PUT", "/api/guard/override", { active: down }),
  unmapped: (down) => api("PUT", "/api/guard/unmapped", { active: down }),
};

const JOG_MODES = [["joint", "base"], ["xyz", "base"], ["xyz", "tool"], ["xyz", "camera"]];
function modeLabel() { return ui.mode === "xyz" ? `xyz (${ui.frame})` : ui.mode; }

function setSpeed(delta) {
  const levels = ui.cfg.speed_levels;
  const cur = ui.state?.robot?.speed_level ?? 0;
  const level = clamp(cur + delta, 0, levels.length - 1);
  return api("PUT", "/api/robot/speed", { level });
}

async function toggleHead() {
  if (head.on) { head.stop(); log("head tracking off"); return; }
  try { await head.start(); log(`head tracking on (${head.source})`); }
  catch (e) { log(`head tracking: ${e.message}`, true); }
}

const isOperator = () => ui.role === "operator";
const canCommand = () => isOperator() && ui.connected && !!ui.lease?.you_hold;

function run(action, down = true) {
  if (action === "stop") { if (isOperator()) actions.stop().catch(() => {}); return; }
  if (!canCommand()) return;
  if (HOLD_ACTIONS.has(action)) { actions[action](down).catch(() => {}); return; }
  if (down) Promise.resolve(actions[action]?.()).catch(() => {});
}

function wireButtons() {
  for (const b of document.querySelectorAll("[data-action]")) {
    const a = b.dataset.action;
    if (HOLD_ACTIONS.has(a)) {
      b.addEventListener("pointerdown", () => { b.classList.add("active"); run(a, true); });
      for (const ev of ["pointerup", "pointerleave", "pointercancel"]) {
        b.addEventListener(ev, () => { if (b.classList.contains("active")) { b.classList.remove("active"); run(a, false); } });
      }
    } else b.addEventListener("click", () => run(a));
  }
  $("lease-request").onclick = () => teleop.send("lease", { action: "request" });
  $("lease-release").onclick = () => teleop.send("lease", { action: "release" });
  $("takeover-accept").onclick = () => teleop.send("lease", { action: "accept" });
  $("takeover-refuse").onclick = () => teleop.send("lease", { action: "refuse" });
}

// ---- the input loop: every animation frame (with a timer backstop) ----------------------
let lastTick = performance.now(), lastCmd = 0, sentDeadman = false, lastPtuSent = 0, ptuSent = null, ptuStick = null, lastDraw = 0;

function tick() {
  const now = performance.now();
  const dt = Math.min(0.1, (now - lastTick) / 1000);
  lastTick = now;
  const gp = pad.poll(ui.mode);
  const kb = keys.poll();
  remap?.feed(gp.raw);
  for (const a of new Set([...gp.pressed, ...kb.pressed])) run(a, true);
  for (const a of new Set([...gp.released, ...kb.released])) if (HOLD_ACTIONS.has(a)) run(a, false);
  const deadman = (gp.deadman || kb.deadman) && !document.hidden && canCommand();
  const axes = gp.axes.map((v, i) => clamp(v + kb.axes[i], -1, 1));
  ui.deadman = deadman;
  ui.pad = gp;
  if (canCommand() && !document.hidden) {
    const moving = deadman && axes.some((v) => v !== 0);
    const due = moving || deadman !== sentDeadman || now - lastCmd > 100;
    if (due && now - lastCmd >= 8) {
      teleop.send("command", { deadman, mode: ui.mode, frame: ui.frame, axes: deadman ? axes : [0, 0, 0, 0, 0] });
      lastCmd = now; sentDeadman = deadman;
    }
    ptuTick(gp, dt, now);
  }
  if (now - lastDraw > 30) { lastDraw = now; render(); }
}

function ptuTick(gp, dt, now) {
  const lim = ui.cfg.ptu_limits_rad;
  let target = null;
  if (head.on) target = head.target(lim);
  else if (gp.ptuHeld && (gp.ptu[0] || gp.ptu[1]) && ui.state) {
    const rate = ui.cfg.gamepad.ptu_rate_rad_s;
    ptuStick ??= [ui.state.ptu.pan_rad, ui.state.ptu.tilt_rad];
    ptuStick = [clamp(ptuStick[0] + gp.ptu[0] * rate * dt, lim.pan_min, lim.pan_max),
                clamp(ptuStick[1] + gp.ptu[1] * rate * dt, lim.tilt_min, lim.tilt_max)];
    target = ptuStick;
  } else if (!gp.ptuHeld) ptuStick = null;
  if (!target || now - lastPtuSent < 1000 / ui.cfg.teleop.head_rate_hz) return;
  const band = ui.cfg.teleop.head_deadband_rad;
  if (ptuSent && Math.abs(target[0] - ptuSent[0]) < band && Math.abs(target[1] - ptuSent[1]) < band) return;
  teleop.send("ptu", { pan_rad: target[0], tilt_rad: target[1] });
  ptuSent = target; lastPtuSent = now;
}

function stopEverything(why) {
  if (!isOperator()) return;
  teleop.send("command", { deadman: false, mode: ui.mode, axes: [0, 0, 0, 0, 0] });
  sentDeadman = false;
  if (ui.lease?.you_hold) teleop.send("stop", { reason: why });
}

// ---- rendering ---------------------------------------------------------------------------
// a degraded link (WAN latency, loss, late state) is shown at once, on the HUD and the pill,
// and stays shown for holdMs after the last bad figure (a warning that flickers off between
// two late messages is not one an operator can read)
const DEGRADED = { rttMs: 100, lossPct: 0.5, stateAgeMs: 300, holdMs: 3000 };

function linkQuality() {
  const now = performance.now();
  const f = teleop.linkFigures(now);
  const stateAgeMs = ui.lastStateAt ? now - ui.lastStateAt : null;
  const bad = (f.lastRttMs ?? 0) > DEGRADED.rttMs || f.lossPct > DEGRADED.lossPct
    || (stateAgeMs ?? 0) > DEGRADED.stateAgeMs;
  if (bad) ui.degradedUntil = now + DEGRADED.holdMs;
  const degraded = ui.connected && (bad || now < ui.degradedUntil);
  return { ...f, stateAgeMs, degraded };
}

function render() {
  const s = ui.state;
  ui.link = linkQuality();
  if (performance.now() > ui.noticeUntil) ui.notice = null;
  drawHud($("hud"), {
    state: s, mode: ui.mode, frame: ui.frame, deadman: ui.deadman, connected: ui.connected && performance.now() - ui.lastStateAt < 1000,
    lease: ui.lease, role: ui.role, rttMs: teleop.rttMs, link: ui.link, video: ui.video, notice: ui.notice,
    head: { on: head.on, yaw: head.on && head.yaw !== null ? head.target(ui.cfg.ptu_limits_rad)[0] : null,
            pitch: head.on && head.pitch !== null ? head.target(ui.cfg.ptu_limits_rad)[1] : null },
    timeoutMs: ui.cfg.command_timeout_s * 1000,
  });
  plot.draw();
  const gp = ui.pad;
  $("pad").textContent = gp?.connected ? `gamepad: ${gp.id.slice(0, 28)} (${gp.mapping || "?"})` : "no gamepad (keyboard: hold Space)";
  $("pad").className = `pill ${gp?.connected ? "ok" : ""}`;
  const lk = ui.link;
  $("rtt").textContent = lk.lastRttMs === null ? "RTT —"
    : `RTT ${lk.lastRttMs.toFixed(0)} ms · loss ${lk.lossPct.toFixed(0)}% · state ${lk.stateAgeMs === null ? "—" : lk.stateAgeMs.toFixed(0) + " ms"} old${lk.degraded ? " · DEGRADED" : ""}`;
  $("rtt").className = `pill ${lk.degraded ? "warn" : ""}`;
  const lease = ui.lease;
  $("lease").textContent = !lease ? "lease —" : lease.you_hold ? "control: you"
    : `control: ${lease.holder ?? "free"}${ui.role === "operator" ? " (read-only)" : ""}`;
  $("lease").className = `pill ${lease?.you_hold ? "ok" : "warn"}`;
  $("mode-btn").textContent = `Mode: ${modeLabel()}`;
  $("head-btn").textContent = `Head tracking: ${head.on ? "on" : "off"}`;
  $("head-btn").classList.toggle("active", head.on);
  updatePermissions();
}

function updatePermissions() {
  const can = canCommand();
  for (const b of document.querySelectorAll("[data-action]")) {
    b.disabled = b.dataset.action === "stop" ? !(isOperator() && ui.connected) : !can;
  }
  const lease = ui.lease;
  $("lease-request").hidden = !isOperator() || !ui.connected || !!lease?.you_hold;
  $("lease-request").disabled = !!lease?.request_yours;
  $("lease-request").textContent = lease?.request_yours ? "Request sent…" : "Request control";
  $("lease-release").hidden = !(isOperator() && lease?.you_hold);
  const req = lease?.you_hold ? lease.request : null;
  $("takeover").hidden = !req;
  if (req) $("takeover-text").textContent = `${req.from} asks for control — it passes in ${req.passes_in_s.toFixed(0)} s unless you keep it (driving keeps it)`;
}

function onState(msg) {
  const s = msg.state;
  const prevHolder = ui.lease?.holder;
  ui.state = s; ui.lease = msg.lease; ui.lastStateAt = performance.now();
  if (prevHolder !== undefined && prevHolder !== msg.lease.holder) log(`control: ${msg.lease.holder ?? "free"}`);
  const r = s.robot, g = s.guard, l = s.loop, p = s.ptu;
  $("st-rig").textContent = `${r.initialized ? "initialized" : "not initialized"} · ${r.homed ? "homed" : "not homed"} · ${r.busy ? "busy: " + r.busy : r.status}${r.command_source ? " (" + r.command_source + ")" : ""}`;
  $("st-loop").textContent = `${l.rate_hz} Hz · period p50 ${l.period_ms_p50?.toFixed(1)} / p99 ${l.period_ms_p99?.toFixed(1)} ms · overruns ${l.overruns}`;
  const gclass = { clear: "g-ok", moving_away: "g-ok", slowing: "g-warn", stopped: "g-bad", override: "g-ovr", no_map: "g-bad" }[g.status] || "";
  $("st-guard").innerHTML = "";
  const span = document.createElement("span"); span.className = gclass;
  span.textContent = `${g.status}${g.override ? " · OVERRIDE" : ""}${g.reason ? " · " + g.reason : ""}${g.no_map ? (g.unmapped ? " · NO MAP: acknowledged, capped speed" : " · NO MAP: hold \"Unmapped\" to move") : ""}`;
  $("st-guard").append(span);
  const c = g.clearance_m === null ? "beyond horizon" : `${(g.clearance_m * 100).toFixed(1)} cm`;
  $("st-clear").textContent = `${c} (needs ${(g.margin_m * 100).toFixed(1)} cm) · closest ${g.closest_capsule ?? "—"} · map ${g.map_points ?? 0} pts${g.unknown_distance_m === null || g.unknown_distance_m === undefined ? "" : ` · unseen ${(g.unknown_distance_m * 100).toFixed(1)} cm${g.unknown_speed_cap < 1 ? ` (speed ≤ ${Math.round(g.unknown_speed_cap * 100)}%)` : ""}`}`;
  $("st-ptu").textContent = `pan ${deg(p.pan_rad)}° tilt ${deg(p.tilt_rad)}°${p.fault ? " · FAULT " + p.fault : ""}`;
  const sc = s.scan;
  $("st-scan").textContent = sc ? `#${sc.id} ${sc.kind} ${sc.status} ${Math.round((sc.progress ?? 0) * 100)}% · ${sc.point_count} pts` : "none";
  $("st-joints").textContent = r.q_rad.map(deg).join("°  ") + "°";
  $("st-tcp").textContent = r.tcp_m.map((v) => (v * 1000).toFixed(0)).join(", ") + " mm";
  $("speed").textContent = `${Math.round(r.speed_fraction * 100)}%`;
  plot.push(performance.now() / 1000, g.clearance_m, g.margin_m);
}

// ---- start-up ----------------------------------------------------------------------------
async function setupViz() {
  const url = "/viz/"; // the session cookie opens it, and its WebSocket
  try {
    const r = await fetch(url);
    if (!r.ok) { $("viz-placeholder").textContent = `3D view: not available (${r.status})`; return; }
    $("viz").src = url; $("viz").hidden = false; $("viz-placeholder").hidden = true;
  } catch (e) { $("viz-placeholder").textContent = "3D view: not available"; }
}

async function setupVideo() {
  try {
    // through Janus when the console says so (supervisors), else the console's own peer
    const mod = await import("./janus_view.js");
    ui.videoHandle = await mod.startAudienceVideo({ container: $("video-area"), onStats: (st) => { ui.video = st; } });
    mod.mountAudience($("video-area"));
    // choosing the WebXR view starts the one session with head tracking
    ui.videoHandle.requestXr = async () => { if (!head.on) await toggleHead(); };
  } catch (e) {
    const note = document.createElement("div");
    note.className = "placeholder";
    note.textContent = `no video (${e.message})`;
    $("video-area").replaceChildren(note);
    log(`video: ${e.message}`);
  }
}

function showLogin(why) {
  if (why) log(why, true);
  $("logout").hidden = true;
  // without a valid session the page is only the sign-in form: no control looks active
  document.body.classList.add("signed-out");
  $("login-error").textContent = why ?? "";
  const onError = (e) => { log(e, true); $("login-error").textContent = e; };
  showLoginBox({ box: $("login"), field: $("login-token"), button: $("login-go"), onError });
}

function loggedOut(why) {
  stopEverything(why);
  teleop?.close();
  $("conn").textContent = "logged out"; $("conn").className = "pill bad";
  showLogin(why);
}

async function main() {
  showContextBanner($("insecure")); // before the login: the page says why there is no gamepad
  const { session, params: hash, error } = await ensureSession();
  if (!session) { showLogin(error); return; }
  if (hash.get("view") === "3d") { location.replace("/viz/"); return; } // the printed 3D view URL
  const r = await fetch("/api/console/config");
  if (!r.ok) { showLogin(`session refused (${r.status})`); return; }
  $("logout").hidden = false;
  $("logout").onclick = async () => { await logout(); loggedOut("logged out"); };
  ui.cfg = await r.json();
  ui.role = ui.cfg.role;
  document.body.classList.toggle("readonly", ui.role !== "operator");
  $("role").textContent = ui.role === "operator" ? "operator" : "SUPERVISOR · read-only";
  $("role").className = `pill ${ui.role === "operator" ? "ok" : "warn"}`;
  mapping = loadMapping(ui.cfg.gamepad);
  pad = new GamepadInput(mapping);
  keys = new KeyboardInput();
  // one WebXR session: the video's (stereo in the headset), which also feeds head tracking
  head = new HeadTracker({
    startXrSession: (hooks) => (ui.videoHandle ? ui.videoHandle.startXr(hooks) : Promise.reject(new Error("WebXR needs the video"))),
    onResetHeading: () => { if (canCommand()) api("POST", "/api/ptu/reset-heading").then(() => log("PTU heading reset (controller)")).catch(() => {}); },
  });
  plot = new ClearancePlot($("plot"));
  remap = renderRemap($("remap-body"), { mapping, siteDefault: ui.cfg.gamepad, rawInput: () => pad.poll(ui.mode).raw,
                                         onChange: (m) => { pad.mapping = m; } });
  const label = params.get("label") || `${ui.role}-${Math.random().toString(36).slice(2, 6)}`;
  teleop = new Teleop({
    label, stillLoggedIn,
    onLoggedOut: () => loggedOut("the session has ended: log in again"),
    onWelcome: (w) => { log(`connected as ${w.label} (${w.role})${w.you_hold ? ", you have control" : ""}`); },
    onState,
    onAck: (a) => { if (a.detail && a.detail !== "stopping") log(a.detail); },
    onError: (e) => log(`server: ${e.code} ${e.detail}`, true),
    onStatus: (st) => {
      ui.connected = st === "open";
      $("conn").textContent = st === "open" ? "connected" : st;
      $("conn").className = `pill ${st === "open" ? "ok" : "bad"}`;
    },
  });
  teleop.connect();
  pad.onDisconnect = () => { log("gamepad disconnected: stopping", true); stopEverything("gamepad disconnected"); };
  keys.onRelease = () => { if (sentDeadman) stopEverything("window lost focus"); };
  document.addEventListener("visibilitychange", () => { if (document.hidden) stopEverything("tab hidden"); });
  window.addEventListener("pagehide", () => { stopEverything("page closed"); teleop.close(); });
  wireButtons();
  const frame = () => { tick(); requestAnimationFrame(frame); };
  requestAnimationFrame(frame);
  setInterval(() => { if (!document.hidden && performance.now() - lastTick > 40) tick(); }, 16);
  window.__console = { ui, teleop, head, get mapping() { return mapping; } };
  setupVideo();
  setupViz();
  setupRecorder(api, log, isOperator());
}

main().catch((e) => log(`console failed: ${e.message}`, true));

// The HUD drawn over the video (as the old system drew on its video): head orientation, mode,
// speed, a stick figure of the shoulder and elbow, the collision warning with clearance and the
// closest link, override, frame rate and RTT, lease and connection. Every text sits on a dark
// translucent plate with an outline, so it reads on bright and on dark video.
const FONT = "600 14px system-ui, sans-serif";
const SMALL = "12px system-ui, sans-serif";
const COLORS = { ok: "#3fb950", warn: "#f0b429", bad: "#ff5a4f", ovr: "#ff6ad5", fg: "#ffffff", dim: "#c9d1d9" };
const deg = (r) => (r * 180) / Math.PI;

function plate(ctx, x, y, w, h, border) {
  ctx.fillStyle = "rgba(0,0,0,0.6)";
  ctx.beginPath();
  ctx.roundRect(x, y, w, h, 6);
  ctx.fill();
  if (border) { ctx.strokeStyle = border; ctx.lineWidth = 2; ctx.stroke(); }
}

function text(ctx, s, x, y, color = COLORS.fg, font = FONT) {
  ctx.font = font;
  ctx.lineWidth = 3;
  ctx.strokeStyle = "rgba(0,0,0,0.85)";
  ctx.strokeText(s, x, y);
  ctx.fillStyle = color;
  ctx.fillText(s, x, y);
}

function lines(ctx, x, y, rows, { align = "left", border = null } = {}) {
  ctx.font = FONT;
  const w = Math.max(...rows.map(([s]) => ctx.measureText(s).width)) + 16;
  const h = rows.length * 19 + 8;
  const x0 = align === "right" ? x - w : x;
  ctx.canvas.__hudText.push(...rows.map(([s]) => s)); // what is drawn, readable (tests)
  plate(ctx, x0, y, w, h, border);
  rows.forEach(([s, c], i) => text(ctx, s, x0 + 8, y + 19 + i * 19, c));
  return h;
}

function stickFigure(ctx, x, y, q) {
  // side view of the arm plane: shoulder at the base top, positive angles move the arm down
  const w = 170, h = 120;
  plate(ctx, x, y, w, h);
  const sx = x + 45, sy = y + 62, L = 48;
  const a1 = q[1], a2 = q[1] + q[2];
  const ex = sx + L * Math.cos(a1), ey = sy + L * Math.sin(a1);
  const wx = ex + L * Math.cos(a2), wy = ey + L * Math.sin(a2);
  ctx.lineCap = "round";
  for (const [width, color] of [[9, "rgba(0,0,0,0.9)"], [5, COLORS.fg]]) {
    ctx.strokeStyle = color; ctx.lineWidth = width;
    ctx.beginPath(); ctx.moveTo(sx - 18, sy + 40); ctx.lineTo(sx, sy + 40); ctx.lineTo(sx, sy);
    ctx.lineTo(ex, ey); ctx.lineTo(wx, wy); ctx.stroke();
  }
  for (const [px, py] of [[sx, sy], [ex, ey]]) {
    ctx.fillStyle = COLORS.warn; ctx.beginPath(); ctx.arc(px, py, 4, 0, 2 * Math.PI); ctx.fill();
  }
  text(ctx, `shoulder ${deg(q[1]).toFixed(0)}°`, x + 8, y + h - 22, COLORS.dim, SMALL);
  text(ctx, `elbow ${deg(q[2]).toFixed(0)}°`, x + 8, y + h - 7, COLORS.dim, SMALL);
}

function headDial(ctx, x, y, m) {
  const w = 150, h = 120;
  plate(ctx, x - w, y, w, h);
  const cx = x - w / 2, cy = y + 55, r = 38;
  ctx.strokeStyle = "rgba(255,255,255,0.5)"; ctx.lineWidth = 1;
  ctx.beginPath(); ctx.arc(cx, cy, r, 0, 2 * Math.PI); ctx.stroke();
  const pan = m.ptu?.pan_rad ?? 0, tilt = m.ptu?.tilt_rad ?? 0;
  const dot = (yaw, pitch, color) => {
    const px = cx - (yaw / 2.8) * r, py = cy - (pitch / 0.9) * r;
    ctx.fillStyle = color; ctx.beginPath(); ctx.arc(px, py, 5, 0, 2 * Math.PI); ctx.fill();
  };
  dot(pan, tilt, COLORS.ok);
  if (m.head?.on && m.head.yaw !== null) dot(m.head.yaw, m.head.pitch, COLORS.warn);
  text(ctx, `PTU ${deg(pan).toFixed(0)}° / ${deg(tilt).toFixed(0)}°`, x - w + 8, y + h - 20, COLORS.fg, SMALL);
  const hd = m.head?.on ? (m.head.yaw === null ? "head: waiting" : `head ${deg(m.head.yaw).toFixed(0)}° / ${deg(m.head.pitch).toFixed(0)}°`) : "head tracking off";
  text(ctx, hd, x - w + 8, y + h - 6, m.head?.on ? COLORS.warn : COLORS.dim, SMALL);
}

function banner(ctx, W, y, s, color) {
  ctx.canvas.__hudText.push(s);
  ctx.font = "700 18px system-ui, sans-serif";
  const w = ctx.measureText(s).width + 28;
  plate(ctx, (W - w) / 2, y, w, 34, color);
  text(ctx, s, (W - w) / 2 + 14, y + 23, color, "700 18px system-ui, sans-serif");
}

export function drawHud(canvas, m) {
  const dpr = window.devicePixelRatio || 1;
  const W = canvas.clientWidth, H = canvas.clientHeight;
  if (canvas.width !== Math.round(W * dpr) || canvas.height !== Math.round(H * dpr)) {
    canvas.width = Math.round(W * dpr); canvas.height = Math.round(H * dpr);
  }
  const ctx = canvas.getContext("2d");
  canvas.dataset.text = (canvas.__hudText ?? []).join("\n"); // the previous frame's lines
  canvas.__hudText = [];
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  ctx.clearRect(0, 0, W, H);
  const s = m.state;
  const robot = s?.robot, guard = s?.guard;
  // top left: mode, speed, deadman
  const speed = robot ? `${Math.round(robot.speed_fraction * 100)}%` : "—";
  lines(ctx, 10, 10, [
    [`MODE ${m.mode.toUpperCase()}${m.mode === "xyz" ? ` · ${(m.frame ?? "base").toUpperCase()} FRAME` : ""}`, COLORS.fg],
    [`SPEED ${speed}`, COLORS.fg],
    [m.deadman ? "ENABLE held" : "enable released", m.deadman ? COLORS.ok : COLORS.dim],
  ]);
  // top right: link, lease, fps
  const lk = m.link;
  const degraded = m.connected && lk?.degraded;
  const link = !m.connected ? "LINK DOWN"
    : degraded ? `LINK DEGRADED · RTT ${lk.lastRttMs?.toFixed(0) ?? "—"} ms · loss ${lk.lossPct.toFixed(0)}% · state ${lk.stateAgeMs?.toFixed(0) ?? "—"} ms`
      : `LINK ok · RTT ${m.rttMs === null ? "—" : m.rttMs.toFixed(1)} ms`;
  const lease = m.role === "supervisor" ? "SUPERVISOR read-only"
    : m.lease?.you_hold ? "CONTROL: you" : `READ-ONLY · ${m.lease?.holder ? "held by " + m.lease.holder : "free"}`;
  const fps = m.video?.fps ? `VIDEO ${m.video.fps.toFixed(0)} fps` : "VIDEO —";
  lines(ctx, W - 10, 10, [
    [link, !m.connected ? COLORS.bad : degraded ? COLORS.warn : COLORS.ok],
    [lease, m.lease?.you_hold ? COLORS.ok : COLORS.warn],
    [fps, COLORS.fg],
  ], { align: "right" });
  if (robot) stickFigure(ctx, 10, H - 130, robot.q_rad);
  headDial(ctx, W - 10, H - 130, { ptu: s?.ptu, head: m.head });
  // centre: warnings, most important first
  let y = 78;
  if (!m.connected) { banner(ctx, W, y, "NO CONNECTION — arm stops (watchdog)", COLORS.bad); y += 42; }
  if (robot?.status === "stale") {
    banner(ctx, W, y, `WATCHDOG STOP: no command for ${Math.round(m.timeoutMs)} ms`, COLORS.bad); y += 42;
  }
  if (guard?.override) { banner(ctx, W, y, "OVERRIDE ACTIVE — collision stop disabled", COLORS.ovr); y += 42; }
  if (guard?.no_map) {
    const t = guard.unmapped ? "NO MAP — unmapped motion acknowledged: only known geometry is guarded"
      : "NO MAP — the arm holds: scan, go to a safe pose, or hold Unmapped";
    banner(ctx, W, y, t, COLORS.bad); y += 42;
  }
  if (guard && (guard.status === "stopped" || guard.status === "slowing")) {
    const c = guard.clearance_m === null ? "—" : `${(guard.clearance_m * 100).toFixed(1)} cm`;
    const need = `${(guard.margin_m * 100).toFixed(1)} cm`;
    const what = guard.status === "stopped" ? "COLLISION STOP" : "NEAR OBSTACLE";
    const col = guard.status === "stopped" ? COLORS.bad : COLORS.warn;
    banner(ctx, W, y, `${what}: ${c} (needs ${need}) · ${guard.closest_capsule ?? "?"}`, col); y += 42;
  }
  // never-observed space near the arm caps the speed (guard.unknown_policy): say why it is slow
  if (guard && !guard.no_map && guard.unknown_distance_m !== null && guard.unknown_distance_m !== undefined
      && guard.unknown_speed_cap < 1) {
    const d = `${(guard.unknown_distance_m * 100).toFixed(1)} cm`;
    const cap = `${Math.round(guard.unknown_speed_cap * 100)}%`;
    banner(ctx, W, y, `UNSEEN SPACE ${d} away — speed capped to ${cap}: scan it to move freely`, COLORS.warn);
    y += 42;
  }
  if (m.notice) banner(ctx, W, y, m.notice, COLORS.warn);
}

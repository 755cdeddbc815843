// Stereo video from the console over WebRTC (backend: video/service.py).
//
// startVideo({container, onStats}) negotiates two receive-only video tracks (left eye,
// right eye) with POST /api/webrtc/offer, shows them in a canvas inside `container` in one of
// the views below, reads the capture stamp in each frame's top-left corner (video/barcode.py:
// 2 rows x 32 blocks of 16 px, white = 1) for glass-to-glass latency, and calls
// onStats({fps, fps_min, latency_ms, mbps}) once a second (also posted to /api/video/stats).
//
// Views: "sbs" side by side (full screen for an HMD or a phone viewer), "left" / "right" single
// eye, "anaglyph" red/cyan composited in the canvas, and "xr" (WebXR immersive, each eye's
// image to each eye) where the browser offers it. The HUD canvas (#hud) stays on top: in the
// page views it lies over the container; in WebXR it is drawn into each eye.
// Everything is local: no CDN, no library.

const VIEWS = ["sbs", "left", "right", "anaglyph"];
const STAMP_BLOCK = 16;
const STAMP_BITS = 32;
const TIME_MOD = 2 ** 40; // capture time in 100 us units mod 2^40
const STATS_WINDOW = 10; // seconds kept for fps_min

// the session cookie goes with every same-origin request
const JSON_HEADERS = { "Content-Type": "application/json" };

function makeStampReader() {
  const c = document.createElement("canvas");
  c.width = STAMP_BITS; c.height = 2;
  const ctx = c.getContext("2d", { willReadFrequently: true });
  ctx.imageSmoothingEnabled = false;
  return (video) => {
    if (video.videoWidth < STAMP_BLOCK * STAMP_BITS) return null;
    // without smoothing, destination pixel i samples source x = 16 i + 8: the block's centre
    ctx.drawImage(video, 0, 0, STAMP_BLOCK * STAMP_BITS, STAMP_BLOCK * 2, 0, 0, STAMP_BITS, 2);
    const px = ctx.getImageData(0, 0, STAMP_BITS, 2).data;
    const words = [0, 0];
    for (let row = 0; row < 2; row++) {
      for (let i = 0; i < STAMP_BITS; i++) {
        const k = (row * STAMP_BITS + i) * 4;
        const bit = (px[k] + px[k + 1] + px[k + 2]) / 3 > 127 ? 1 : 0;
        words[row] = words[row] * 2 + bit; // stays exact below 2^53
      }
    }
    const [w0, w1] = words;
    const top = Math.floor(w1 / 256); // 24 bits: time's top 8 bits, 16-bit counter
    const bytes = [w0 >>> 24, (w0 >>> 16) & 255, (w0 >>> 8) & 255, w0 & 255,
      top >>> 16, (top >>> 8) & 255, top & 255];
    if ((w1 & 127) !== bytes.reduce((a, b) => a + b, 0) % 127) return null;
    const units = (top >>> 16) * 2 ** 32 + w0;
    const nowUnits = Math.round((performance.timeOrigin + performance.now()) * 10) % TIME_MOD;
    return { latency_ms: (((nowUnits - units) % TIME_MOD) + TIME_MOD) % TIME_MOD / 10,
      counter: top & 0xffff, eye: (w1 >>> 7) & 1 };
  };
}

function median(xs) {
  if (!xs.length) return null;
  const s = [...xs].sort((a, b) => a - b);
  return s[Math.floor(s.length / 2)];
}

// the capture stamp's rows (top 32 px) are cut off the picture: the page reads them, people
// need not see them
const CROP = STAMP_BLOCK * 2;

function drawView(ctx, view, videos, tint) {
  const [l, r] = videos;
  const w = l.videoWidth || r.videoWidth, full = l.videoHeight || r.videoHeight;
  if (!w || full <= CROP) return;
  const h = full - CROP;
  const draw = (c, v, x) => c.drawImage(v, 0, CROP, w, h, x, 0, w, h);
  const cw = view === "sbs" ? 2 * w : w;
  if (ctx.canvas.width !== cw || ctx.canvas.height !== h) { ctx.canvas.width = cw; ctx.canvas.height = h; }
  ctx.globalCompositeOperation = "copy";
  if (view === "sbs") {
    draw(ctx, l, 0);
    ctx.globalCompositeOperation = "source-over";
    draw(ctx, r, w);
  } else if (view === "left" || view === "right") {
    draw(ctx, view === "left" ? l : r, 0);
  } else { // anaglyph: red from the left eye + green and blue from the right eye
    draw(ctx, l, 0);
    ctx.globalCompositeOperation = "multiply";
    ctx.fillStyle = "#f00"; ctx.fillRect(0, 0, w, h);
    const t = tint.ctx;
    if (t.canvas.width !== w || t.canvas.height !== h) { t.canvas.width = w; t.canvas.height = h; }
    t.globalCompositeOperation = "copy"; draw(t, r, 0);
    t.globalCompositeOperation = "multiply"; t.fillStyle = "#0ff"; t.fillRect(0, 0, w, h);
    ctx.globalCompositeOperation = "lighter";
    ctx.drawImage(t.canvas, 0, 0);
  }
  ctx.globalCompositeOperation = "source-over";
}

// WebXR (frontend/xr.js): one immersive session shows each eye's image to that eye and
// tracks the head; the console starts it through handle.requestXr (head tracking included).
function toolbar(container, handle, xrAvailable) {
  const bar = document.createElement("div");
  bar.className = "video-toolbar";
  // bottom centre: the HUD uses the corners
  bar.style.cssText = "position:absolute;left:50%;transform:translateX(-50%);bottom:6px;z-index:3;display:flex;gap:4px;" +
    "opacity:0.85;font:12px system-ui,sans-serif;pointer-events:auto";
  const view = document.createElement("select");
  view.id = "video-view";
  for (const v of [...VIEWS, ...(xrAvailable ? ["xr"] : [])]) view.add(new Option(v === "xr" ? "WebXR" : v, v));
  view.value = handle.view;
  view.onchange = () => handle.setView(view.value);
  const preset = document.createElement("select");
  preset.id = "video-preset";
  for (const p of ["640x480", "800x600", "1280x720"]) preset.add(new Option(p, p));
  preset.value = handle.preset;
  preset.onchange = () => handle.setPreset(preset.value).catch((e) => console.warn("preset:", e));
  const full = document.createElement("button");
  full.textContent = "Full screen"; full.title = "full screen (side by side for an HMD)";
  full.onclick = () => (container.parentElement || container).requestFullscreen?.();
  bar.append(view, preset, full);
  container.append(bar);
  return { view, preset };
}

// the console's own peer: the page offers two recvonly m-lines, the console answers
async function offerDirect(pc, { preset }) {
  await pc.setLocalDescription(await pc.createOffer());
  await new Promise((resolve) => {
    if (pc.iceGatheringState === "complete") return resolve();
    const t = setTimeout(resolve, 1000);
    pc.addEventListener("icegatheringstatechange", () => {
      if (pc.iceGatheringState === "complete") { clearTimeout(t); resolve(); }
    });
  });
  const body = { sdp: pc.localDescription.sdp, type: "offer" };
  if (preset) body.preset = preset;
  const r = await fetch("/api/webrtc/offer", { method: "POST", headers: JSON_HEADERS, body: JSON.stringify(body) });
  if (!r.ok) throw new Error(`offer refused: ${r.status} ${await r.text()}`);
  const answer = await r.json();
  await pc.setRemoteDescription({ type: answer.type, sdp: answer.sdp });
  return answer;
}

// `signal(pc, {preset, eyeMids})`: another signaling path (frontend/janus_view.js: Janus
// offers, the page answers); it fills eyeMids [left mid, right mid] and returns {id, preset, stop?}
export async function startVideo({ container, onStats, view = "sbs", preset = null, signal = null } = {}) {
  const info = await fetch("/api/video").then((r) => (r.ok ? r.json() : null));
  if (!info) throw new Error("video is not available");
  // TURN credentials are minted for this page and lapse by themselves (video/turn.py);
  // "relay" keeps the media on the relay (video.ice_transport_policy)
  const pc = new RTCPeerConnection({ iceServers: info.ice_servers || [],
    iceTransportPolicy: info.ice_transport_policy === "relay" ? "relay" : "all" });
  const videos = [0, 1].map((eye) => {
    const v = document.createElement("video");
    v.muted = true; v.autoplay = true; v.playsInline = true; v.dataset.eye = eye ? "right" : "left";
    // decoded but not shown: the canvas shows the chosen view
    v.style.cssText = "position:absolute;left:0;top:0;width:2px;height:2px;opacity:0.01;pointer-events:none";
    return v;
  });
  const canvas = document.createElement("canvas");
  canvas.className = "video-canvas";
  const ctx = canvas.getContext("2d");
  const tint = { ctx: document.createElement("canvas").getContext("2d") };
  container.replaceChildren(canvas, ...videos);
  const readStamp = makeStampReader();
  const lat = [], counts = [0, 0], history = [];
  let stopped = false, xr = null, peerId = null, lastBytes = 0, lastDecoded = [0, 0], lastT = performance.now();

  const eyeMids = [null, null];
  const transceivers = signal ? [] : [0, 1].map(() => pc.addTransceiver("video", { direction: "recvonly" }));
  const eyeOf = (t) => (transceivers.includes(t) ? transceivers.indexOf(t) : eyeMids.indexOf(t.mid));
  pc.ontrack = (ev) => {
    const eye = eyeOf(ev.transceiver);
    if (eye < 0) return;
    try { ev.receiver.jitterBufferTarget = 0; ev.receiver.playoutDelayHint = 0; } catch { /* older */ }
    videos[eye].srcObject = new MediaStream([ev.track]);
    videos[eye].play().catch(() => {});
    const onFrame = () => {
      if (stopped) return;
      counts[eye]++;
      if (eye === 0 || !lat.length) {
        const s = readStamp(videos[eye]);
        if (s) lat.push(s.latency_ms);
      }
      videos[eye].requestVideoFrameCallback(onFrame);
    };
    videos[eye].requestVideoFrameCallback?.(onFrame);
  };

  let answer;
  try {
    answer = await (signal || offerDirect)(pc, { preset, eyeMids });
  } catch (e) { pc.close(); throw e; }
  peerId = answer.id;

  const handle = {
    view, preset: answer.preset, pc, videos, canvas,
    get peerId() { return peerId; },
    get xrSession() { return xr; },
    // the one WebXR session: {onPose, onResetHeading, onEnd} from head tracking
    async startXr(hooks = {}) {
      if (xr) return xr;
      const { startXrSession } = await import("./xr.js");
      xr = await startXrSession({ videos, hud: document.getElementById("hud"), ...hooks,
        onEnd: () => { xr = null; ui.view.value = handle.view; hooks.onEnd?.(); } });
      return xr;
    },
    // the console replaces this to start the session together with head tracking
    requestXr: null,
    setView(v) {
      if (v === "xr") {
        (handle.requestXr ? handle.requestXr() : handle.startXr()).catch((e) => console.warn("WebXR:", e));
        return;
      }
      if (!VIEWS.includes(v)) throw new Error(`unknown view ${v}`);
      handle.view = v;
    },
    async setPreset(p) {
      const res = await fetch("/api/video/preset", { method: "PUT", headers: JSON_HEADERS, body: JSON.stringify({ preset: p }) });
      if (!res.ok) throw new Error(`preset refused: ${res.status}`);
      handle.preset = p;
    },
    stop() {
      stopped = true;
      clearInterval(timer);
      answer.stop?.();
      xr?.end().catch(() => {});
      pc.close();
      container.replaceChildren();
    },
  };
  const xrAvailable = !!(navigator.xr && await navigator.xr.isSessionSupported?.("immersive-vr").catch(() => false));
  const ui = toolbar(container, handle, xrAvailable);

  const draw = () => {
    if (stopped) return;
    drawView(ctx, handle.view, videos, tint);
    requestAnimationFrame(draw);
  };
  requestAnimationFrame(draw);

  const timer = setInterval(async () => {
    const now = performance.now(), dt = (now - lastT) / 1000;
    lastT = now;
    let bytes = 0; const decoded = [0, 0];
    const report = await pc.getStats().catch(() => null);
    report?.forEach((s) => {
      if (s.type === "inbound-rtp" && s.kind === "video") {
        bytes += s.bytesReceived || 0;
        const t = pc.getTransceivers().find((x) => x.receiver.track?.id === s.trackIdentifier || x.mid === s.mid);
        const eye = t ? eyeOf(t) : -1;
        if (eye >= 0) decoded[eye] = s.framesDecoded || 0;
      }
    });
    // frames per second per eye: decoded (getStats), or presented (rVFC) if that is all we have
    const perEye = [0, 1].map((e) => (decoded[e] ? (decoded[e] - lastDecoded[e]) : counts[e]) / dt);
    lastDecoded = decoded; counts[0] = counts[1] = 0;
    const fps = (perEye[0] + perEye[1]) / 2;
    history.push(Math.min(...perEye));
    if (history.length > STATS_WINDOW) history.shift();
    const stats = {
      fps: Math.round(fps * 10) / 10,
      fps_min: Math.round(Math.min(...history) * 10) / 10,
      latency_ms: median(lat.splice(0)),
      mbps: Math.round(((bytes - lastBytes) * 8 / 1e6 / dt) * 100) / 100,
    };
    lastBytes = bytes;
    handle.stats = stats;
    // a readout on the container for tests and for pages without their own
    container.dataset.fps = String(stats.fps);
    container.dataset.latencyMs = stats.latency_ms === null ? "" : String(stats.latency_ms);
    onStats?.(stats);
    if (peerId !== null && pc.connectionState === "connected") {
      fetch("/api/video/stats", { method: "POST", headers: JSON_HEADERS, body: JSON.stringify({ id: peerId, ...stats }) }).catch(() => {});
    }
    if (ui.preset.value !== handle.preset) ui.preset.value = handle.preset;
  }, 1000);
  return handle;
}

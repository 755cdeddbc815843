// Watching through Janus (backend: video/janus.py, api/routes/janus.py).
//
// startAudienceVideo({container, onStats, layer}) asks GET /api/video how this page's role
// should watch now (`route`): "janus" -> the console joins Janus on our behalf and relays
// Janus's SDP offer (POST /api/janus/subscribe), we answer through the console
// (POST /api/janus/subscriptions/{id}/answer) and the media comes from Janus; "direct" (Janus
// not configured, unreachable, or the operator's own low-latency path) -> the console's own
// peer (video.js). A refused or failed Janus subscription falls back to direct and says so.
// The page never sees Janus's address or secrets: only SDP and the ICE servers to reach it.
// mountAudience(container) shows how many are watching and the fallback notice, if any.

import { startVideo } from "./video.js";

const JSON_HEADERS = { "Content-Type": "application/json" };
const GATHER_MS = 1000;

function gathered(pc) {
  return new Promise((resolve) => {
    if (pc.iceGatheringState === "complete") return resolve();
    const t = setTimeout(resolve, GATHER_MS);
    pc.addEventListener("icegatheringstatechange", () => {
      if (pc.iceGatheringState === "complete") { clearTimeout(t); resolve(); }
    });
  });
}

async function refusal(r) {
  const body = await r.json().catch(() => ({}));
  const err = new Error(body.detail || `${r.status}`);
  err.code = body.error || String(r.status);
  return err;
}

function janusSignal(layer, preset) {
  return async (pc, { eyeMids }) => {
    const r = await fetch("/api/janus/subscribe", { method: "POST", headers: JSON_HEADERS, body: JSON.stringify({ layer }) });
    if (!r.ok) throw await refusal(r);
    const offer = await r.json();
    const end = () => fetch(`/api/janus/subscriptions/${offer.id}`, { method: "DELETE", keepalive: true }).catch(() => {});
    try {
      if (offer.ice_servers?.length) pc.setConfiguration({ ...pc.getConfiguration(), iceServers: offer.ice_servers });
      eyeMids.splice(0, 2, ...offer.mids);
      await pc.setRemoteDescription({ type: "offer", sdp: offer.sdp });
      await pc.setLocalDescription(await pc.createAnswer());
      await gathered(pc);
      const a = await fetch(`/api/janus/subscriptions/${offer.id}/answer`, {
        method: "POST", headers: JSON_HEADERS, body: JSON.stringify({ type: "answer", sdp: pc.localDescription.sdp }) });
      if (!a.ok) throw await refusal(a);
    } catch (e) { end(); throw e; }
    return { id: offer.id, preset, route: "janus", layer: offer.layer, stop: end };
  };
}

export async function startAudienceVideo({ container, onStats, layer = "high", view = "sbs" } = {}) {
  const info = await fetch("/api/video").then((r) => (r.ok ? r.json() : null));
  if (!info) throw new Error("video is not available");
  if (info.route === "janus") {
    try {
      const handle = await startVideo({ container, onStats, view, signal: janusSignal(layer, info.preset) });
      // leaving the page ends the subscription at once (else Janus notices when ICE times out)
      addEventListener("pagehide", () => handle.stop(), { once: true });
      container.dataset.route = "janus";
      container.dataset.layer = layer;
      return handle;
    } catch (e) {
      if (e.code === "viewer_cap") throw e; // full is full: say so, do not pile onto the console
      console.warn("janus:", e.message, "- watching directly");
      container.dataset.notice = `Janus: ${e.message}; direct peer`;
    }
  }
  const handle = await startVideo({ container, onStats, view });
  container.dataset.route = "direct";
  return handle;
}

// "N watching": from GET /api/video every few seconds, with the fallback notice when Janus
// is configured but down (supervisors then share the console's own capped peers)
export function mountAudience(container, periodMs = 2000) {
  const el = document.createElement("div");
  el.id = "video-audience";
  el.style.cssText = "position:absolute;right:6px;top:6px;z-index:3;font:12px system-ui,sans-serif;" +
    "background:rgba(0,0,0,0.55);color:#eee;padding:2px 6px;border-radius:3px;pointer-events:none";
  container.append(el);
  const tick = async () => {
    const info = await fetch("/api/video").then((r) => (r.ok ? r.json() : null)).catch(() => null);
    if (!info?.audience) return;
    const a = info.audience, j = a.janus, d = a.direct;
    el.dataset.watching = String(a.watching);
    el.textContent = `${a.watching} watching (Janus ${j.operator + j.supervisor}, direct ${d.operator + d.supervisor})` +
      (info.notice ? ` - ${info.notice}` : "") + (container.dataset.notice ? ` - ${container.dataset.notice}` : "");
  };
  tick();
  const timer = setInterval(tick, periodMs);
  return () => { clearInterval(timer); el.remove(); };
}

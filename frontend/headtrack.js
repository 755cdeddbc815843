// Head tracking -> PTU target: the WebXR viewer pose in a headset, DeviceOrientation on a phone
// or tablet. "Reset heading" takes the current head yaw as looking along the arm. The target is
// clamped to the PTU limits; the caller rate-limits and the server applies a deadband too.
// In a headset there is ONE WebXR session (frontend/xr.js, started by the video): it shows the
// stereo video and feeds the pose here; ending it stops head tracking.
const wrap = (a) => Math.atan2(Math.sin(a), Math.cos(a));

export class HeadTracker {
  // startXrSession({onPose, onResetHeading, onEnd}) -> Promise<XRSession> (the video's)
  constructor({ startXrSession = null, onResetHeading = null } = {}) {
    this.startXrSession = startXrSession;
    this.onResetHeading = onResetHeading;
    this.on = false;
    this.yaw = null;   // raw head yaw / pitch (rad)
    this.pitch = null;
    this.yaw0 = 0;
    this.source = null;
    this.xrSession = null;
    this.onOrientation = (ev) => {
      if (ev.alpha === null || ev.beta === null) return;
      this.yaw = (ev.alpha * Math.PI) / 180;
      this.pitch = ((ev.beta - 90) * Math.PI) / 180; // phone held upright = level
    };
  }

  async available() {
    if (navigator.xr && (await navigator.xr.isSessionSupported("immersive-vr").catch(() => false))) return "webxr";
    if ("DeviceOrientationEvent" in window && (window.matchMedia?.("(pointer: coarse)").matches)) return "deviceorientation";
    return null;
  }

  async start() {
    const kind = await this.available();
    if (kind === null) throw new Error("no head orientation here: hold RB and use the right stick");
    if (kind === "webxr") {
      this.source = kind; this.on = true; this.needsReset = true; // poses arrive from the first frame
      try { await this.startXr(); } catch (e) { this.on = false; this.source = null; throw e; }
      return;
    } else {
      if (typeof DeviceOrientationEvent.requestPermission === "function") await DeviceOrientationEvent.requestPermission();
      window.addEventListener("deviceorientation", this.onOrientation);
    }
    this.source = kind;
    this.on = true;
    this.needsReset = true;
  }

  async startXr() {
    if (!this.startXrSession) throw new Error("WebXR needs the video: it shows the cameras in the headset");
    const session = await this.startXrSession({
      onPose: (q) => this.feedXr(q),
      onResetHeading: () => { this.reset(); this.onResetHeading?.(); },
      onEnd: () => { if (this.xrSession === session) { this.xrSession = null; this.stop(); } },
    });
    this.xrSession = session;
  }

  // the viewer's orientation quaternion (WebXR: -z forward, +y up) -> yaw, pitch
  feedXr({ x, y, z, w }) {
    if (!this.on || this.source !== "webxr") return;
    this.yaw = Math.atan2(2 * (w * y + x * z), 1 - 2 * (x * x + y * y));
    this.pitch = Math.asin(Math.max(-1, Math.min(1, 2 * (w * x - y * z))));
  }

  stop() {
    window.removeEventListener("deviceorientation", this.onOrientation);
    this.source = null;
    if (this.xrSession) { const s = this.xrSession; this.xrSession = null; s.end().catch(() => {}); }
    this.on = false;
    this.yaw = this.pitch = null;
  }

  reset() { if (this.yaw !== null) this.yaw0 = this.yaw; this.needsReset = false; }

  // -> [pan_rad, tilt_rad] within the limits, or null when there is no reading yet
  target(limits) {
    if (!this.on || this.yaw === null) return null;
    if (this.needsReset) this.reset();
    const pan = Math.max(limits.pan_min, Math.min(limits.pan_max, wrap(this.yaw - this.yaw0)));
    const tilt = Math.max(limits.tilt_min, Math.min(limits.tilt_max, this.pitch));
    return [pan, tilt];
  }
}

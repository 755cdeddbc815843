// The /ws/teleop client (protocol: backend/rigconsole/api/teleop_schema.py): versioned
// messages with sequence numbers and client timestamps, pings for the round-trip time,
// reconnect with back-off. Commands are only sent while the socket is open.
export const PROTOCOL_VERSION = 1;

export class Teleop {
  constructor({ label, onWelcome, onState, onError, onAck, onStatus, stillLoggedIn, onLoggedOut }) {
    Object.assign(this, { label, onWelcome, onState, onError, onAck, onStatus, stillLoggedIn, onLoggedOut });
    this.seq = 0;
    this.ws = null;
    this.rttMs = null;
    this.rttSamples = [];
    this.welcome = null;
    this.closedByPage = false;
    this.retryMs = 500;
    this.pings = new Map(); // seq -> sent time, until its pong (or 1 s: counted lost)
    this.pingLog = []; // [{t, lost}] over the last 10 s, for the loss figure
  }

  // the link as the operator should see it: the latest RTT (at least as long as the oldest
  // ping still unanswered has waited: a stalled link must not keep showing its last good RTT),
  // ping loss over 10 s
  linkFigures(now = performance.now()) {
    let waitingMs = 0;
    for (const [seq, t] of this.pings) {
      if (now - t > 1000) { this.pings.delete(seq); this.pingLog.push({ t, lost: true }); }
      else waitingMs = Math.max(waitingMs, now - t);
    }
    while (this.pingLog.length && now - this.pingLog[0].t > 10000) this.pingLog.shift();
    const lost = this.pingLog.filter((p) => p.lost).length;
    const last = this.lastRttMs ?? null;
    return {
      lastRttMs: last === null ? null : Math.max(last, waitingMs),
      lossPct: this.pingLog.length ? (100 * lost) / this.pingLog.length : 0,
    };
  }

  get open() { return this.ws !== null && this.ws.readyState === WebSocket.OPEN; }

  connect() {
    const proto = location.protocol === "https:" ? "wss" : "ws";
    // the session cookie authenticates the handshake (same origin); no secret in the URL
    const q = new URLSearchParams({ label: this.label || "" });
    const ws = new WebSocket(`${proto}://${location.host}/ws/teleop?${q}`);
    this.ws = ws;
    this.onStatus?.("connecting");
    ws.onopen = () => {
      this.retryMs = 500;
      this.onStatus?.("open");
      clearInterval(this.pinger);
      this.pinger = setInterval(() => {
        if (this.send("ping", { rtt_ms: this.rttMs })) this.pings.set(this.seq, performance.now());
      }, 500);
    };
    ws.onmessage = (ev) => this.dispatch(JSON.parse(ev.data));
    ws.onclose = (ev) => {
      clearInterval(this.pinger);
      this.welcome = null;
      this.onStatus?.("closed", ev);
      if (this.closedByPage) return;
      const retry = () => {
        setTimeout(() => this.connect(), this.retryMs);
        this.retryMs = Math.min(this.retryMs * 2, 5000);
      };
      // a refused handshake shows no reason: ask whether the session still holds
      (this.stillLoggedIn ? this.stillLoggedIn() : Promise.resolve(true)).then((ok) => {
        if (this.closedByPage) return;
        if (ok) retry(); else { this.closedByPage = true; this.onLoggedOut?.(); }
      });
    };
  }

  dispatch(msg) {
    if (msg.v !== PROTOCOL_VERSION) { this.onError?.({ code: "version", detail: `server speaks v${msg.v}` }); return; }
    switch (msg.type) {
      case "welcome": this.welcome = msg; this.onWelcome?.(msg); break;
      case "state": this.onState?.(msg); break;
      case "pong": this.notePong(msg); break;
      case "ack": this.onAck?.(msg); break;
      case "error": this.onError?.(msg); break;
      default: break;
    }
  }

  notePong(msg) {
    const rtt = performance.now() - msg.t_client_ms;
    if (this.pings.delete(msg.seq)) this.pingLog.push({ t: msg.t_client_ms, lost: false });
    this.rttSamples.push(rtt);
    if (this.rttSamples.length > 20) this.rttSamples.shift();
    const sorted = [...this.rttSamples].sort((a, b) => a - b);
    this.rttMs = sorted[Math.floor(sorted.length / 2)];
    this.lastRttMs = rtt;
  }

  send(type, fields = {}) {
    if (!this.open) return false;
    this.seq += 1;
    const msg = { v: PROTOCOL_VERSION, type, seq: this.seq, t_client_ms: performance.now(), ...fields };
    if (msg.rtt_ms === null) delete msg.rtt_ms;
    this.ws.send(JSON.stringify(msg));
    return true;
  }

  close() {
    this.closedByPage = true;
    clearInterval(this.pinger);
    if (this.ws) this.ws.close(1000, "page closed");
  }
}

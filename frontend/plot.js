// The clearance against the required margin over the last 30 s (a small canvas line plot).
export class ClearancePlot {
  constructor(canvas, { windowS = 30, maxM = 0.15 } = {}) {
    Object.assign(this, { canvas, windowS, maxM });
    this.samples = []; // [t_s, clearance_m | null, margin_m]
    this.lastT = -Infinity;
  }

  push(tS, clearanceM, marginM) {
    if (tS - this.lastT < 0.1) return; // 10 samples a second is plenty for 30 s
    this.lastT = tS;
    this.samples.push([tS, clearanceM, marginM]);
    while (this.samples.length && this.samples[0][0] < tS - this.windowS) this.samples.shift();
  }

  draw() {
    const c = this.canvas, dpr = window.devicePixelRatio || 1;
    const W = c.clientWidth, H = c.clientHeight;
    if (c.width !== Math.round(W * dpr)) { c.width = Math.round(W * dpr); c.height = Math.round(H * dpr); }
    const ctx = c.getContext("2d");
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, W, H);
    const pad = 30, now = this.lastT;
    const x = (t) => pad + ((t - (now - this.windowS)) / this.windowS) * (W - pad - 4);
    const y = (v) => H - 14 - (Math.min(v, this.maxM) / this.maxM) * (H - 20);
    ctx.strokeStyle = "#2a313c"; ctx.fillStyle = "#8b96a5"; ctx.font = "10px system-ui"; ctx.lineWidth = 1;
    for (const v of [0, 0.05, 0.1, 0.15]) {
      ctx.beginPath(); ctx.moveTo(pad, y(v)); ctx.lineTo(W, y(v)); ctx.stroke();
      ctx.fillText(`${(v * 100).toFixed(0)}cm`, 2, y(v) + 3);
    }
    ctx.fillText("-30 s", pad, H - 2); ctx.fillText("now", W - 24, H - 2);
    const series = (idx, color, dash) => {
      ctx.strokeStyle = color; ctx.setLineDash(dash); ctx.lineWidth = 1.6; ctx.beginPath();
      let pen = false;
      for (const s of this.samples) {
        const v = s[idx] === null ? this.maxM : s[idx]; // beyond the horizon: drawn at the top
        if (pen) ctx.lineTo(x(s[0]), y(v)); else { ctx.moveTo(x(s[0]), y(v)); pen = true; }
      }
      ctx.stroke(); ctx.setLineDash([]);
    };
    series(2, "#f0b429", [5, 3]);
    series(1, "#58a6ff", []);
    ctx.fillStyle = "#58a6ff"; ctx.fillText("clearance", W - 120, 10);
    ctx.fillStyle = "#f0b429"; ctx.fillText("required", W - 60, 10);
  }
}

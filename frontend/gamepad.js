// Gamepad API input: polled every animation frame, W3C "standard" mapping by default, the
// site's mapping from config/gamepad.toml, per-browser remaps in localStorage, per-axis
// deadzone and inversion, and a held deadman (enable) button required for any motion.
// Do not rely on `instanceof Gamepad` (a test's fake gamepad is a plain object).
const STORE_KEY = "rigconsole.gamepad.mapping.v1";

export function applyDeadzone(value, deadzone) {
  const a = Math.abs(value);
  if (!Number.isFinite(value) || a <= deadzone) return 0;
  return Math.sign(value) * Math.min(1, (a - deadzone) / (1 - deadzone));
}

const btnValue = (pad, i) => {
  const b = pad.buttons[i];
  if (b === undefined) return 0;
  return typeof b === "number" ? b : (b.value || (b.pressed ? 1 : 0));
};
const btnPressed = (pad, i) => {
  const b = pad.buttons[i];
  if (b === undefined) return false;
  return typeof b === "number" ? b > 0.5 : (b.pressed || b.value > 0.5);
};

export function channelValue(pad, ch, defaultDeadzone) {
  const dz = ch.deadzone ?? defaultDeadzone;
  let v;
  if (ch.axis !== null && ch.axis !== undefined) v = pad.axes[ch.axis] ?? 0;
  else v = btnValue(pad, ch.buttons[0]) - btnValue(pad, ch.buttons[1]);
  v = applyDeadzone(v, dz);
  return ch.invert ? -v : v;
}

export function loadMapping(siteDefault) {
  try {
    const saved = JSON.parse(localStorage.getItem(STORE_KEY) || "null");
    if (saved && saved.joint?.length === 5 && saved.xyz?.length === 5 && saved.buttons) return saved;
  } catch (_) { /* a broken entry falls back to the site default */ }
  return structuredClone(siteDefault);
}
export function saveMapping(mapping) { localStorage.setItem(STORE_KEY, JSON.stringify(mapping)); }
export function clearMapping() { localStorage.removeItem(STORE_KEY); }

export class GamepadInput {
  constructor(mapping) {
    this.mapping = mapping;
    this.index = null;
    this.prevPressed = new Set();
    this.onDisconnect = null;
    window.addEventListener("gamepadconnected", (ev) => { this.index = ev.gamepad?.index ?? 0; });
    window.addEventListener("gamepaddisconnected", () => {
      this.index = null;
      this.prevPressed.clear();
      this.onDisconnect?.();
    });
  }

  pad() {
    const pads = navigator.getGamepads ? navigator.getGamepads() : [];
    if (this.index !== null && pads[this.index]?.connected) return pads[this.index];
    for (const p of pads) if (p && p.connected) { this.index = p.index; return p; }
    return null;
  }

  // -> {connected, id, deadman, axes(mode) [5], ptuHeld, ptu [pan, tilt], pressed, released, raw}
  poll(mode) {
    const pad = this.pad();
    const none = { connected: false, id: "", deadman: false, axes: [0, 0, 0, 0, 0], ptuHeld: false,
                   ptu: [0, 0], pressed: new Set(), released: new Set(), raw: null };
    if (!pad) {
      if (this.prevPressed.size) { none.released = this.prevPressed; this.prevPressed = new Set(); }
      return none;
    }
    const m = this.mapping;
    const dz = m.deadzone;
    const axes = m[mode].map((ch) => channelValue(pad, ch, dz));
    const down = new Set();
    for (const [action, idx] of Object.entries(m.buttons)) if (btnPressed(pad, idx)) down.add(action);
    const pressed = new Set([...down].filter((a) => !this.prevPressed.has(a)));
    const released = new Set([...this.prevPressed].filter((a) => !down.has(a)));
    this.prevPressed = down;
    const ptuHeld = btnPressed(pad, m.ptu_button);
    return {
      connected: true, id: pad.id, mapping: pad.mapping,
      deadman: btnPressed(pad, m.deadman_button),
      axes: ptuHeld ? axes.map((v, i) => (this.usesPtuAxes(m[mode][i]) ? 0 : v)) : axes,
      ptuHeld,
      ptu: [channelValue(pad, m.ptu_pan, dz), channelValue(pad, m.ptu_tilt, dz)],
      pressed, released,
      raw: { axes: [...pad.axes], buttons: pad.buttons.map((b, i) => btnValue(pad, i)) },
    };
  }

  usesPtuAxes(ch) {
    const m = this.mapping;
    return ch.axis !== null && ch.axis !== undefined && (ch.axis === m.ptu_pan.axis || ch.axis === m.ptu_tilt.axis);
  }
}

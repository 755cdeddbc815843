// Keyboard fallback for development: hold Space as the deadman; W/S A/D I/K U/O J/L drive the
// five channels; single keys trigger the console's actions. Losing focus releases every key.
const CHANNEL_KEYS = [["KeyA", "KeyD"], ["KeyW", "KeyS"], ["KeyI", "KeyK"], ["KeyU", "KeyO"], ["KeyJ", "KeyL"]];
// channel i = (+key - -key); the pairs are [negative, positive] as laid out on the keyboard
const SIGN = [[1, -1], [-1, 1], [-1, 1], [1, -1], [-1, 1]];
export const KEY_ACTIONS = {
  KeyM: "mode", Equal: "speed_up", Minus: "speed_down", KeyG: "gripper", Escape: "stop",
  KeyP: "scan_position", Digit1: "main_scan", Digit2: "local_scan", KeyN: "load_map",
  KeyV: "override", KeyN: "unmapped", KeyH: "reset_heading", KeyT: "head_tracking",
};

export class KeyboardInput {
  constructor() {
    this.down = new Set();
    this.prev = new Set();
    this.onRelease = null;
    const editable = (el) => el && (el.tagName === "INPUT" || el.tagName === "TEXTAREA" || el.isContentEditable);
    window.addEventListener("keydown", (ev) => {
      if (editable(ev.target)) return;
      if (ev.code === "Space" || ev.code in KEY_ACTIONS) ev.preventDefault();
      this.down.add(ev.code);
    });
    window.addEventListener("keyup", (ev) => this.down.delete(ev.code));
    window.addEventListener("blur", () => { this.down.clear(); this.onRelease?.(); });
  }

  poll() {
    const axes = CHANNEL_KEYS.map(([a, b], i) =>
      (this.down.has(a) ? SIGN[i][0] : 0) + (this.down.has(b) ? SIGN[i][1] : 0));
    const actions = new Set();
    for (const [code, action] of Object.entries(KEY_ACTIONS)) if (this.down.has(code)) actions.add(action);
    const pressed = new Set([...actions].filter((a) => !this.prev.has(a)));
    const released = new Set([...this.prev].filter((a) => !actions.has(a)));
    this.prev = actions;
    return { deadman: this.down.has("Space"), axes, pressed, released };
  }
}

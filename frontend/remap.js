// The remap panel: axes and buttons per channel and action, inversion and deadzone; "learn"
// takes the next moved axis or pressed button. Saved in this browser's localStorage.
import { saveMapping, clearMapping } from "./gamepad.js";

export function renderRemap(root, { mapping, siteDefault, rawInput, onChange }) {
  let learning = null; // {apply(raw) -> bool}
  const el = (tag, attrs = {}, ...kids) => {
    const e = document.createElement(tag);
    Object.entries(attrs).forEach(([k, v]) => (k === "text" ? (e.textContent = v) : e.setAttribute(k, v)));
    kids.forEach((k) => e.append(k));
    return e;
  };
  const source = (ch) => (ch.axis !== null && ch.axis !== undefined ? `axis ${ch.axis}` : `buttons ${ch.buttons[0]}−${ch.buttons[1]}`);

  function learnAxis(ch, btn) {
    const base = rawInput()?.axes ?? [];
    btn.textContent = "move an axis…";
    learning = { apply(raw) {
      const i = raw.axes.findIndex((v, k) => Math.abs(v - (base[k] ?? 0)) > 0.6);
      if (i < 0) return false;
      ch.axis = i; ch.buttons = null; return true;
    } };
  }
  function learnButton(set, btn) {
    btn.textContent = "press a button…";
    learning = { apply(raw) {
      const i = raw.buttons.findIndex((v) => v > 0.5);
      if (i < 0) return false;
      set(i); return true;
    } };
  }
  function draw() {
    root.replaceChildren();
    for (const mode of ["joint", "xyz"]) {
      const t = el("table", {}, el("tr", {}, el("th", { text: `${mode} channel` }), el("th", { text: "source" }),
        el("th", { text: "" }), el("th", { text: "invert" }), el("th", { text: "deadzone" })));
      mapping[mode].forEach((ch) => {
        const learn = el("button", { text: "learn" });
        learn.onclick = () => learnAxis(ch, learn);
        const inv = el("input", { type: "checkbox" });
        inv.checked = !!ch.invert;
        inv.onchange = () => { ch.invert = inv.checked; commit(); };
        const dz = el("input", { type: "number", min: "0", max: "0.9", step: "0.01" });
        dz.value = ch.deadzone ?? mapping.deadzone;
        dz.onchange = () => { ch.deadzone = Math.max(0, Math.min(0.9, +dz.value)); commit(); };
        t.append(el("tr", {}, el("td", { text: ch.name }), el("td", { text: source(ch) }), el("td", {}, learn), el("td", {}, inv), el("td", {}, dz)));
      });
      root.append(t);
    }
    const bt = el("table", {}, el("tr", {}, el("th", { text: "function" }), el("th", { text: "button" }), el("th", { text: "" })));
    const rows = [["deadman (hold)", () => mapping.deadman_button, (i) => (mapping.deadman_button = i)],
                  ["PTU stick (hold)", () => mapping.ptu_button, (i) => (mapping.ptu_button = i)],
                  ...Object.keys(mapping.buttons).map((a) => [a, () => mapping.buttons[a], (i) => (mapping.buttons[a] = i)])];
    for (const [name, get, set] of rows) {
      const learn = el("button", { text: "learn" });
      learn.onclick = () => learnButton(set, learn);
      bt.append(el("tr", {}, el("td", { text: name }), el("td", { text: String(get()) }), el("td", {}, learn)));
    }
    root.append(bt);
    const reset = el("button", { text: "Reset to site default" });
    reset.onclick = () => { clearMapping(); Object.assign(mapping, structuredClone(siteDefault)); onChange(mapping); draw(); };
    root.append(el("p", {}, reset, " saved in this browser; the site default is config/gamepad.toml"));
  }
  function commit() { saveMapping(mapping); onChange(mapping); }
  draw();
  return {
    feed(raw) {
      if (learning && raw && learning.apply(raw)) { learning = null; commit(); draw(); }
    },
  };
}

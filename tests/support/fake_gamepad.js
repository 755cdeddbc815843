// WEBSTACK.md R6: a fake standard gamepad, injected before the page's scripts. Tests drive it
// with __fakeGamepad.connect() / .set({axes, buttons}) / .disconnect().
(() => {
  const st = { connected: false, axes: [0, 0, 0, 0], buttons: new Array(17).fill(0), timestamp: 0 };
  const ID = "Fake Xbox 360 Controller (STANDARD GAMEPAD Vendor: 045e Product: 028e)";
  const snap = () => Object.freeze({ id: ID, index: 0, connected: st.connected, mapping: "standard",
    timestamp: st.timestamp, axes: Object.freeze(st.axes.slice()),
    buttons: Object.freeze(st.buttons.map((v) => Object.freeze({ pressed: v > 0.5, touched: v > 0, value: v }))) });
  Object.defineProperty(Navigator.prototype, "getGamepads", { configurable: true, writable: true,
    value() { return [st.connected ? snap() : null, null, null, null]; } });
  const fire = (type) => { const ev = new Event(type); // NOT new GamepadEvent(...)
    Object.defineProperty(ev, "gamepad", { value: snap() }); window.dispatchEvent(ev); };
  window.__fakeGamepad = {
    connect() { st.connected = true; st.timestamp = performance.now(); fire("gamepadconnected"); },
    disconnect() { st.connected = false; fire("gamepaddisconnected"); },
    set({ axes, buttons } = {}) { axes && axes.forEach((v, i) => (st.axes[i] = v));
      buttons && Object.entries(buttons).forEach(([i, v]) => (st.buttons[+i] = +v)); st.timestamp = performance.now(); },
  };
})();

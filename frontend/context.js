// The page knows its context: the Gamepad API, WebXR and DeviceOrientation exist only in a
// secure context (HTTPS, or localhost). Anywhere else the console says so, prominently, and
// what to do; the keyboard (hold Space) still drives, since it needs no secure context.
export function secureContext() {
  return window.isSecureContext === true;
}

export function showContextBanner(box) {
  if (secureContext()) { box.hidden = true; return false; }
  const https = `https://${location.host}${location.pathname}`;
  box.replaceChildren();
  const title = document.createElement("strong");
  title.textContent = "Not a secure connection: gamepad, headset (WebXR) and phone orientation are unavailable.";
  const how = document.createElement("span");
  how.textContent = ` The browser offers them only over HTTPS (or on localhost). Open ${https} — start the console with `
    + "`rigconsole serve --self-signed HOST` or `--certfile/--keyfile`, or put it behind a TLS reverse proxy (README: Remote operation). "
    + "Keyboard driving still works: hold Space and use W/S A/D I/K U/O J/L.";
  box.append(title, how);
  box.hidden = false;
  return true;
}

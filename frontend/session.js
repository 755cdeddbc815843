// Login for every page. The printed URLs carry the token after '#' (a fragment never leaves
// the browser: no request line, no log, no Referer). The page exchanges it once for an
// HttpOnly, SameSite=Strict session cookie (POST /api/session), clears it from the address bar,
// and from then on every request and WebSocket carries only the cookie. No token is stored.

function takeHashToken() {
  const params = new URLSearchParams(location.hash.slice(1));
  const token = params.get("token");
  if (token === null) return { token: null, params };
  params.delete("token");
  const rest = params.toString();
  // before anything else can fail: the token leaves the address bar and the history entry
  history.replaceState(null, "", `${location.pathname}${location.search}${rest ? `#${rest}` : ""}`);
  return { token, params };
}

// POST /api/session with the token in the body; the answer is {role, id, expires_at, ...}.
export async function login(token) {
  const r = await fetch("/api/session", {
    method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify({ token }),
  });
  if (!r.ok) throw new Error(`token refused (${r.status})`);
  return r.json();
}

// The current session: from '#token=' if the URL has one, else the cookie; null if neither.
// Returns {session, params (the rest of the hash), error}.
export async function ensureSession() {
  sessionStorage.removeItem("rigconsole.token"); // where older pages kept the token
  const { token, params } = takeHashToken();
  if (token) {
    try { return { session: await login(token), params, error: null }; }
    catch (e) { return { session: null, params, error: e.message }; }
  }
  const r = await fetch("/api/session");
  return { session: r.ok ? await r.json() : null, params, error: null };
}

export async function logout() {
  await fetch("/api/session", { method: "DELETE" }).catch(() => {});
}

// Whether the session still holds (a WebSocket refused at the handshake shows no reason).
export async function stillLoggedIn() {
  try { return (await fetch("/api/session")).status !== 401; } catch (_) { return true; }
}

// Wire a login box (a password field and a button): log in, then reload the page.
export function showLoginBox({ box, field, button, onError }) {
  box.hidden = false;
  const go = async () => {
    const t = field.value.trim();
    if (!t) return;
    field.value = "";
    try { await login(t); location.reload(); } catch (e) { onError?.(e.message); }
  };
  button.onclick = go;
  field.onkeydown = (ev) => { if (ev.key === "Enter") go(); };
  field.focus();
}

// The flight recorder's control on the operator page: recording on/off, a marker ("something
// happened here"), and what is being written. REST: GET/PUT /api/recording,
// POST /api/recording/markers (operators; supervisors see the status only).
const $ = (id) => document.getElementById(id);

function show(st) {
  const on = !!st.active;
  $("rec-toggle").textContent = on ? "Recording: on" : "Recording: off";
  $("rec-toggle").classList.toggle("active", on);
  $("rec-marker").disabled = !on;
  const mb = (st.file_bytes / 1e6).toFixed(1);
  $("rec-status").textContent = on && st.file ? `${st.file} · ${mb} MB${st.dropped ? ` · ${st.dropped} dropped` : ""}` : "off";
}

export function setupRecorder(api, log, isOperator) {
  if (!$("rec-toggle")) return;
  let state = { active: false, file_bytes: 0 };
  const refresh = async () => {
    try { state = await api("GET", "/api/recording"); show(state); } catch (_) { /* logged by api() */ }
  };
  $("rec-toggle").onclick = async () => {
    state = await api("PUT", "/api/recording", { active: !state.active });
    show(state);
    log(state.active ? "recording started" : "recording stopped");
  };
  $("rec-marker").onclick = async () => {
    const label = prompt("Marker: what happened here?", "something happened here");
    if (!label) return;
    const m = await api("POST", "/api/recording/markers", { label: label.slice(0, 200) });
    log(`marker in ${m.file}: ${m.label}`);
  };
  if (!isOperator) { $("rec-toggle").disabled = true; $("rec-marker").disabled = true; }
  refresh();
  setInterval(() => { if (!document.hidden) refresh(); }, 2000);
}

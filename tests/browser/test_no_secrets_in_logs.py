"""Tokens never reach a log (issue 13): a real uvicorn server with its access log on, a full
browser session on the operator page (login by '#token=', the teleop and state WebSockets, the
3D view iframe and its WebSocket, REST calls, a ticket, an old client's '?token='), then
neither token, nor the session secret, nor the ticket appears in the log."""

from __future__ import annotations

from pathlib import Path

import pytest

from support.app import OPERATOR, SUPERVISOR, settings, wait_for
from support.browser import chromium, live_server

pytestmark = pytest.mark.browser

TICKET_SOCKET = """async () => {
  const t = await (await fetch('/api/session/ticket', {method: 'POST'})).json();
  await new Promise((resolve, reject) => {
    const ws = new WebSocket(`ws://${location.host}/ws/state?ticket=${t.ticket}`);
    ws.onmessage = () => { ws.close(); resolve(); };
    ws.onerror = () => reject(new Error('ticket socket refused'));
  });
  return t.ticket;
}"""


@pytest.mark.timeout(300)
def test_no_token_session_secret_or_ticket_in_a_real_servers_logs(tmp_path: Path) -> None:
    log_file = tmp_path / "server.log"
    # a loaded machine can take longer than the default 30 s from ticket to handshake
    slow = tmp_path / "slow.toml"
    slow.write_text("[sessions]\nticket_ttl_s = 300\n")
    quiet = settings(tmp_path, time_scale=10.0, config_file=slow).model_copy(
        update={"video": False}
    )
    with live_server(quiet, log_file=log_file) as (base, app), chromium() as ctx:
        page = ctx.new_page()
        page.goto(f"{base}/?label=alice#token={OPERATOR}")
        page.wait_for_function("window.__console && window.__console.ui.state !== null")
        assert "token" not in page.evaluate("location.href")  # the hash was cleared
        page.wait_for_function(
            "!document.getElementById('viz').hidden", timeout=30_000
        )  # the 3D view's page loaded in the iframe
        viewers = app.state.viz.server.get_clients
        wait_for(lambda: len(viewers()) >= 1, timeout_s=60)  # its WebSocket reached viser
        page.evaluate("document.getElementById('viz').src = 'about:blank'")  # free the CPU
        stop = "fetch('/api/robot/stop', {method: 'POST'}).then(r => r.status)"
        assert page.evaluate(stop) == 200  # a REST command with the page's session cookie
        ticket = page.evaluate(TICKET_SOCKET)
        old_client = f"fetch('/api/state?token={SUPERVISOR}', {{credentials: 'omit'}})"
        status = page.evaluate(f"{old_client}.then(r => r.status)")
        assert status == 401  # an old client's URL token: refused, and not logged either
        secrets = [c["value"] for c in ctx.cookies() if c["name"] == "rigconsole_session"]
        assert secrets and all(len(s) >= 40 for s in secrets)
        page.close()
        view = ctx.new_page()  # the printed 3D view URL: log in, then the view full screen
        view.goto(f"{base}/#token={SUPERVISOR}&view=3d")
        view.wait_for_url(f"{base}/viz/", timeout=30_000)
        view.close()
    text = log_file.read_text(encoding="utf-8")
    # the log is really on: page, REST and both kinds of WebSocket lines are in it
    for seen in (
        '"GET /?label=alice HTTP',
        "/api/console/config",
        "/api/robot/stop",
        "/ws/teleop",
        "/viz",
    ):
        assert seen in text, seen
    assert '"WebSocket /ws/state' in text
    for secret in (OPERATOR, SUPERVISOR, ticket, *secrets):
        assert secret not in text

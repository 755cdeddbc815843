"""Sessions instead of tokens in URLs (issue 13): login, cookie, tickets, logout, listing and
revocation, Origin checks, and authentication before the body is read."""

from __future__ import annotations

import asyncio
import json
import logging
import time
from collections.abc import Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from rigconsole.app import create_app, effective_config
from support.app import OP, OPERATOR, SUP, SUPERVISOR, settings

COOKIE = "rigconsole_session"
JSON = {"Content-Type": "application/json"}


class FakeClock:
    def __init__(self) -> None:
        self.t = 1_800_000_000.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture(scope="module")
def clock() -> FakeClock:
    return FakeClock()


@pytest.fixture(scope="module")
def app(tmp_path_factory: pytest.TempPathFactory, clock: FakeClock) -> Iterator[Any]:
    s = settings(tmp_path_factory.mktemp("sessions")).model_copy(update={"video": False})
    cfg = effective_config(s)
    cfg = cfg.model_copy(
        update={
            "sessions": cfg.sessions.model_copy(
                update={"allowed_origins": ["https://console.example:8443"]}
            )
        }
    )
    application = create_app(s, config=cfg, session_clock=clock)
    with TestClient(application):  # the lifespan: the rig, the event log
        yield application


@pytest.fixture
def client(app: Any) -> Iterator[TestClient]:
    """A fresh browser: its own cookie jar (no ``with``: the module's lifespan serves it)."""
    c = TestClient(app)
    yield c
    c.close()


def login(client: TestClient, token: str = OPERATOR) -> dict[str, Any]:
    r = client.post("/api/session", json={"token": token})
    assert r.status_code == 200, r.text
    return r.json()  # type: ignore[no-any-return]


def events(client: TestClient, kind: str) -> list[dict[str, Any]]:
    r = client.get(f"/api/events?kind={kind}&limit=1000", headers=SUP)
    return r.json()["events"]  # type: ignore[no-any-return]


# ---- no long-lived token in a URL -----------------------------------------------------------
def test_token_in_the_query_is_refused_for_rest_websockets_and_the_3d_view(
    client: TestClient,
) -> None:
    r = client.get(f"/api/state?token={SUPERVISOR}")
    assert r.status_code == 401 and "URL" in r.json()["detail"]
    assert client.get(f"/viz/?token={SUPERVISOR}").status_code == 401
    for path in ("/ws/teleop", "/ws/state", "/viz"):
        with (
            pytest.raises(WebSocketDisconnect) as exc,
            client.websocket_connect(f"{path}?token={OPERATOR}") as ws,
        ):
            ws.receive_json()
        assert exc.value.code == 4401, path


def test_bearer_header_keeps_working_for_programs(client: TestClient) -> None:
    assert client.get("/api/state", headers=SUP).status_code == 200
    with client.websocket_connect("/ws/state", headers=OP) as ws:
        assert "robot" in ws.receive_json()


# ---- login, cookie, logout ------------------------------------------------------------------
def test_login_sets_an_httponly_samesite_strict_cookie_and_answers_role_and_expiry(
    client: TestClient, clock: FakeClock
) -> None:
    r = client.post("/api/session", json={"token": SUPERVISOR})
    assert r.status_code == 200
    body = r.json()
    assert body["role"] == "supervisor" and body["via"] == "session"
    assert body["expires_in_s"] == pytest.approx(12 * 3600)
    assert body["expires_at"].startswith(time.strftime("%Y-%m-%d", time.gmtime(clock.t + 43200)))
    cookie = r.headers["set-cookie"].lower()
    assert "httponly" in cookie and "samesite=strict" in cookie and "max-age=43200" in cookie
    assert "path=/" in cookie and "secure" not in cookie  # plain http
    assert SUPERVISOR not in r.headers["set-cookie"]  # the cookie holds a session secret


def test_login_takes_the_token_from_the_bearer_header_too(client: TestClient) -> None:
    r = client.post("/api/session", headers=OP)
    assert r.status_code == 200 and r.json()["role"] == "operator"


def test_login_with_an_unknown_token_is_refused_and_logged(client: TestClient) -> None:
    before = len(events(client, "login_failed"))
    r = client.post("/api/session", json={"token": "not-a-token-at-all"})
    assert r.status_code == 401 and COOKIE not in r.headers.get("set-cookie", "")
    assert r.json() == {"error": "unauthorized", "detail": "unknown token"}
    assert client.post("/api/session", json={"token": 12345}).status_code == 422
    assert len(events(client, "login_failed")) == before + 1


def test_cookie_is_secure_when_served_over_tls(app: Any) -> None:
    tls = TestClient(app, base_url="https://console.test")
    r = tls.post("/api/session", json={"token": OPERATOR})
    assert r.status_code == 200 and "secure" in r.headers["set-cookie"].lower()


def test_session_cookie_works_for_rest_and_websockets(client: TestClient) -> None:
    assert client.get("/api/state").status_code == 401
    login(client, SUPERVISOR)
    assert client.get("/api/state").status_code == 200
    me = client.get("/api/session").json()
    assert me["role"] == "supervisor" and me["via"] == "session" and me["id"]
    with client.websocket_connect("/ws/state") as ws:
        assert "robot" in ws.receive_json()
    with client.websocket_connect("/ws/teleop?label=sue") as ws:
        assert ws.receive_json()["role"] == "supervisor"
    assert client.post("/api/robot/stop").status_code == 403  # still read-only


def test_logout_ends_the_session(client: TestClient) -> None:
    me = login(client)
    assert client.get("/api/state").status_code == 200
    r = client.delete("/api/session")
    assert r.status_code == 204 and 'rigconsole_session=""' in r.headers["set-cookie"]
    listed = client.get("/api/sessions", headers=OP).json()["sessions"]
    assert me["id"] not in [s["id"] for s in listed]
    assert client.get("/api/state").status_code == 401
    assert any(e["data"].get("session") == me["id"] for e in events(client, "logout"))


def test_session_expires_on_the_injected_clock(client: TestClient, clock: FakeClock) -> None:
    login(client)
    clock.t += 12 * 3600 - 1
    assert client.get("/api/state").status_code == 200
    clock.t += 2
    r = client.get("/api/state")
    assert r.status_code == 401 and "log in again" in r.json()["detail"]


# ---- listing and revocation -----------------------------------------------------------------
def test_operator_lists_and_revokes_sessions_and_a_supervisor_cannot(
    client: TestClient, app: Any
) -> None:
    other = TestClient(app)
    victim = login(other, SUPERVISOR)
    secret = other.cookies[COOKIE]
    assert client.get("/api/sessions", headers=SUP).status_code == 403
    assert client.delete(f"/api/sessions/{victim['id']}", headers=SUP).status_code == 403
    listing = client.get("/api/sessions", headers=OP)
    assert listing.status_code == 200 and secret not in listing.text
    mine = [s for s in listing.json()["sessions"] if s["id"] == victim["id"]]
    assert len(mine) == 1
    assert set(mine[0]) == {"id", "role", "created_at", "last_seen_at", "expires_at", "client"}
    assert mine[0]["role"] == "supervisor" and mine[0]["client"].startswith("testclient")
    assert client.delete(f"/api/sessions/{victim['id']}", headers=OP).status_code == 204
    assert other.get("/api/state").status_code == 401
    again = client.delete(f"/api/sessions/{victim['id']}", headers=OP)
    assert again.status_code == 404 and again.json()["error"] == "not_found"
    assert any(e["data"].get("session") == victim["id"] for e in events(client, "session_revoked"))


def test_revoking_a_session_closes_its_open_websocket(client: TestClient) -> None:
    me = login(client)
    with client.websocket_connect("/ws/state") as ws:
        ws.receive_json()
        assert client.delete(f"/api/sessions/{me['id']}", headers=OP).status_code == 204
        with pytest.raises(WebSocketDisconnect) as exc:
            for _ in range(100):
                ws.receive_json()
        assert exc.value.code == 4401


# ---- tickets --------------------------------------------------------------------------------
def test_ticket_opens_one_websocket_once(client: TestClient) -> None:
    r = client.post("/api/session/ticket", headers=OP)
    assert r.status_code == 200 and r.json()["expires_in_s"] == 30.0
    ticket = r.json()["ticket"]
    with client.websocket_connect(f"/ws/teleop?ticket={ticket}&label=t") as ws:
        assert ws.receive_json()["role"] == "operator"
    with (
        pytest.raises(WebSocketDisconnect) as exc,
        client.websocket_connect(f"/ws/teleop?ticket={ticket}") as ws,
    ):
        ws.receive_json()
    assert exc.value.code == 4401
    unused = client.post("/api/session/ticket", headers=OP).json()["ticket"]
    assert client.get(f"/api/state?ticket={unused}").status_code == 401  # WebSockets only


def test_ticket_expires_on_the_injected_clock(client: TestClient, clock: FakeClock) -> None:
    login(client, SUPERVISOR)
    ticket = client.post("/api/session/ticket").json()["ticket"]
    clock.t += 31
    with (
        pytest.raises(WebSocketDisconnect) as exc,
        client.websocket_connect(f"/ws/state?ticket={ticket}") as ws,
    ):
        ws.receive_json()
    assert exc.value.code == 4401


# ---- Origin ---------------------------------------------------------------------------------
def test_websocket_from_a_foreign_origin_is_refused_logged_and_an_event(
    client: TestClient, caplog: pytest.LogCaptureFixture
) -> None:
    login(client)
    before = len(events(client, "ws_origin_refused"))
    caplog.set_level(logging.WARNING, logger="rigconsole.api.gate")
    for path in ("/ws/teleop", "/ws/state", "/viz"):
        with (
            pytest.raises(WebSocketDisconnect) as exc,
            client.websocket_connect(path, headers={"Origin": "http://evil.example"}) as ws,
        ):
            ws.receive_json()
        assert exc.value.code == 4403, path
    assert sum("evil.example" in rec.getMessage() for rec in caplog.records) == 3
    new = events(client, "ws_origin_refused")[before:]
    assert len(new) == 3 and new[0]["data"]["origin"] == "http://evil.example"


def test_websocket_from_the_served_or_a_configured_origin_is_accepted(client: TestClient) -> None:
    login(client, SUPERVISOR)
    for origin in ("http://testserver", "https://console.example:8443"):
        with client.websocket_connect("/ws/state", headers={"Origin": origin}) as ws:
            assert "robot" in ws.receive_json()


def test_cookie_request_that_changes_something_from_a_foreign_origin_is_403(
    client: TestClient,
) -> None:
    login(client)
    r = client.post("/api/robot/stop", headers={"Origin": "http://evil.example"})
    assert r.status_code == 403 and r.json()["error"] == "forbidden"
    assert (
        client.post("/api/robot/stop", headers={"Origin": "http://testserver"}).status_code == 200
    )
    evil_login = client.post(
        "/api/session", json={"token": OPERATOR}, headers={"Origin": "http://evil.example"}
    )
    assert evil_login.status_code == 403


# ---- authentication before the body ---------------------------------------------------------
def test_malformed_json_without_credentials_is_401_not_422(client: TestClient) -> None:
    for path in ("/api/robot/jog", "/api/plans", "/api/scans"):
        r = client.post(path, content=b'{"mode": "joint", "velo', headers=JSON)
        assert r.status_code == 401 and r.json()["error"] == "unauthorized", path
    bad = client.post("/api/robot/jog", content=b"{", headers={**OP, **JSON})
    assert bad.status_code == 422  # with a token, the body is parsed and refused


def test_big_body_without_credentials_is_refused_before_it_is_read(app: Any) -> None:
    """A 50 MB Content-Length, and a client that never sends the body: 401 at once."""
    sent: list[dict[str, Any]] = []
    body_asked = asyncio.Event()

    async def receive() -> dict[str, Any]:
        body_asked.set()
        await asyncio.sleep(3600)  # the body never comes
        return {"type": "http.disconnect"}

    async def send(message: dict[str, Any]) -> None:
        sent.append(message)

    scope = {
        "type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": "POST",
        "scheme": "http", "path": "/api/scans/import", "raw_path": b"/api/scans/import",
        "query_string": b"", "root_path": "", "client": ("127.0.0.1", 5000),
        "server": ("127.0.0.1", 8000),
        "headers": [(b"host", b"127.0.0.1:8000"), (b"content-type", b"text/plain"),
                    (b"content-length", str(50 * 1024 * 1024).encode())],
    }  # fmt: skip

    async def run() -> float:
        t0 = time.perf_counter()
        await asyncio.wait_for(app(scope, receive, send), timeout=5)
        return time.perf_counter() - t0

    elapsed = asyncio.run(run())
    assert elapsed < 1.0 and not body_asked.is_set()
    assert sent[0]["type"] == "http.response.start" and sent[0]["status"] == 401
    assert json.loads(sent[1]["body"])["error"] == "unauthorized"


# ---- which pages are public -----------------------------------------------------------------
def test_only_the_login_page_assets_docs_and_health_answer_without_credentials(
    client: TestClient,
) -> None:
    for path in ("/", "/static/console.css", "/static/plans.html", "/docs", "/openapi.json"):
        assert client.get(path).status_code == 200, path
    assert client.get("/api/health").status_code == 200
    for path in ("/state-view", "/api/sessions", "/api/session", "/viz/", "/no/such/page"):
        assert client.get(path).status_code == 401, path
    assert client.get("/state-view", headers=OP).status_code == 404  # the stale page is gone


def test_docs_page_loads_swagger_ui_from_the_console_not_a_cdn(client: TestClient) -> None:
    page = client.get("/docs").text
    assert "/static/vendor/swagger-ui/swagger-ui-bundle.js" in page and "https://" not in page
    for asset in ("swagger-ui-bundle.js", "swagger-ui.css", "LICENSE"):
        assert client.get(f"/static/vendor/swagger-ui/{asset}").status_code == 200
    assert client.get("/redoc").status_code == 401  # not served (401: not a public path)

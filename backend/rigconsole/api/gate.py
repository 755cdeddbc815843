"""Authentication at the door: a pure ASGI middleware in front of every route.

- **Before the body.** A request to a protected route without valid credentials gets 401
  ``{"error": "unauthorized", "detail"}`` before a byte of its body is read or parsed.
  Credentials are ``Authorization: Bearer <token>`` or the session cookie (api/sessions.py);
  WebSockets may also bring a single-use ``?ticket=``. ``?token=`` is never accepted.
- **Secrets out of URLs.** ``token`` and ``ticket`` query parameters are removed from the
  scope before anything else sees it, so neither the routes nor uvicorn's access log (which
  prints the scope's query string) ever holds one.
- **Origin.** A browser WebSocket must come from the console's own origin (scheme, host and
  port of the request) or one in ``sessions.allowed_origins``; others are refused with close
  code 4403, a logged reason and an event. No ``Origin`` (a program with a Bearer token) is
  allowed. Cookie-authenticated requests that change something get the same check (403).
- **Revocation reaches open sockets.** A WebSocket opened with a session (cookie or ticket)
  is closed with 4401 at its next message in or out once that session is revoked or expired.

The role checks per route (operator vs supervisor) stay in api/deps.py; they read the
:class:`Principal` this middleware puts in ``scope["state"]``.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable
from typing import Any
from urllib.parse import parse_qsl, urlencode, urlsplit

from starlette.requests import HTTPConnection
from starlette.responses import JSONResponse
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from rigconsole.api.auth import Principal, TokenAuth, bearer_token
from rigconsole.api.sessions import COOKIE, SessionStore

log = logging.getLogger(__name__)

# answered without credentials: the login page and its assets, liveness, the API description
# (it holds no secret and a client needs it to find the login route), login and logout
PUBLIC_PATHS = frozenset({"/", "/api/health", "/docs", "/openapi.json"})
PUBLIC_PREFIXES = ("/static/",)
PUBLIC_ROUTES = frozenset({("POST", "/api/session"), ("DELETE", "/api/session")})
SECRET_PARAMS = frozenset({"token", "ticket"})
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
_DEFAULT_PORT = {"http": 80, "https": 443}

Reporter = Callable[[str, str, dict[str, Any]], None]


def principal_of(scope: Scope) -> Principal | None:
    """The caller this middleware authenticated, or None."""
    found = scope.get("state", {}).get("principal")
    return found if isinstance(found, Principal) else None


def is_public(method: str, path: str) -> bool:
    return (
        path in PUBLIC_PATHS
        or path.startswith(PUBLIC_PREFIXES)
        or (method.upper(), path) in PUBLIC_ROUTES
    )


def _origin_key(origin: str) -> tuple[str, str, int] | None:
    parts = urlsplit(origin.strip().lower())
    if parts.scheme not in _DEFAULT_PORT or not parts.hostname:
        return None
    try:
        port = parts.port or _DEFAULT_PORT[parts.scheme]
    except ValueError:
        return None
    return parts.scheme, parts.hostname, port


class OriginPolicy:
    """The served origin (from the request's scheme and Host) plus a configured list."""

    def __init__(self, allowed: Iterable[str] = ()) -> None:
        self._allowed = {key for key in map(_origin_key, allowed) if key is not None}

    def allows(self, scope: Scope, origin: str) -> bool:
        key = _origin_key(origin)
        if key is None:
            return False
        if key in self._allowed:
            return True
        scheme = {"ws": "http", "wss": "https"}.get(scope["scheme"], scope["scheme"])
        host = HTTPConnection(scope).headers.get("host", "")
        return key == _origin_key(f"{scheme}://{host}")


def scrub_secrets(scope: Scope) -> dict[str, str]:
    """Remove ``token``/``ticket`` from the scope's query string; returns what was removed."""
    raw = scope.get("query_string", b"")
    if not raw:
        return {}
    pairs = parse_qsl(raw.decode("latin-1"), keep_blank_values=True)
    removed = {k: v for k, v in pairs if k in SECRET_PARAMS}
    if removed:
        kept = [(k, v) for k, v in pairs if k not in SECRET_PARAMS]
        scope["query_string"] = urlencode(kept).encode("latin-1")
    return removed


class AuthGate:
    def __init__(
        self,
        app: ASGIApp,
        *,
        tokens: TokenAuth,
        sessions: SessionStore,
        origins: OriginPolicy,
        report: Reporter,
    ) -> None:
        self.app = app
        self.tokens = tokens
        self.sessions = sessions
        self.origins = origins
        self.report = report

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http":
            await self._http(scope, receive, send)
        elif scope["type"] == "websocket":
            await self._websocket(scope, receive, send)
        else:
            await self.app(scope, receive, send)

    def _credentials(self, conn: HTTPConnection) -> tuple[Principal | None, str]:
        """(principal, why not) from the Authorization header, else the session cookie."""
        authorization = conn.headers.get("authorization")
        if authorization is not None:
            role = self.tokens.role_for(bearer_token(authorization))
            if role is None:
                return None, "unknown token (Authorization: Bearer <token>)"
            return Principal(role, "bearer"), ""
        session = self.sessions.lookup(conn.cookies.get(COOKIE))
        if session is not None:
            return Principal(session.role, "session", session.id), ""
        if COOKIE in conn.cookies:
            return None, "the session has ended: log in again (POST /api/session)"
        return None, "credentials are required: Authorization: Bearer <token> or a session"

    async def _http(self, scope: Scope, receive: Receive, send: Send) -> None:
        in_url = scrub_secrets(scope)
        conn = HTTPConnection(scope)
        method, path = scope["method"], scope["path"]
        principal, why = self._credentials(conn)
        origin = conn.headers.get("origin")
        cookie_write = method not in SAFE_METHODS and (
            (principal is not None and principal.via == "session") or path == "/api/session"
        )
        if origin is not None and cookie_write and not self.origins.allows(scope, origin):
            body = {"error": "forbidden", "detail": f"origin {origin[:100]!r} is not allowed"}
            await JSONResponse(body, status_code=403)(scope, receive, send)
            return
        if principal is None and not is_public(method, path):
            if "token" in in_url:
                why = "a token in the URL is not accepted: use Authorization: Bearer or a session"
            body = {"error": "unauthorized", "detail": why}
            headers = {"WWW-Authenticate": "Bearer"}
            await JSONResponse(body, status_code=401, headers=headers)(scope, receive, send)
            return
        if principal is not None:
            scope.setdefault("state", {})["principal"] = principal
        await self.app(scope, receive, send)

    async def _websocket(self, scope: Scope, receive: Receive, send: Send) -> None:
        ticket = scrub_secrets(scope).get("ticket")
        conn = HTTPConnection(scope)
        origin = conn.headers.get("origin")
        client = f"{conn.client.host}:{conn.client.port}" if conn.client else "?"
        if origin is not None and not self.origins.allows(scope, origin):
            reason = f"Origin {origin[:100]!r} is not this console's origin nor allowed"
            log.warning("WebSocket %s from %s refused: %s", scope["path"], client, reason)
            self.report(
                "ws_origin_refused",
                f"WebSocket {scope['path']} refused: {reason}",
                {"path": scope["path"], "origin": origin[:200], "client": client},
            )
            await _refuse(receive, send, 4403, "origin not allowed")
            return
        principal: Principal | None = None
        if conn.headers.get("authorization") is not None or ticket is None:
            principal, _ = self._credentials(conn)
        else:
            grant = self.sessions.redeem_ticket(ticket)
            if grant is not None:
                principal = Principal(grant.role, "ticket", grant.session_id)
        if principal is None:
            await _refuse(receive, send, 4401, "valid credentials are required")
            return
        scope.setdefault("state", {})["principal"] = principal
        if principal.session_id is None:
            await self.app(scope, receive, send)
            return
        watched = _SessionWatch(self.sessions, principal.session_id, receive, send)
        await self.app(scope, watched.receive, watched.send)


async def _refuse(receive: Receive, send: Send, code: int, reason: str) -> None:
    """Refuse a WebSocket handshake (the server answers HTTP 403; ASGI carries the code)."""
    await receive()  # websocket.connect
    await send({"type": "websocket.close", "code": code, "reason": reason})


class _SessionWatch:
    """Close a session's WebSocket (4401) at its next message once the session has ended."""

    def __init__(self, sessions: SessionStore, session_id: str, receive: Receive, send: Send):
        self._sessions = sessions
        self._id = session_id
        self._receive = receive
        self._send = send
        self._closed = False

    async def _end(self) -> None:
        if not self._closed:
            self._closed = True
            await self._send({"type": "websocket.close", "code": 4401, "reason": "session ended"})

    async def receive(self) -> Message:
        if self._closed:
            return {"type": "websocket.disconnect", "code": 4401}
        message = await self._receive()
        if message["type"] == "websocket.receive" and not self._sessions.active(self._id):
            await self._end()
            return {"type": "websocket.disconnect", "code": 4401}
        return message

    async def send(self, message: Message) -> None:
        kind = message["type"]
        if self._closed:
            if kind == "websocket.close":
                return
            raise OSError("the session has ended")  # Starlette: WebSocketDisconnect(1006)
        if kind == "websocket.send" and not self._sessions.active(self._id):
            await self._end()
            raise OSError("the session has ended")
        if kind == "websocket.close":
            self._closed = True
        await self._send(message)

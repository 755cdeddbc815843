"""The 3D view on the console's own port, behind its tokens, read-only.

viser has no authentication, so it is bound to 127.0.0.1 and reached only through here:

- ``GET /viz/?token=...`` (operator or supervisor; 401 otherwise) serves viser's bundled
  client, one self-contained ``index.html`` from the installed package (fully offline), and
  sets a session cookie scoped to ``/viz`` (HttpOnly, SameSite=Strict).
- The client derives its WebSocket URL from the page URL without query and trailing slash:
  ``ws://host/viz``. That route checks the cookie (or ``?token=`` for protocol clients and the
  same-origin ``Origin``), then forwards bytes both ways to viser with the ``viser-v<version>``
  subprotocol the client offered (WEBSTACK.md R8).
- **Read-only filter**: upstream it forwards only camera messages and value changes of the
  view's own display controls (cloud colouring, skeleton, true geometry); everything else a
  viewer could send (GUI clicks, scene clicks, transform drags, uploads) is dropped and
  counted in ``viz.proxy_dropped``. Nothing in the view commands the rig.
"""

from __future__ import annotations

import contextlib
import gzip
import secrets
import threading
import time
from functools import cache
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import msgspec
from fastapi import APIRouter, HTTPException, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import RedirectResponse, Response

from rigconsole.api.auth import Role, TokenAuth, token_from
from rigconsole.api.state_hub import TooManyClients

router = APIRouter(include_in_schema=False)

COOKIE = "rigconsole_viz"
SESSION_TTL_S = 12 * 3600.0
MAX_SESSIONS = 1000
CAMERA_MESSAGE = "ViewerCameraMessage"
GUI_UPDATE = "GuiUpdateMessage"


class Sessions:
    """Opaque /viz session ids -> role, so the token never sits in a cookie."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._by_id: dict[str, tuple[Role, float]] = {}

    def new(self, role: Role) -> str:
        sid = secrets.token_urlsafe(24)
        now = time.monotonic()
        with self._lock:
            if len(self._by_id) >= MAX_SESSIONS:
                oldest = min(self._by_id, key=lambda k: self._by_id[k][1])
                del self._by_id[oldest]
            self._by_id[sid] = (role, now + SESSION_TTL_S)
        return sid

    def role(self, sid: str | None) -> Role | None:
        if not sid:
            return None
        with self._lock:
            entry = self._by_id.get(sid)
        if entry is None or entry[1] < time.monotonic():
            return None
        return entry[0]


def _sessions(app: Any) -> Sessions:
    sessions = getattr(app.state, "viz_sessions", None)
    if sessions is None:
        sessions = app.state.viz_sessions = Sessions()
    assert isinstance(sessions, Sessions)
    return sessions


def _role(
    app: Any, authorization: str | None, token: str | None, cookie: str | None
) -> Role | None:
    auth: TokenAuth = app.state.auth
    role = auth.role_for(token_from(authorization, token))
    return role if role is not None else _sessions(app).role(cookie)


@cache
def _client_html() -> tuple[bytes, bytes]:
    import viser

    page = (Path(viser.__file__).parent / "client" / "build" / "index.html").read_bytes()
    return page, gzip.compress(page, compresslevel=6)


def _viz(app: Any) -> Any:
    viz = getattr(app.state, "viz", None)
    if viz is None or not getattr(viz, "enabled", False):
        raise HTTPException(503, "the 3D view is off (RIGCONSOLE_VIZ=0)")
    return viz


@router.get("/viz")
def viz_redirect(request: Request) -> RedirectResponse:
    query = f"?{request.url.query}" if request.url.query else ""
    return RedirectResponse(f"/viz/{query}", status_code=307)


@router.get("/viz/")
def viz_page(request: Request, token: str | None = None) -> Response:
    """viser's client page, for an operator or supervisor token (401 otherwise)."""
    app = request.app
    role = _role(app, request.headers.get("authorization"), token, request.cookies.get(COOKIE))
    if role is None:
        raise HTTPException(
            401,
            "a token is required: /viz/?token=<operator or supervisor token>",
            headers={"WWW-Authenticate": "Bearer"},
        )
    _viz(app)
    page, page_gz = _client_html()
    use_gz = "gzip" in request.headers.get("accept-encoding", "")
    headers = {
        "X-Frame-Options": "SAMEORIGIN",
        "Cache-Control": "no-store",
        "Referrer-Policy": "no-referrer",
    }
    if use_gz:
        headers["Content-Encoding"] = "gzip"
    resp = Response(page_gz if use_gz else page, media_type="text/html", headers=headers)
    resp.set_cookie(
        COOKIE,
        _sessions(app).new(role),
        max_age=int(SESSION_TTL_S),
        path="/viz",
        httponly=True,
        samesite="strict",
    )
    return resp


def _same_origin(ws: WebSocket) -> bool:
    origin = ws.headers.get("origin")
    if origin is None:  # not a browser: it must have sent a token, not relied on a cookie
        return True
    return urlsplit(origin).netloc == ws.headers.get("host", "")


_decoder = msgspec.msgpack.Decoder()


def allowed_upstream(data: bytes, view_controls: frozenset[str]) -> str | None:
    """The message type if a viewer's message may reach viser, else None (read-only filter)."""
    try:
        msg = _decoder.decode(data)
    except msgspec.DecodeError:
        return None
    kind = msg.get("type") if isinstance(msg, dict) else None
    if kind == CAMERA_MESSAGE:
        return CAMERA_MESSAGE
    if kind == GUI_UPDATE and msg.get("uuid") in view_controls:
        updates = msg.get("updates")
        if isinstance(updates, dict) and set(updates) <= {"value"}:
            return GUI_UPDATE
    return None


def _message_type(data: bytes) -> str:
    try:
        msg = _decoder.decode(data)
    except msgspec.DecodeError:
        return "undecodable"
    kind = msg.get("type") if isinstance(msg, dict) else None
    return str(kind) if kind else "unknown"


@router.websocket("/viz")
async def viz_socket(ws: WebSocket) -> None:
    app = ws.app
    token = ws.query_params.get("token")
    role = _role(app, ws.headers.get("authorization"), token, ws.cookies.get(COOKIE))
    viz = getattr(app.state, "viz", None)
    if role is None or (token is None and not _same_origin(ws)):
        await ws.close(code=4401, reason="a valid token is required")
        return
    if viz is None or not getattr(viz, "enabled", False):
        await ws.close(code=4503, reason="the 3D view is off")
        return
    offered = [p for p in ws.scope.get("subprotocols", []) if p.startswith("viser-v")]
    import websockets

    try:
        upstream = await websockets.connect(
            f"ws://127.0.0.1:{viz.port}",
            subprotocols=offered or None,
            max_size=None,
            compression=None,
            open_timeout=5,
        )
    except (OSError, websockets.WebSocketException, TimeoutError):
        await ws.close(code=1011, reason="the 3D view server is not reachable")
        return
    hub = app.state.hub  # connection limits per kind (api/state_hub.py)
    try:
        hub.admit("viz", app.state.config.teleop.max_viz_clients)
    except TooManyClients as exc:
        await upstream.close()
        await ws.close(code=4429, reason=str(exc))
        return
    try:
        await ws.accept(subprotocol=upstream.subprotocol)
        await _pump(ws, upstream, viz)
    finally:
        hub.leave("viz")


async def _pump(ws: WebSocket, upstream: Any, viz: Any) -> None:
    """Bytes down as they come; viewer messages up through the read-only filter. Each side
    ending closes the other, so both directions finish without cancelling anything."""
    import anyio
    import websockets

    async def down() -> None:
        try:
            async for message in upstream:
                if isinstance(message, bytes):
                    await ws.send_bytes(message)
                else:
                    await ws.send_text(message)
        except (websockets.ConnectionClosed, WebSocketDisconnect, RuntimeError, OSError):
            pass
        with contextlib.suppress(RuntimeError, WebSocketDisconnect):  # the viewer may be gone
            await ws.close()

    async def up() -> None:
        try:
            while True:
                event = await ws.receive()
                if event["type"] == "websocket.disconnect":
                    break
                data = event.get("bytes")
                if data is None:
                    continue
                if allowed_upstream(data, viz.view_control_uuids) is not None:
                    await upstream.send(data)
                else:
                    kind = _message_type(data)
                    viz.proxy_dropped[kind] = viz.proxy_dropped.get(kind, 0) + 1
        except (websockets.ConnectionClosed, WebSocketDisconnect, RuntimeError, OSError):
            pass
        await upstream.close()

    async with anyio.create_task_group() as tg:
        tg.start_soon(down)
        tg.start_soon(up)

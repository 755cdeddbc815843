"""The 3D view on the console's own port, behind its sessions, read-only.

viser has no authentication, so it is bound to 127.0.0.1 and reached only through here:

- ``GET /viz/`` (operator or supervisor: the session cookie or a Bearer token, checked by
  api/gate.py before anything else; 401 otherwise) serves viser's bundled client, one
  self-contained ``index.html`` from the installed package (fully offline).
- The client derives its WebSocket URL from the page URL without query and trailing slash:
  ``ws://host/viz``. api/gate.py checks the ``Origin`` and the session cookie (or a
  ``?ticket=`` or Bearer header for programs); this route forwards bytes both ways to viser
  with the ``viser-v<version>`` subprotocol the client offered (WEBSTACK.md R8).
- **Read-only filter**: upstream it forwards only camera messages and value changes of the
  view's own display controls (cloud colouring, skeleton, true geometry); everything else a
  viewer could send (GUI clicks, scene clicks, transform drags, uploads) is dropped and
  counted in ``viz.proxy_dropped``. Nothing in the view commands the rig.
"""

from __future__ import annotations

import contextlib
import gzip
from functools import cache
from pathlib import Path
from typing import Any

import msgspec
from fastapi import APIRouter, HTTPException, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import RedirectResponse, Response

from rigconsole.api.gate import principal_of
from rigconsole.api.state_hub import TooManyClients

router = APIRouter(include_in_schema=False)

CAMERA_MESSAGE = "ViewerCameraMessage"
GUI_UPDATE = "GuiUpdateMessage"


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
def viz_page(request: Request) -> Response:
    """viser's client page, for an operator or supervisor (401 otherwise, from api/gate.py)."""
    if principal_of(request.scope) is None:
        raise HTTPException(401, "credentials are required", headers={"WWW-Authenticate": "Bearer"})
    _viz(request.app)
    page, page_gz = _client_html()
    use_gz = "gzip" in request.headers.get("accept-encoding", "")
    headers = {
        "X-Frame-Options": "SAMEORIGIN",
        "Cache-Control": "no-store",
        "Referrer-Policy": "no-referrer",
    }
    if use_gz:
        headers["Content-Encoding"] = "gzip"
    return Response(page_gz if use_gz else page, media_type="text/html", headers=headers)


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
    viz = getattr(ws.app.state, "viz", None)
    if principal_of(ws.scope) is None:  # api/gate.py refuses these first (Origin, credentials)
        await ws.close(code=4401, reason="valid credentials are required")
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
    hub = ws.app.state.hub  # connection limits per kind (api/state_hub.py)
    try:
        hub.admit("viz", ws.app.state.config.teleop.max_viz_clients)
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

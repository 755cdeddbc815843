"""``/ws/teleop``: the operator page's channel (protocol in api/teleop_schema.py), plus the
page's configuration (``GET /api/console/config``) and the protocol's schema.

Per connection: a receiver feeding TeleopSession, a sender streaming the state at
``teleop.state_rate_hz``, and a PTU follower that applies head-tracking targets at most
``teleop.head_rate_hz`` times a second, only when they moved more than the deadband.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import re
import time
from typing import Any

from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from rigconsole.api.auth import Role
from rigconsole.api.deps import ReaderDep, RigDep
from rigconsole.api.gate import principal_of
from rigconsole.api.responses import ConsoleConfigOut, TeleopSchema
from rigconsole.api.state_hub import StateHub, TooManyClients
from rigconsole.api.teleop import TeleopSession
from rigconsole.api.teleop_schema import PROTOCOL_VERSION, error, json_schema, out
from rigconsole.errors import BadRequest, CoreUnavailable, Refused
from rigconsole.hardware.errors import DeviceError
from rigconsole.rig import RigService

log = logging.getLogger(__name__)
router = APIRouter()


@router.get("/api/console/config", tags=["console"], response_model=ConsoleConfigOut)
def console_config(rig: RigDep, role: ReaderDep) -> dict[str, Any]:
    """What the operator page needs: the site's gamepad mapping (config/gamepad.toml), the
    teleop timing, speed levels and PTU limits, and the caller's role."""
    pmin, pmax, tmin, tmax = rig.ptu_limits_rad
    cfg = rig.cfg
    return {
        "role": role.value,
        "protocol_version": PROTOCOL_VERSION,
        "gamepad": cfg.gamepad.model_dump(),
        "teleop": cfg.teleop.model_dump(),
        "command_timeout_s": cfg.servo.command_timeout_s,
        "speed_levels": list(cfg.servo.speed_levels),
        "ptu_limits_rad": {"pan_min": pmin, "pan_max": pmax, "tilt_min": tmin, "tilt_max": tmax},
        "named_poses": sorted(cfg.arm.named_poses),
    }


@router.get("/api/teleop/schema", tags=["console"], response_model=TeleopSchema)
def teleop_schema(_role: ReaderDep) -> dict[str, Any]:
    """JSON Schema of the messages a client sends on /ws/teleop."""
    return json_schema()


@router.websocket("/ws/teleop")
async def ws_teleop(ws: WebSocket) -> None:
    # who: the session cookie, a single-use ?ticket= or a Bearer header (api/gate.py)
    principal = principal_of(ws.scope)
    if principal is None:
        await ws.close(code=4401, reason="valid credentials are required")
        return
    role = principal.role
    rig: RigService = ws.app.state.rig
    hub: StateHub = ws.app.state.hub
    try:
        hub.admit("teleop", rig.cfg.teleop.max_teleop_clients)
    except TooManyClients as exc:
        await ws.close(code=4429, reason=str(exc))
        return
    try:
        await ws.accept()
        await _session(ws, rig, role, hub)
    finally:
        hub.leave("teleop")


async def _session(ws: WebSocket, rig: RigService, role: Role, hub: StateHub) -> None:
    # the name others see as the lease holder: plain characters only
    label = re.sub(r"[^\w .@:#()-]", "", ws.query_params.get("label") or "")[:40].strip()
    session = TeleopSession(rig, role, label)
    await ws.send_json(session.open())
    tasks = [
        asyncio.create_task(_receive(ws, session)),
        asyncio.create_task(_send_state(ws, session, hub)),
    ]
    if role is Role.OPERATOR:
        tasks.append(asyncio.create_task(_follow_head(ws, session, rig)))
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for task in tasks:
            task.cancel()
        for task in tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        session.close()


async def _receive(ws: WebSocket, session: TeleopSession) -> None:
    while True:
        message = await ws.receive()
        if message["type"] == "websocket.disconnect":
            return
        payload = message.get("text")
        if payload is None:
            payload = message.get("bytes") or b""
        for reply in session.handle(payload):
            await ws.send_json(reply)


async def _send_state(ws: WebSocket, session: TeleopSession, hub: StateHub) -> None:
    """The shared state frame (encoded once for every client, api/state_hub.py) wrapped in
    this connection's own fields (acks, lease, teleop)."""
    rig = session.rig
    seq = 0
    frame = 0
    try:
        while True:
            frame, state_json = await hub.next_frame(frame)
            head = out(
                "state",
                seq=seq,
                t_server_ms=time.monotonic() * 1000.0,
                ack_seq=session.last_seq,
                ack_t_client_ms=session.last_t_client_ms,
                lease=rig.lease.describe(session.client_id),
                teleop=session.teleop_state(),
            )
            text = json.dumps(head, separators=(",", ":"))
            await ws.send_text(text[:-1] + ',"state":' + state_json + "}")
            seq += 1
    except (WebSocketDisconnect, RuntimeError):
        return


async def _follow_head(ws: WebSocket, session: TeleopSession, rig: RigService) -> None:
    """Apply the newest PTU target, rate-limited, skipping moves inside the deadband."""
    cfg = rig.cfg.teleop
    last: tuple[float, float] | None = None
    while True:
        await asyncio.sleep(1.0 / cfg.head_rate_hz)
        target, session.ptu_target = session.ptu_target, None
        if target is None:
            continue
        if last is not None and max(abs(target[0] - last[0]), abs(target[1] - last[1])) < (
            cfg.head_deadband_rad
        ):
            continue
        try:
            last = await asyncio.to_thread(rig.ptu_move, target[0], target[1], "head")
        except Refused as exc:  # the core's arbiter: the same code as on REST
            await ws.send_json(error(exc.code, str(exc)))
        except (BadRequest, DeviceError, CoreUnavailable) as exc:
            await ws.send_json(error("ptu", str(exc)))

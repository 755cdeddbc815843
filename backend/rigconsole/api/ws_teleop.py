"""``/ws/teleop``: the operator page's channel (protocol in api/teleop_schema.py), plus the
page's configuration (``GET /api/console/config``) and the protocol's schema.

Per connection: a receiver feeding TeleopSession, a sender streaming the state at
``teleop.state_rate_hz``, and a PTU follower that applies head-tracking targets at most
``teleop.head_rate_hz`` times a second, only when they moved more than the deadband.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import re
import time
from typing import Any

from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from rigconsole.api.auth import Role, TokenAuth, token_from
from rigconsole.api.deps import ReaderDep, RigDep
from rigconsole.api.responses import ConsoleConfigOut, TeleopSchema
from rigconsole.api.state import build_state
from rigconsole.api.teleop import TeleopSession
from rigconsole.api.teleop_schema import PROTOCOL_VERSION, error, json_schema, out
from rigconsole.errors import BadRequest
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
    auth: TokenAuth = ws.app.state.auth
    token = token_from(ws.headers.get("authorization"), ws.query_params.get("token"))
    role = auth.role_for(token)
    if role is None:
        await ws.close(code=4401, reason="a valid token is required")
        return
    await ws.accept()
    rig: RigService = ws.app.state.rig
    # the name others see as the lease holder: plain characters only
    label = re.sub(r"[^\w .@:#()-]", "", ws.query_params.get("label") or "")[:40].strip()
    session = TeleopSession(rig, role, label)
    await ws.send_json(session.open())
    tasks = [
        asyncio.create_task(_receive(ws, session)),
        asyncio.create_task(_send_state(ws, session)),
    ]
    if role is Role.OPERATOR:
        tasks.append(asyncio.create_task(_follow_head(ws, session)))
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


async def _send_state(ws: WebSocket, session: TeleopSession) -> None:
    rig = session.rig
    period_s = 1.0 / rig.cfg.teleop.state_rate_hz
    seq = 0
    next_t = time.monotonic()
    try:
        while True:
            # in a worker thread: reading the devices must never stall the event loop
            try:
                state = await asyncio.to_thread(build_state, rig)
            except Exception:  # one bad frame must not drop the operator's connection
                log.exception("state frame skipped")
                await asyncio.sleep(period_s)
                continue
            await ws.send_json(
                out(
                    "state",
                    seq=seq,
                    t_server_ms=time.monotonic() * 1000.0,
                    ack_seq=session.last_seq,
                    ack_t_client_ms=session.last_t_client_ms,
                    state=state.model_dump(mode="json"),
                    lease=rig.lease.describe(session.client_id),
                    teleop=session.teleop_state(),
                )
            )
            seq += 1
            next_t += period_s
            delay = next_t - time.monotonic()
            if delay < -period_s:  # fell behind (slow client): skip, don't burst
                next_t = time.monotonic()
            await asyncio.sleep(max(0.0, delay))
    except (WebSocketDisconnect, RuntimeError):
        return


async def _follow_head(ws: WebSocket, session: TeleopSession) -> None:
    """Apply the newest PTU target, rate-limited, skipping moves inside the deadband."""
    rig = session.rig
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
            last = await asyncio.to_thread(rig.ptu_move, target[0], target[1])
        except (BadRequest, DeviceError) as exc:
            await ws.send_json(error("ptu", str(exc)))

"""GET /api/state, its JSON Schema, and /api/health."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter
from pydantic import BaseModel, Field

from rigconsole.api.deps import ReaderDep, RigDep
from rigconsole.api.state import build_state
from rigconsole.api.state_schema import RigState

router = APIRouter(tags=["state"])


class Health(BaseModel):
    ok: bool = Field(description="false while the control core is down")
    tick: int = Field(description="the servo loop's tick count (it moves while the loop runs)")
    core: str | None = Field(None, description="why the control core is down, or null")


@router.get(
    "/state", response_model=RigState, summary="The whole rig's state (operator or supervisor)"
)
def get_state(rig: RigDep, _role: ReaderDep) -> RigState:
    """robot (q_rad, tcp_m, homed, ...), ptu (pan_rad, tilt_rad, ...), sensors, loop timing,
    and in simulation sim.true_clearance_m and sim.contacts. Every /ws/state message and the
    ``state`` of /ws/teleop's state messages are this same model (``RigState``)."""
    return build_state(rig)


@router.get("/state/schema", summary="JSON Schema of the state (GET /api/state, /ws/state)")
def state_schema(_role: ReaderDep) -> dict[str, Any]:
    """The JSON Schema of ``RigState``: the body of GET /api/state and of every /ws/state
    message (and the ``state`` field of /ws/teleop state messages)."""
    return RigState.model_json_schema(mode="serialization")


@router.get("/health", response_model=Health, summary="Liveness (no token needed)")
async def health(rig: RigDep) -> Health:
    """``ok`` is false while the control core is down (``core`` says why). Answered on the
    event loop from the core's shared-memory state: no thread, no lock, no device."""
    up = rig.core.up
    return Health(ok=up, tick=rig.snapshot().tick, core=None if up else rig.core.down_reason)

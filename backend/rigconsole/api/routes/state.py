"""GET /api/state and /api/health."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from rigconsole.api.deps import ReaderDep, RigDep
from rigconsole.api.state import build_state

router = APIRouter(tags=["state"])


@router.get("/state", summary="The whole rig's state (operator or supervisor)")
def get_state(rig: RigDep, _role: ReaderDep) -> dict[str, Any]:
    """robot (q_rad, tcp_m, homed, ...), ptu (pan_rad, tilt_rad, ...), sensors, loop timing,
    and in simulation sim.true_clearance_m and sim.contacts."""
    return build_state(rig)


@router.get("/health", summary="Liveness (no token needed)")
async def health(rig: RigDep) -> dict[str, Any]:
    """``ok`` is false while the control core is down (``core`` says why). Answered on the
    event loop from the core's shared-memory state: no thread, no lock, no device."""
    up = rig.core.up
    return {"ok": up, "tick": rig.snapshot().tick, "core": None if up else rig.core.down_reason}

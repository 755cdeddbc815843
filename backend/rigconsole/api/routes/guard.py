"""The collision guard: its explanation and the override."""

from __future__ import annotations

from fastapi import APIRouter

from rigconsole.api.deps import OperatorDep, ReaderDep, RigDep
from rigconsole.api.schemas import OverrideRequest
from rigconsole.api.state import guard_state
from rigconsole.api.state_schema import GuardState

router = APIRouter(prefix="/guard", tags=["guard"])


@router.get("", response_model=GuardState, summary="The guard explained")
def get_guard(rig: RigDep, _role: ReaderDep) -> GuardState:
    """status (clear, slowing, stopped, moving_away, override, disabled), clearance_m at the
    current setpoint (null beyond the horizon), margin_m required at the current speed, the
    closest capsule and point, no_map and the map's age, the override and its expiry."""
    return guard_state(rig, rig.state())


@router.put(
    "/override", response_model=GuardState, summary="Engage or release the collision override"
)
def put_override(body: OverrideRequest, rig: RigDep, role: OperatorDep) -> GuardState:
    """While active the arm may enter the margin at a capped slow speed (config
    guard.override_speed_fraction), never into contact; it ends when released or after
    guard.override_timeout_s. Every change is logged."""
    rig.set_override(body.active, role.value)
    return guard_state(rig, rig.state())

"""The collision guard: its explanation and the override."""

from __future__ import annotations

from fastapi import APIRouter

from rigconsole.api.deps import OperatorDep, ReaderDep, RigDep
from rigconsole.api.schemas import OverrideRequest, UnmappedRequest
from rigconsole.api.state import guard_explained, guard_state
from rigconsole.api.state_schema import GuardState

router = APIRouter(prefix="/guard", tags=["guard"])


@router.get("", response_model=GuardState, summary="The guard explained")
def get_guard(rig: RigDep, _role: ReaderDep) -> GuardState:
    """status (clear, slowing, stopped, moving_away, override, no_map, disabled), clearance_m
    at the current setpoint (null beyond the horizon), margin_m required at the current speed,
    the closest capsule and point, the map's uncertainty there (uncertainty_m, the inflation
    kept on top of the margin) and the region's point spacing (point_spacing_m), no_map and the
    map's age, the override and the unmapped acknowledgement and their expiry."""
    return guard_explained(rig, rig.state())


@router.put(
    "/override", response_model=GuardState, summary="Engage or release the collision override"
)
def put_override(body: OverrideRequest, rig: RigDep, role: OperatorDep) -> GuardState:
    """While active the arm may enter the margin at a capped slow speed (config
    guard.override_speed_fraction), never into contact; it ends when released or after
    guard.override_timeout_s. Every change is logged."""
    rig.set_override(body.active, role.value)
    return guard_state(rig, rig.state())


@router.put(
    "/unmapped",
    response_model=GuardState,
    summary="Acknowledge (or release) motion without a scanned map",
)
def put_unmapped(body: UnmappedRequest, rig: RigDep, role: OperatorDep) -> GuardState:
    """With no scanned map the guard holds the arm (status no_map) except to retreat from the
    known geometry or to follow the start-up line to a safe pose. While this acknowledgement
    is held the arm moves at guard.no_map_speed_fraction, guarded only against the known
    geometry (the floor and the configured scene): unscanned obstacles are the operator's to
    see. It ends when released or guard.unmapped_timeout_s after it was last sent; every
    change is logged."""
    rig.set_unmapped(body.active, role.value)
    return guard_state(rig, rig.state())

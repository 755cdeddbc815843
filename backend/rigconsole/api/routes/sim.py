"""The scenario API for testers (``/api/sim/``; mounted only when the rig is simulated): the
true world's obstacles, device faults, the time scale, a power-on reset. Operator tokens; the
control lease does not apply (a tester changes the world, not the arm's commands). Every call
that changes something is an event (services/scenario.py)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Body, HTTPException, Path, status

from rigconsole.api.deps import AnyOperatorDep, RigDep
from rigconsole.api.openapi import errors
from rigconsole.api.sim_schema import (
    NAME_PATTERN,
    FaultDevice,
    FaultRequest,
    FaultState,
    MoveRequest,
    Obstacle,
    ObstacleList,
    ObstacleOut,
    ResetRequest,
    SimOverview,
    TimeScale,
    TimeScaleRequest,
    from_primitive,
    to_primitive,
)
from rigconsole.rig import RigService
from rigconsole.services.scenario import ScenarioService, UnknownObstacle

router = APIRouter(prefix="/sim", tags=["simulation"])
NamePath = Annotated[str, Path(pattern=NAME_PATTERN, description="the obstacle's name")]


def _scenario(rig: RigService) -> ScenarioService:
    if rig.scenario is None:  # not mounted then; kept for a rig built otherwise
        raise HTTPException(status.HTTP_404_NOT_FOUND, "the rig is not simulated")
    return rig.scenario


def _list(scenario: ScenarioService) -> ObstacleList:
    return ObstacleList(obstacles=[from_primitive(p) for p in scenario.obstacles()])


@router.get("", response_model=SimOverview, summary="The scenario now")
def get_sim(rig: RigDep, _role: AnyOperatorDep) -> SimOverview:
    """The time scale, the true world's obstacles and the injected faults."""
    scenario = _scenario(rig)
    return SimOverview(
        time_scale=rig.time_scale,
        obstacles=_list(scenario).obstacles,
        faults=FaultState.model_validate(scenario.faults()),
    )


@router.get("/obstacles", response_model=ObstacleList, summary="The true world's obstacles")
def list_obstacles(rig: RigDep, _role: AnyOperatorDep) -> ObstacleList:
    """Every solid of the simulated world (the floor too), as the range sensors and the
    simulated cameras see it. The guard knows them only from scans."""
    return _list(_scenario(rig))


@router.post(
    "/obstacles",
    response_model=ObstacleOut,
    status_code=status.HTTP_201_CREATED,
    responses=errors(409),
    summary="Add an obstacle to the true world",
)
def add_obstacle(body: Obstacle, rig: RigDep, role: AnyOperatorDep) -> ObstacleOut:
    """A box, cylinder, sphere or plane (base frame, metres). 409 ``obstacle_exists`` if the
    name is taken, ``too_many_obstacles`` beyond 64. Not in the guard's map until scanned."""
    prim = _scenario(rig).add(to_primitive(body), role.value)
    return from_primitive(prim)


@router.post(
    "/obstacles/{name}/move",
    response_model=ObstacleOut,
    responses=errors(404),
    summary="Move an obstacle",
)
def move_obstacle(
    name: NamePath, body: MoveRequest, rig: RigDep, role: AnyOperatorDep
) -> ObstacleOut:
    """``by_m``: by an offset; ``to_m``: the centre to a point; ``yaw_rad``: a box's turn."""
    try:
        prim = _scenario(rig).move(
            name,
            role.value,
            by_m=_vec(body.by_m),
            to_m=_vec(body.to_m),
            yaw_rad=body.yaw_rad,
        )
    except UnknownObstacle as exc:
        raise HTTPException(status.HTTP_404_NOT_FOUND, str(exc)) from None
    return from_primitive(prim)


@router.delete(
    "/obstacles/{name}",
    response_model=ObstacleList,
    responses=errors(404),
    summary="Remove an obstacle",
)
def remove_obstacle(name: NamePath, rig: RigDep, role: AnyOperatorDep) -> ObstacleList:
    """Returns the obstacles left."""
    scenario = _scenario(rig)
    try:
        scenario.remove(name, role.value)
    except UnknownObstacle as exc:
        raise HTTPException(status.HTTP_404_NOT_FOUND, str(exc)) from None
    return _list(scenario)


@router.get("/faults", response_model=FaultState, summary="The injected faults")
def get_faults(rig: RigDep, _role: AnyOperatorDep) -> FaultState:
    return FaultState.model_validate(_scenario(rig).faults())


@router.post("/faults", response_model=FaultState, summary="Inject a device fault")
def inject_fault(body: FaultRequest, rig: RigDep, role: AnyOperatorDep) -> FaultState:
    """Per device: the PTU silent / garbled / unplugged / power-cycled, the range sensors
    silent or one stuck at a voltage, the cameras lost, an arm controller fault. The drivers
    notice as they would on the real rig (a 503 ``device_fault``, the state's ``fault``)."""
    detail = body.model_dump(exclude={"device", "fault"}, exclude_none=True)
    faults = _scenario(rig).inject(body.device, body.fault, role.value, **detail)
    return FaultState.model_validate(faults)


@router.delete("/faults/{device}", response_model=FaultState, summary="Clear a device's faults")
def clear_fault(
    device: Annotated[FaultDevice, Path(description="ptu, range, camera or arm")],
    rig: RigDep,
    role: AnyOperatorDep,
) -> FaultState:
    """The device works again; its driver reconnects at its next retry."""
    return FaultState.model_validate(_scenario(rig).clear(device, role.value))


@router.put("/time-scale", response_model=TimeScale, summary="Set the simulation's time scale")
def put_time_scale(body: TimeScaleRequest, rig: RigDep, role: AnyOperatorDep) -> TimeScale:
    """Simulated seconds per real second for the devices (homing, PTU and arm motion, sensor
    timing, scans); simulated time stays continuous. The servo loop runs in real time."""
    return TimeScale(time_scale=_scenario(rig).set_time_scale(body.time_scale, role.value))


@router.post("/reset", response_model=SimOverview, summary="Reset the simulated rig to power-on")
def reset(
    rig: RigDep, role: AnyOperatorDep, body: Annotated[ResetRequest | None, Body()] = None
) -> SimOverview:
    """Every fault cleared, a running scan cancelled, the arm stopped, not initialized, at its
    start pose, the PTU and the sensors' bridge power-cycled, the override and the unmapped
    acknowledgement released; the configured world unless ``keep_obstacles``. Stored scans
    and the active map stay (they are not the rig's). The PTU and the sensors show the fault
    ``power cycled`` until their drivers reconnect (seconds: the PTU's power-up calibration
    sweep runs in simulated time): wait for ``ptu.fault`` and ``sensors.fault`` in the state
    to be null before scanning."""
    scenario = _scenario(rig)
    keep = body.keep_obstacles if body is not None else False
    faults = scenario.reset(role.value, keep_obstacles=keep)
    return SimOverview(
        time_scale=rig.time_scale,
        obstacles=_list(scenario).obstacles,
        faults=FaultState.model_validate(faults),
    )


def _vec(v: list[float] | None) -> tuple[float, float, float] | None:
    return None if v is None else (v[0], v[1], v[2])

"""The pan/tilt unit."""

from __future__ import annotations

import time

from fastapi import APIRouter
from fastapi.concurrency import run_in_threadpool

from rigconsole.api.deps import OperatorDep, ReaderDep, RigDep
from rigconsole.api.openapi import errors
from rigconsole.api.schemas import PtuRequest, PtuState
from rigconsole.rig import RigService

router = APIRouter(prefix="/ptu", tags=["ptu"])


def _state(rig: RigService) -> PtuState:
    core = rig.state()
    pan, tilt = core.ptu.value
    pmin, pmax, tmin, tmax = core.ptu_limits_rad
    age = time.monotonic() - core.ptu.t_s if core.ptu.t_s else float("inf")
    return PtuState(
        pan_rad=pan,
        tilt_rad=tilt,
        pan_min_rad=pmin,
        pan_max_rad=pmax,
        tilt_min_rad=tmin,
        tilt_max_rad=tmax,
        fault=core.ptu.fault,
        age_s=min(age, 1e9),
    )


@router.get("", response_model=PtuState)
def get_ptu(rig: RigDep, _role: ReaderDep) -> PtuState:
    """Last PTU position (polled at 10 Hz while anything moves, 2 Hz at rest; ``age_s`` says
    how old) and the limits the unit reported."""
    return _state(rig)


@router.put("", response_model=PtuState, responses=errors(503))
async def put_ptu(body: PtuRequest, rig: RigDep, _role: OperatorDep) -> PtuState:
    """Point the PTU (radians). Returns the state with the angles actually sent."""
    pan, tilt = await run_in_threadpool(rig.ptu_move, body.pan_rad, body.tilt_rad)
    out = _state(rig)
    return out.model_copy(update={"pan_rad": pan, "tilt_rad": tilt})


@router.post("/reset-heading", response_model=PtuState, responses=errors(503))
async def reset_heading(rig: RigDep, _role: OperatorDep) -> PtuState:
    """Zero the pan so the cameras look along the arm (tilt unchanged)."""
    _, tilt = rig.state().ptu.value
    pan, tilt = await run_in_threadpool(rig.ptu_move, 0.0, tilt)
    return _state(rig).model_copy(update={"pan_rad": pan, "tilt_rad": tilt})

"""Autonomous motion: plan to a goal, preview, execute; saved poses.

``POST /api/plans`` plans from the current configuration (on the planner's worker thread) and
returns the plan: waypoints, duration, path length, minimum clearance along the path, planning
time. ``POST /api/plans/{id}/execute`` runs it through the servo loop under the guard; a plan
made against an older map, or from a configuration the arm has since left, is refused (409).
"""

from __future__ import annotations

import math
from typing import Annotated, Any

from fastapi import APIRouter, FastAPI, HTTPException, Path, Request, status
from fastapi.encoders import jsonable_encoder
from fastapi.responses import JSONResponse
from pydantic import Field, field_validator

from rigconsole.api.deps import OperatorDep, ReaderDep, RigDep
from rigconsole.api.errors import error_response
from rigconsole.api.limits import rate_limited
from rigconsole.api.openapi import errors
from rigconsole.api.responses import PlanList, PlanOut, PoseDeleted, PoseList, SavedPose
from rigconsole.api.schemas import SQLITE_MAX_INT, StrictBody
from rigconsole.planning.errors import PlanConflict, PlanRefused
from rigconsole.planning.goals import Goal

router = APIRouter(tags=["plans"])
Finite = Annotated[float, Field(allow_inf_nan=False)]
PlanId = Annotated[int, Path(ge=1, le=SQLITE_MAX_INT, description="the plan's id")]
PoseName = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$")]


class PlanRequest(StrictBody):
    pose: str | None = Field(None, max_length=64, description="a named pose: from config or saved")
    q_rad: list[Finite] | None = Field(
        None, min_length=5, max_length=5, description="joint goal, radians"
    )
    tcp_m: list[Finite] | None = Field(
        None, min_length=3, max_length=3, description="TCP goal in the base frame, metres"
    )
    pitch_rad: Finite = Field(-math.pi / 2, description="tool pitch for a TCP goal (-pi/2 down)")
    roll_rad: Finite = Field(0.0, description="tool roll for a TCP goal, radians")
    ptu_pan_rad: Finite | None = Field(None, description="PTU pan to take with the plan")
    ptu_tilt_rad: Finite | None = Field(None, description="PTU tilt to take with the plan")
    look_at_tcp: bool = Field(False, description="aim the PTU at the TCP at the goal")

    @field_validator("pose")
    @classmethod
    def _pose_name(cls, v: str | None) -> str | None:
        if v is not None and not v.strip():
            raise ValueError("pose must not be empty")
        return v

    def goal(self) -> Goal:
        return Goal(
            pose=self.pose,
            q_rad=tuple(self.q_rad) if self.q_rad is not None else None,
            tcp_m=(self.tcp_m[0], self.tcp_m[1], self.tcp_m[2]) if self.tcp_m else None,
            pitch_rad=self.pitch_rad,
            roll_rad=self.roll_rad,
            ptu_pan_rad=self.ptu_pan_rad,
            ptu_tilt_rad=self.ptu_tilt_rad,
            look_at_tcp=self.look_at_tcp,
        )


class SavePoseRequest(StrictBody):
    name: PoseName = Field(description="name for the current configuration")


@router.post(
    "/plans",
    status_code=status.HTTP_201_CREATED,
    response_model=PlanOut,
    responses=errors(409, 503),
    dependencies=[rate_limited("plans")],
)
def create_plan(body: PlanRequest, rig: RigDep, role: OperatorDep) -> dict[str, Any]:
    """Plan a collision-free motion from the current configuration to the goal.

    Exactly one of pose, q_rad, tcp_m (+ pitch_rad, roll_rad). 422: outside the joint limits
    (naming the joint), out of reach, goal in collision (naming the closest link), no path
    within the time budget (with what was tried). 409: not homed, moving, starts too close.
    """
    return rig.plans.create(body.goal(), role.value)


@router.get("/plans", response_model=PlanList)
def list_plans(rig: RigDep, _role: ReaderDep) -> dict[str, Any]:
    """The most recent plans (newest first)."""
    return {"plans": rig.plans.recent()}


@router.get("/plans/{plan_id}", response_model=PlanOut, responses=errors(404))
def get_plan(plan_id: PlanId, rig: RigDep, _role: ReaderDep) -> dict[str, Any]:
    plan = rig.plans.get(plan_id)
    if plan is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no plan {plan_id}")
    return plan


@router.post(
    "/plans/{plan_id}/execute",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=PlanOut,
    responses=errors(404, 409, 503),
)
def execute_plan(plan_id: PlanId, rig: RigDep, role: OperatorDep) -> dict[str, Any]:
    """Run the plan through the servo loop under the guard; progress in the state's "plan".

    409 if the plan is stale (older map, or the arm has left its start) or already used.
    A stop, a new jog or a guard stop aborts it.
    """
    try:
        return rig.plans.execute(plan_id, role.value)
    except LookupError as exc:
        raise HTTPException(status.HTTP_404_NOT_FOUND, str(exc)) from exc


@router.get("/poses", response_model=PoseList)
def list_poses(rig: RigDep, _role: ReaderDep) -> dict[str, Any]:
    """Named poses: from config and saved by operators."""
    return {"poses": rig.plans.poses()}


@router.post(
    "/poses", status_code=status.HTTP_201_CREATED, response_model=SavedPose, responses=errors(409)
)
def save_pose(body: SavePoseRequest, rig: RigDep, role: OperatorDep) -> dict[str, Any]:
    """Save the arm's current configuration under a name (persisted)."""
    return {"name": body.name, "q_rad": rig.plans.save_pose(body.name, role.value)}


@router.delete("/poses/{name}", response_model=PoseDeleted, responses=errors(404, 409))
def delete_pose(
    name: Annotated[str, Path(max_length=64)], rig: RigDep, _role: OperatorDep
) -> dict[str, Any]:
    if not rig.plans.delete_pose(name):
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no saved pose {name!r}")
    return {"deleted": name}


def install_plan_errors(app: FastAPI) -> None:
    """Planning refusals carry a reason code and details beside the message."""

    @app.exception_handler(PlanRefused)
    async def _refused(_: Request, exc: PlanRefused) -> JSONResponse:
        return error_response(
            422, exc.reason, str(exc), field=exc.field, details=jsonable_encoder(exc.details)
        )

    @app.exception_handler(PlanConflict)
    async def _conflict(_: Request, exc: PlanConflict) -> JSONResponse:
        return error_response(409, exc.reason, str(exc), details=jsonable_encoder(exc.details))

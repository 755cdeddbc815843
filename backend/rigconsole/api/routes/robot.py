"""The arm: initialize, home, jog, stop, gripper, goto, speed."""

from __future__ import annotations

import numpy as np
from fastapi import APIRouter, status

from rigconsole.api.deps import AnyOperatorDep, OperatorDep, RigDep
from rigconsole.api.limits import rate_limited
from rigconsole.api.openapi import errors
from rigconsole.api.schemas import (
    Accepted,
    GotoAccepted,
    GotoRequest,
    GripperRequest,
    JogAccepted,
    JogRequest,
    SpeedRequest,
)
from rigconsole.control.commands import Mode
from rigconsole.errors import BadRequest

router = APIRouter(prefix="/robot", tags=["robot"])


@router.post(
    "/initialize",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=Accepted,
    responses=errors(503),
)
def initialize(rig: RigDep, role: OperatorDep) -> Accepted:
    """Start the arm controller. Runs in the background; watch robot.busy in the state."""
    rig.initialize(role.value)
    return Accepted(detail="initializing")


@router.post(
    "/home", status_code=status.HTTP_202_ACCEPTED, response_model=Accepted, responses=errors(503)
)
def home(rig: RigDep, role: OperatorDep) -> Accepted:
    """Home the arm (needed before motion). 409 if not initialized or busy."""
    rig.home(role.value)
    return Accepted(detail="homing")


@router.post("/jog", response_model=JogAccepted, responses=errors(503))
def jog(body: JogRequest, rig: RigDep, _role: OperatorDep) -> JogAccepted:
    """Hold a velocity for duration_s (≤ 1 s) through the servo loop and its limits; xyz jogs
    in the base, tool or camera frame."""
    v = body.velocity
    velocity = (v[0], v[1], v[2], v[3], v[4])
    expires = rig.jog(Mode(body.mode), velocity, body.duration_s, frame=body.frame)
    return JogAccepted(mode=body.mode, velocity=v, duration_s=body.duration_s, expires_at_s=expires,
                       frame=body.frame)  # fmt: skip


@router.post("/stop", response_model=Accepted, responses=errors(409, 503))
def stop(rig: RigDep, role: AnyOperatorDep) -> Accepted:
    """Decelerate to a stop at the configured deceleration and hold. Any operator may stop,
    whoever holds the control lease."""
    rig.stop(role.value)
    return Accepted(detail="stopping")


@router.post("/gripper", response_model=Accepted, responses=errors(503))
def gripper(body: GripperRequest, rig: RigDep, _role: OperatorDep) -> Accepted:
    """Set the gripper opening (metres) or open/close it fully."""
    if (body.opening_m is None) == (body.action is None):
        raise BadRequest("give exactly one of opening_m or action", field="opening_m")
    if body.action is not None:
        target = rig.cfg.arm.gripper.max_opening_m if body.action == "open" else 0.0
    else:
        assert body.opening_m is not None
        target = body.opening_m
    if target > rig.cfg.arm.gripper.max_opening_m:
        raise BadRequest(
            f"opening_m is at most {rig.cfg.arm.gripper.max_opening_m}", field="opening_m"
        )
    sent = rig.gripper(target)
    return Accepted(detail=f"gripper to {sent * 1000:.1f} mm")


@router.post(
    "/goto",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=GotoAccepted,
    responses=errors(503),
    dependencies=[rate_limited("goto")],
)
def goto(body: GotoRequest, rig: RigDep, role: OperatorDep) -> GotoAccepted:
    """Move to a named pose or a joint goal: plan a collision-free path, then execute it
    under the guard (as POST /api/plans + /execute). 422 if the goal is out of limits, in
    collision or unreachable in the planning budget; 409 if the arm starts too close."""
    if (body.pose is None) == (body.q_rad is None):
        raise BadRequest("give exactly one of pose or q_rad", field="pose")
    if body.pose is not None:
        poses = rig.cfg.arm.named_poses
        if body.pose not in poses:
            raise BadRequest(
                f"unknown pose {body.pose!r}; known: {', '.join(sorted(poses))}", field="pose"
            )
        q, label = np.array(poses[body.pose]), body.pose
    else:
        assert body.q_rad is not None
        q, label = np.array(body.q_rad), ""
    plan = rig.goto(q, label, role.value)
    return GotoAccepted(
        q_goal_rad=[float(v) for v in q],
        label=label,
        plan_id=plan["id"],
        duration_s=plan["duration_s"],
        detail=f"executing plan {plan['id']}",
    )


@router.put("/speed", response_model=Accepted)
def speed(body: SpeedRequest, rig: RigDep, _role: OperatorDep) -> Accepted:
    """Choose the speed setting (an index into config servo.speed_levels)."""
    levels = rig.cfg.servo.speed_levels
    if body.level >= len(levels):
        raise BadRequest(f"level must be below {len(levels)}", field="level")
    rig.set_speed_level(body.level)
    return Accepted(detail=f"speed {levels[body.level]:.0%}")

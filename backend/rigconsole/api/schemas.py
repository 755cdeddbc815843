"""Request and response bodies. Every physical field says its unit (in its name and its
description), so /docs documents the API completely."""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

Finite = Annotated[float, Field(allow_inf_nan=False)]
Fraction = Annotated[float, Field(ge=-1.0, le=1.0, allow_inf_nan=False)]
# SQLite integers are signed 64-bit: every stored id is 1..2^63-1, so a larger one is a 422
SQLITE_MAX_INT = 2**63 - 1
RowId = Annotated[int, Field(ge=1, le=SQLITE_MAX_INT)]


class StrictBody(BaseModel):
    """Request bodies: no unknown fields, no coercion (``"1"`` is not a number, ``1`` and
    ``"yes"`` are not booleans, ``true`` is not a number)."""

    model_config = ConfigDict(extra="forbid", strict=True)


class JogRequest(StrictBody):
    mode: Literal["joint", "xyz"] = Field(
        description="joint: base, shoulder, elbow, pitch, roll; xyz: x, y, z (base frame), "
        "then tool pitch and roll"
    )
    velocity: list[Fraction] = Field(
        min_length=5, max_length=5, description="fractions (-1..1) of each axis' maximum speed"
    )
    duration_s: Annotated[float, Field(gt=0.0, le=1.0, allow_inf_nan=False)] = Field(
        description="how long to hold the velocity, seconds (at most 1)"
    )
    frame: Literal["base", "tool", "camera"] = Field(
        "base",
        description="xyz mode: the frame of x, y, z: base; tool (x along the gripper's "
        "approach, y left, z up); camera (x where the PTU's cameras look, y left, z up in the "
        "image). Tool and camera frames turn with the arm and the PTU",
    )


class GotoRequest(StrictBody):
    pose: str | None = Field(
        None, max_length=64, description="a named pose from config, e.g. 'scan' or 'home'"
    )
    q_rad: list[Finite] | None = Field(
        None, min_length=5, max_length=5, description="joint goal, radians"
    )

    @field_validator("pose")
    @classmethod
    def _pose_name(cls, v: str | None) -> str | None:
        if v is not None and not v.strip():
            raise ValueError("pose must not be empty")
        return v


class GripperRequest(StrictBody):
    opening_m: Annotated[float, Field(ge=0.0, le=0.1, allow_inf_nan=False)] | None = Field(
        None, description="gripper opening, metres (0 = closed)"
    )
    action: Literal["open", "close"] | None = None


class SpeedRequest(StrictBody):
    level: int = Field(ge=0, le=1000, description="index into the configured speed levels")


class PtuRequest(StrictBody):
    pan_rad: Finite = Field(description="pan angle, radians; 0 looks along the forearm, + left")
    tilt_rad: Finite = Field(description="tilt angle, radians; + up")


class OverrideRequest(StrictBody):
    active: bool = Field(description="true engages the collision override, false releases it")


class UnmappedRequest(StrictBody):
    active: bool = Field(
        description="true acknowledges motion without a scanned map (held: send it again "
        "within guard.unmapped_timeout_s), false releases it"
    )


class Accepted(BaseModel):
    accepted: bool = True
    detail: str = ""


class JogAccepted(Accepted):
    mode: str
    velocity: list[float]
    duration_s: float
    expires_at_s: float = Field(description="servo-clock time when the jog ends, seconds")
    frame: str = Field("base", description="the frame of an xyz jog's x, y, z")


class GotoAccepted(Accepted):
    q_goal_rad: list[float]
    label: str
    plan_id: int | None = Field(None, description="the plan being executed (GET /api/plans/{id})")
    duration_s: float | None = Field(None, description="the plan's duration at the set speed, s")


class PtuState(BaseModel):
    pan_rad: float
    tilt_rad: float
    pan_min_rad: float
    pan_max_rad: float
    tilt_min_rad: float
    tilt_max_rad: float
    fault: str | None = None
    age_s: float = Field(description="age of the last position reading, seconds")


class EventOut(BaseModel):
    id: int
    t_unix_s: float
    kind: str
    role: str
    message: str
    data: dict[str, object]


class EventsPage(BaseModel):
    events: list[EventOut]
    next_after_id: int = Field(description="pass as after_id to get the next page")


class ErrorBody(BaseModel):
    """Every error answer (401, 403, 404, 405, 409, 413, 422, 429, 503): a stable code for
    programs, a sentence for people, and for some codes more (``field``, ``details``,
    ``device``, ``retry_after_s``)."""

    model_config = ConfigDict(extra="allow")

    error: str = Field(description="a stable code, e.g. unauthorized, conflict, out_of_reach")
    detail: str = Field(description="what went wrong, for people")
    field: str | None = Field(None, description="the refused field, when one is to blame")


class ValidationIssue(BaseModel):
    loc: list[str] = Field(description="where: body|query|path|header, then the field's path")
    msg: str
    type: str


class ValidationErrorBody(ErrorBody):
    """422: a value was refused; ``field`` names the first, ``errors`` lists them all."""

    errors: list[ValidationIssue] = []


def finite_list(values: list[float]) -> bool:
    return all(math.isfinite(v) for v in values)

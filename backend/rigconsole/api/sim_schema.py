"""Request and response bodies of the scenario API (``/api/sim/``, api/routes/sim.py). Base
frame, metres, radians, volts; strict like every body (api/schemas.py)."""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import BaseModel, Field, model_validator

from rigconsole.api.schemas import StrictBody
from rigconsole.config import Primitive

Coord = Annotated[float, Field(ge=-10.0, le=10.0, allow_inf_nan=False)]
Offset = Annotated[float, Field(ge=-5.0, le=5.0, allow_inf_nan=False)]
Size = Annotated[float, Field(gt=0.0, le=5.0, allow_inf_nan=False)]
Component = Annotated[float, Field(ge=-1.0, le=1.0, allow_inf_nan=False)]
Yaw = Annotated[float, Field(ge=-2 * math.pi, le=2 * math.pi, allow_inf_nan=False)]
NAME_PATTERN = r"^[A-Za-z0-9_.-]{1,64}$"
ObstacleName = Annotated[
    str,
    Field(
        pattern=NAME_PATTERN,
        description="unique name: letters, digits, '_', '.', '-' (1..64)",
        examples=["crate"],
    ),
]
Point = Annotated[list[Coord], Field(min_length=3, max_length=3)]
Direction = Annotated[
    list[Component], Field(min_length=3, max_length=3, description="a direction, not zero")
]


def _nonzero(v: list[float] | None, what: str) -> None:
    if v is not None and math.hypot(*v) < 1e-6:
        raise ValueError(f"{what} must not be zero")


class BoxObstacle(StrictBody):
    kind: Literal["box"]
    name: ObstacleName
    centre_m: Point = Field(description="the box's centre, base frame, metres")
    half_extents_m: Annotated[list[Size], Field(min_length=3, max_length=3)] = Field(
        description="half sizes along x, y, z before the yaw, metres"
    )
    yaw_rad: Yaw = Field(0.0, description="turn about the base z axis, radians")


class CylinderObstacle(StrictBody):
    kind: Literal["cylinder"]
    name: ObstacleName
    centre_m: Point = Field(description="the centre of its axis, base frame, metres")
    axis: Direction = Field(default_factory=lambda: [0.0, 0.0, 1.0])
    radius_m: Size
    half_length_m: Size = Field(description="along the axis either side of the centre, metres")

    @model_validator(mode="after")
    def _axis(self) -> CylinderObstacle:
        _nonzero(self.axis, "axis")
        return self


class SphereObstacle(StrictBody):
    kind: Literal["sphere"]
    name: ObstacleName
    centre_m: Point = Field(description="base frame, metres")
    radius_m: Size


class PlaneObstacle(StrictBody):
    kind: Literal["plane"]
    name: ObstacleName
    centre_m: Point = Field(description="a point on the plane, base frame, metres")
    normal: Direction = Field(description="outward: the solid is the half-space below")

    @model_validator(mode="after")
    def _normal(self) -> PlaneObstacle:
        _nonzero(self.normal, "normal")
        return self


Obstacle = Annotated[
    BoxObstacle | CylinderObstacle | SphereObstacle | PlaneObstacle, Field(discriminator="kind")
]


AnyObstacle = BoxObstacle | CylinderObstacle | SphereObstacle | PlaneObstacle


def to_primitive(body: AnyObstacle) -> Primitive:
    fields = body.model_dump()
    return Primitive.model_validate(
        {k: tuple(v) if isinstance(v, list) else v for k, v in fields.items()}
    )


class ObstacleOut(BaseModel):
    """A solid of the true world; the fields its kind does not use are null."""

    kind: Literal["box", "cylinder", "sphere", "plane"]
    name: str
    centre_m: list[float] = Field(description="centre (plane: a point on it), base frame, m")
    half_extents_m: list[float] | None = Field(None, description="box: half sizes, metres")
    yaw_rad: float | None = Field(None, description="box: turn about base z, radians")
    axis: list[float] | None = Field(None, description="cylinder: axis direction (unit)")
    radius_m: float | None = Field(None, description="cylinder, sphere: radius, metres")
    half_length_m: float | None = Field(None, description="cylinder: half length, metres")
    normal: list[float] | None = Field(None, description="plane: outward normal (unit)")


_USES = {
    "box": ("half_extents_m", "yaw_rad"),
    "cylinder": ("axis", "radius_m", "half_length_m"),
    "sphere": ("radius_m",),
    "plane": ("normal",),
}


def from_primitive(p: Primitive) -> ObstacleOut:
    fields = {k: list(v) if isinstance(v, tuple) else v for k, v in p.model_dump().items()}
    used = {k: fields[k] for k in _USES[p.kind]}
    return ObstacleOut(kind=p.kind, name=p.name, centre_m=fields["centre_m"], **used)


class ObstacleList(BaseModel):
    obstacles: list[ObstacleOut] = Field(description="the true world's solids, in order")


class MoveRequest(StrictBody):
    by_m: Annotated[list[Offset], Field(min_length=3, max_length=3)] | None = Field(
        None, description="move by this offset, base frame, metres"
    )
    to_m: Point | None = Field(None, description="move the centre here, base frame, metres")
    yaw_rad: Yaw | None = Field(None, description="boxes: the new yaw, radians")

    @model_validator(mode="after")
    def _one(self) -> MoveRequest:
        if self.by_m is None and self.to_m is None and self.yaw_rad is None:
            raise ValueError("give by_m, to_m or yaw_rad")
        if self.by_m is not None and self.to_m is not None:
            raise ValueError("give by_m or to_m, not both")
        return self


class PtuFault(StrictBody):
    device: Literal["ptu"]
    fault: Literal["silent", "garbled", "unplugged", "power_cycle"] = Field(
        description="silent: answers nothing; garbled: line noise; unplugged: the serial port "
        "is gone; power_cycle: switched off and on once (a reset, not a lasting fault)"
    )


class RangeFault(StrictBody):
    device: Literal["range"]
    fault: Literal["silent", "stuck"] = Field(
        description="silent: the USB-I2C bridge answers nothing; stuck: a sensor's output "
        "stays at value_v"
    )
    sensor: Annotated[int, Field(ge=0, le=7)] | None = Field(
        None, description="stuck: which sensor (index in rig.range.sensors); none: every one"
    )
    value_v: Annotated[float, Field(ge=0.0, le=5.0, allow_inf_nan=False)] | None = Field(
        None, description="stuck: the output voltage, volts"
    )

    @model_validator(mode="after")
    def _stuck(self) -> RangeFault:
        if self.fault == "stuck" and self.value_v is None:
            raise ValueError("a stuck sensor needs value_v")
        if self.fault == "silent" and (self.value_v is not None or self.sensor is not None):
            raise ValueError("silent takes no sensor or value_v: the whole bridge is silent")
        return self


class CameraFault(StrictBody):
    device: Literal["camera"]
    fault: Literal["lost"] = Field(description="both cameras deliver NO SIGNAL frames")


class ArmFault(StrictBody):
    device: Literal["arm"]
    fault: Literal["controller_fault"] = Field(
        description="the controller brakes and refuses setpoints until cleared"
    )
    reason: str | None = Field(None, max_length=200, description="what to report")


FaultRequest = Annotated[
    PtuFault | RangeFault | CameraFault | ArmFault, Field(discriminator="device")
]
FaultDevice = Literal["ptu", "range", "camera", "arm"]


class FaultState(BaseModel):
    ptu: Literal["silent", "garbled", "unplugged"] | None = Field(description="injected")
    range_silent: bool
    range_stuck_v: dict[str, float] = Field(description="sensor index -> stuck voltage, volts")
    camera_lost: bool
    arm: str | None = Field(description="the injected controller fault's reason")
    time_scale: float | None = Field(description="simulated seconds per real second")
    world_version: int = Field(description="counts the true world's changes")


class TimeScaleRequest(StrictBody):
    time_scale: Annotated[float, Field(ge=0.1, le=1000.0, allow_inf_nan=False)] = Field(
        description="simulated seconds per real second (homing takes 20 s of it)"
    )


class TimeScale(BaseModel):
    time_scale: float = Field(description="simulated seconds per real second")


class ResetRequest(StrictBody):
    keep_obstacles: bool = Field(
        False, description="keep the world as the scenario left it (default: the configured one)"
    )


class SimOverview(BaseModel):
    time_scale: float = Field(description="simulated seconds per real second")
    obstacles: list[ObstacleOut]
    faults: FaultState

"""Commands the servo loop accepts. Velocities are fractions (-1..1) of each axis' max speed."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from rigconsole.hardware.protocols import F64


class Mode(StrEnum):
    JOINT = "joint"
    XYZ = "xyz"


class JogFrame(StrEnum):
    """The frame an xyz jog's x, y, z are in: ``base`` (fixed), ``tool`` (x along the gripper's
    approach, y left, z up from the jaws), ``camera`` (the PTU head: x where the cameras look,
    y left in the image, z up in the image). Tool and camera frames move with the arm."""

    BASE = "base"
    TOOL = "tool"
    CAMERA = "camera"


# the tool frame in DH frame 5 (z5 is the approach): columns x_tool = z5, y_tool = -y5, z = x5
R_LINK5_TOOL = np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])


class ServoStatus(StrEnum):
    """Why the servo loop is doing what it does (reported in state)."""

    IDLE = "idle"  # no command; holding
    MOVING = "moving"  # following a velocity command
    GOTO = "goto"  # moving to a joint goal
    PLAN = "plan"  # following a planned trajectory
    STOPPING = "stopping"  # decelerating after a stop request
    STALE = "stale"  # the last command timed out (watchdog): decelerating / holding
    AT_LIMIT = "at_limit"  # a joint limit holds the motion back
    IK_LIMIT = "ik_limit"  # xyz mode: near a singularity or out of reach; motion scaled down
    NOT_READY = "not_ready"  # the arm is not initialized/homed
    FAULT = "fault"  # the arm device failed


@dataclass(frozen=True)
class VelocityCommand:
    """Hold ``velocity`` (fractions of max speed per axis) until ``expires_at_s``.

    joint mode: base, shoulder, elbow, pitch, roll. xyz mode: x, y, z in ``frame`` (base by
    default; see :class:`JogFrame`), then pitch, roll of the tool. ``R_link3_camera``: the
    camera frame's rotation in DH frame 3 at the PTU angles when the command was given.
    """

    mode: Mode
    velocity: tuple[float, float, float, float, float]
    issued_at_s: float
    expires_at_s: float
    source: str = "api"
    seq: int = 0
    frame: JogFrame = JogFrame.BASE
    R_link3_camera: F64 | None = None

    def __post_init__(self) -> None:
        if self.frame is JogFrame.CAMERA and self.R_link3_camera is None:
            raise ValueError("a camera-frame jog needs the camera's rotation (R_link3_camera)")
        if len(self.velocity) != 5:
            raise ValueError("velocity needs 5 components")
        for v in self.velocity:
            if not math.isfinite(v) or abs(v) > 1.0:
                raise ValueError("velocity components must be finite and within -1..1")


@dataclass(frozen=True)
class GotoCommand:
    """Move to a joint goal (a straight joint-space move under the limits)."""

    q_goal_rad: F64
    issued_at_s: float
    source: str = "api"
    label: str = ""
    path: tuple[F64, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        if np.asarray(self.q_goal_rad).shape != (5,):
            raise ValueError("q_goal_rad needs 5 values")


@dataclass(frozen=True)
class TrajectoryCommand:
    """Follow a planned trajectory: ``q_rad`` (K, 5) sampled every servo period (planning/).

    The servo follows the samples in order, at most one sample ahead of where the setpoint is,
    so when the guard slows the arm it stays on the planned path and arrives later.
    """

    q_rad: F64
    issued_at_s: float
    source: str = "plan"
    plan_id: int = 0

    def __post_init__(self) -> None:
        q = np.asarray(self.q_rad)
        if q.ndim != 2 or q.shape[1] != 5 or q.shape[0] < 1 or not np.all(np.isfinite(q)):
            raise ValueError("q_rad needs (K, 5) finite values")

    @property
    def q_goal_rad(self) -> F64:
        goal: F64 = np.asarray(self.q_rad[-1], dtype=np.float64)
        return goal


@dataclass(frozen=True)
class StopCommand:
    issued_at_s: float
    source: str = "api"


Command = VelocityCommand | GotoCommand | TrajectoryCommand | StopCommand

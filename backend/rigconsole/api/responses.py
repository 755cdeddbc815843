"""Response bodies of the plan, pose, scan, map, video and console routes (the state and the
guard are in api/state_schema.py, the arm and PTU in api/schemas.py). Field names are what the
routes have always returned; models allow extra fields so a richer source still validates."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from rigconsole.api.state_schema import VideoStats
from rigconsole.config import IceServer
from rigconsole.operator_config import GamepadConfig, TeleopConfig


class _Out(BaseModel):
    model_config = ConfigDict(extra="allow")


# ---- plans and poses ------------------------------------------------------------------------
class PlanOut(_Out):
    """A plan: its goal, path, timing and clearance (POST /api/plans, GET /api/plans/{id})."""

    id: int
    status: str = Field(description="planned, executing, complete, aborted")
    reason: str = ""
    q_start_rad: list[float]
    q_goal_rad: list[float]
    waypoints_rad: list[list[float]]
    duration_s: float
    path_length_rad: float
    tcp_path_length_m: float | None = None
    tcp_path_m: list[list[float]] | None = None
    min_clearance_m: float | None = Field(None, description="null: beyond the world's horizon")
    min_clearance_link: str | None = None
    min_self_clearance_m: float | None = None
    margin_m: float | None = None
    planning_time_ms: float | None = None
    world_version: int | None = None
    map_id: str | None = None
    goal: dict[str, Any] = Field(default_factory=dict, description="the goal as requested")
    ptu_goal_rad: list[float] | None = None
    tried: list[dict[str, Any]] = Field(default_factory=list, description="planner statistics")
    executable: bool | None = Field(None, description="false for a plan from before a restart")


class PlanSummary(_Out):
    id: int
    status: str
    reason: str
    goal: dict[str, Any]
    duration_s: float | None


class PlanList(BaseModel):
    plans: list[PlanSummary] = Field(description="newest first")


class NamedPose(_Out):
    q_rad: list[float]
    source: str = Field(description="config or saved")


class PoseList(BaseModel):
    poses: dict[str, NamedPose]


class SavedPose(BaseModel):
    name: str
    q_rad: list[float]


class PoseDeleted(BaseModel):
    deleted: str


# ---- scans and the map ----------------------------------------------------------------------
class ScanCoverage(BaseModel):
    """How much of its pattern a scan sampled (mapping/coverage.py)."""

    readings_taken: int
    readings_planned: int
    fraction: float = Field(description="0..1 of the pattern sampled at its planned density")
    largest_gap_rad: float = Field(description="the largest angle between readings on a sweep")
    missing: list[int] = Field(description="sweeps (main) or steps (local) a resume rescans")
    min_interval_s: float | None = Field(description="shortest time between two readings")
    faster_than_sensor: bool = Field(description="read faster than the sensors measure")
    centre: list[float] | None = Field(None, description="a local scan's grid centre (rad)")


class ScanOut(_Out):
    """A stored scan (no points: GET /api/scans/{id}/points)."""

    id: int
    kind: str = Field(description="main, local or import")
    status: str = Field(
        description="running, complete, incomplete (below scan.min_coverage: resumable), "
        "cancelled or failed"
    )
    parameters: dict[str, Any]
    started_unix_s: float
    ended_unix_s: float | None
    duration_s: float | None
    q_rad: list[float] | None = Field(description="the arm pose the scan was taken at, rad")
    reading_count: int
    point_count: int
    message: str
    role: str
    progress: float = Field(description="0..1")
    frame: str = "base"
    active_map: bool = Field(description="part of the active map")
    coverage: ScanCoverage | None = Field(None, description="null for imports and old scans")


class ScanList(BaseModel):
    scans: list[ScanOut] = Field(description="newest first")


class ScanPoints(BaseModel):
    id: int
    frame: str = "base"
    unit: str = "m"
    points_m: list[list[float]] = Field(description="(N, 3) base frame, metres")


class MapChoice(_Out):
    """The active map as chosen (PUT /api/map): the collision world rebuilds in the background."""

    scan_ids: list[int] = Field(description="the scans whose union is the active map")
    point_count: int
    default: bool = Field(description="true: the latest complete scan (no explicit choice)")


class MapState(MapChoice):
    world_point_count: int = Field(description="points in the collision world now")
    live: dict[str, Any] | None = Field(
        None,
        description="the live map (mapping.live): points removed as stale, voxel counts "
        "(free / occupied / unknown), memory in bytes",
    )


class ScanDeleted(BaseModel):
    deleted: int
    map: MapState


# ---- video and the console page -------------------------------------------------------------
class IceInfo(BaseModel):
    ice_servers: list[IceServer] = Field(description="STUN/TURN servers a page should use")
    ice_transport_policy: Literal["all", "relay"] = Field(
        description="'relay': use only relayed (TURN) candidates"
    )
    ice_expires_s: float | None = Field(
        description="unix time the minted TURN credential lapses; null without TURN"
    )


class VideoInfo(VideoStats, IceInfo):
    route: str = Field("direct", description="how the caller should watch now: janus or direct")


class PtuLimitsOut(BaseModel):
    pan_min: float
    pan_max: float
    tilt_min: float
    tilt_max: float


class ConsoleConfigOut(BaseModel):
    role: str = Field(description="operator or supervisor: the caller's role")
    protocol_version: int
    gamepad: GamepadConfig
    teleop: TeleopConfig
    command_timeout_s: float
    speed_levels: list[float]
    ptu_limits_rad: PtuLimitsOut
    named_poses: list[str]


class TeleopSchema(BaseModel):
    version: int = Field(description="the /ws/teleop protocol version")
    client_messages: dict[str, Any] = Field(description="JSON Schema of the client messages")

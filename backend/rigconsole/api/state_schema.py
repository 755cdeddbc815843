"""The rig's state as typed models: ``GET /api/state``, every ``/ws/state`` message and the
``state`` of ``/ws/teleop`` state messages are one :class:`RigState` (published in OpenAPI as
``RigState``; ``GET /api/state/schema`` serves its JSON Schema).

Field names are the fixed interface (DESIGN.md "Fixed interfaces"); more fields are welcome,
renames are not. Every physical field carries its unit; a value that is not finite (no
reading, beyond the horizon) is ``null``.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class _Out(BaseModel):
    # fields added by a newer source pass through (more fields are welcome)
    model_config = ConfigDict(extra="allow", serialize_by_alias=True, validate_by_name=True)


class RobotState(_Out):
    q_rad: list[float] = Field(description="measured joint angles (5), radians")
    setpoint_q_rad: list[float] = Field(description="the servo loop's setpoint (5), radians")
    qd_rad_s: list[float] = Field(description="setpoint joint velocities (5), rad/s")
    tcp_m: list[float] = Field(description="tool centre point in the base frame (x, y, z), m")
    tool_pitch_rad: float
    tool_roll_rad: float
    homed: bool
    initialized: bool
    busy: str | None = Field(description="initializing, homing, ... or null when idle")
    gripper_m: float = Field(description="gripper opening, metres")
    mode: str = Field(description="joint or xyz")
    speed_level: int
    speed_fraction: float = Field(description="the speed setting as a fraction of the maximum")
    status: str
    command_source: str | None = None
    phase: str = Field(
        description="the motion arbiter's phase (core/arbiter.py): warming_up, "
        "not_initialized, initializing, not_homed, homing, idle, scan_hold, plan; core_down "
        "while the control core is not running"
    )
    operation_error: str | None = Field(None, description="why the last initialize/home failed")


class PtuLimits(_Out):
    pan_min: float
    pan_max: float
    tilt_min: float
    tilt_max: float


class PtuStatus(_Out):
    pan_rad: float
    tilt_rad: float
    limits_rad: PtuLimits
    fault: str | None = None
    age_s: float | None = Field(description="age of the last position reading, seconds")


class SensorState(_Out):
    voltages_v: list[float] = Field(description="the IR sensors' output voltages, volts")
    distances_m: list[float | None] = Field(description="distances (null: out of range), m")
    fault: str | None = None


class GuardState(_Out):
    """The collision guard explained (also ``GET /api/guard``). Before the first servo tick
    only status, clearance_m, margin_m, override and no_map are known."""

    status: str = Field(description="clear, slowing, stopped, moving_away, override, ...")
    clearance_m: float | None = Field(description="at the current setpoint; null: beyond reach")
    margin_m: float = Field(description="clearance needed ahead at the current speed, m")
    override: bool
    no_map: bool
    required_m: float | None = None
    stopping_distance_m: float | None = None
    slow_down_m: float | None = None
    speed_scale: float | None = None
    closest_capsule: str | None = None
    closest_point_m: list[float] | None = None
    obstacle: str | None = None
    other_capsule: str | None = None
    override_expires_in_s: float | None = None
    override_by: str | None = None
    map_points: int | None = None
    map_id: str | None = None
    map_age_s: float | None = None
    stops: int | None = None
    reason: str | None = None
    base_margin_m: float | None = None
    uncertainty_m: float = Field(
        0.0, description="the map's uncertainty at the closest point, kept on top of the margin, m"
    )
    point_spacing_m: float | None = Field(
        None, description="the map's point spacing around the closest point (GET /api/guard), m"
    )
    unknown_distance_m: float | None = Field(
        None, description="the arm's distance to never-observed space (null: no live map), m"
    )
    unknown_speed_cap: float = Field(
        1.0, description="the speed cap near unknown space (guard.unknown_policy), 0..1"
    )


class ScanProgress(_Out):
    id: int
    kind: str
    status: str = Field(description="running, complete, cancelled or failed")
    progress: float = Field(description="0..1")
    point_count: int


class LeaseRequest(_Out):
    from_: str = Field(alias="from", description="who asks for control")
    age_s: float
    passes_in_s: float


class LeaseState(_Out):
    holder: str | None = Field(description="the label of the connection holding control")
    held_for_s: float | None
    operators: int = Field(description="operator connections on /ws/teleop")
    request: LeaseRequest | None
    you_hold: bool | None = Field(None, description="/ws/teleop only: this connection holds it")
    request_yours: bool | None = None


class PlanProgress(_Out):
    id: int
    status: str
    progress: float = Field(description="0..1")
    duration_s: float
    reason: str
    elapsed_s: float | None


class VideoClient(_Out):
    id: int
    role: str
    state: str
    fps: float | None = None
    fps_min: float | None = None
    latency_ms: float | None = None
    mbps: float | None = None
    route: str = Field("direct", description="direct (the console's own peer) or janus")
    layer: str | None = Field(None, description="through Janus: high, or low (thin links)")


class VideoAudience(_Out):
    """Who watches (video/service.py): the supervisor page shows it."""

    watching: int = Field(description="viewers now, every route and role")
    direct: dict[str, int] = Field(description="direct peers per role")
    janus: dict[str, int] = Field(description="viewers through Janus per role")
    route: dict[str, str] = Field(description="how each role's pages watch now: janus or direct")
    max_direct: dict[str, int] = Field(description="direct peers allowed per role")


class JanusServerState(_Out):
    index: int
    state: str = Field(description="up, connecting or down")
    reason: str | None = Field(description="why it is down, or null")
    room: int
    feed: int | None = Field(description="the console's publisher id in the room")
    layers: list[str]
    watching: dict[str, int] = Field(description="viewers per layer through this server")
    upstream_tracks: dict[str, int] = Field(
        description="tracks the console sends this server per eye (one per layer)"
    )
    connects: int


class JanusState(_Out):
    """Video through Janus (video/janus.py); never its address or secrets."""

    configured: bool
    up: bool = False
    operator_route: str | None = None
    servers: list[JanusServerState] = []
    viewers: dict[str, int] = {}
    max_viewers: dict[str, int] = {}


class VideoStats(_Out):
    enabled: bool
    codec: str
    presets: list[str]
    rate_hz: float
    preset: str
    fanout: bool
    viewers: int
    signal: bool
    fps: float
    fps_min: float
    mbps_per_eye: float | None = Field(
        description="encoded Mbit/s per eye; null with fan-out off (each viewer's sender "
        "encodes for itself and its bytes are not counted here)"
    )
    encode_ms: float | None
    latency_ms: float | None
    clients: list[VideoClient]
    low_layer_subscribers: int = 0
    audience: VideoAudience | None = None
    janus: JanusState | None = None
    notice: str | None = Field(
        None, description="why supervisors watch through direct peers when Janus is configured"
    )


class LoopState(_Out):
    rate_hz: float
    tick: int
    t_s: float = Field(description="the servo clock, seconds")
    period_ms_p50: float
    period_ms_p99: float
    compute_ms_p50: float
    compute_ms_p99: float
    period_ms_max: float = Field(0.0, description="the longest period in the window, ms")
    compute_ms_max: float = Field(0.0, description="the longest tick computation, ms")
    overruns: int


class DriverTimeouts(_Out):
    ptu: int = Field(description="PTU driver timeouts since the core started")
    range: int = Field(description="range-sensor driver timeouts since the core started")


class CoreInfo(_Out):
    """The control core process (core/): the servo loop, the guard, the devices."""

    up: bool
    reason: str | None = Field(description="why the core is down, or null")
    phase: str = Field(description="the motion arbiter's phase, or core_down")
    pid: int
    shm_name: str | None = Field(description="its state segment (core/seqlock.py)")
    restarts: int
    uptime_s: float
    web_link_ok: bool = Field(description="the web process's heartbeat is fresh")
    scheduling: str = Field(description="the OS priority the core got")
    scan_hold: int | None = Field(description="the scan holding the arm and PTU, or null")
    driver_timeouts: DriverTimeouts


class SimState(_Out):
    true_clearance_m: float | None = Field(
        description="exact clearance between the arm model and the world's geometry, m"
    )
    contacts: int = Field(description="control ticks the arm has spent in contact")
    time_scale: float


class RigState(_Out):
    """The whole rig's state (``GET /api/state``, ``/ws/state``)."""

    robot: RobotState
    ptu: PtuStatus
    sensors: SensorState
    guard: GuardState
    scan: ScanProgress | None = Field(description="the running (or last) scan, or null")
    lease: LeaseState
    plan: PlanProgress | None = Field(description="the running (or last) plan, or null")
    video: VideoStats | None = Field(description="null when video is off")
    loop: LoopState
    core: CoreInfo
    sim: SimState | None = Field(None, description="simulation only")

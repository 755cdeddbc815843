"""Rig configuration: frozen pydantic models for ``config/*.toml``.

Robot geometry (DH table, limits, capsules, named poses), the rig's devices, the servo loop and
the simulated world are data, not code. Every physical field carries its unit in its name.
Loading layers TOML files over the defaults; a bad value is refused with the file, the field
and the reason (:class:`ConfigError`).
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from rigconsole.er4u_config import ArmDeviceConfig
from rigconsole.janus_config import DEFAULT_DIRECT_CAPS, DirectoryConfig, JanusConfig, Role
from rigconsole.limits_config import LimitsConfig
from rigconsole.mapping_config import MappingConfig
from rigconsole.operator_config import GamepadConfig, SessionConfig, TeleopConfig
from rigconsole.recorder_config import RecorderConfig
from rigconsole.scan_params import ScanConfig

DEFAULT_CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"
DEFAULT_FILES = (
    "arm.toml",
    "rig.toml",
    "servo.toml",
    "guard.toml",
    "sim.toml",
    "video.toml",
    "teleop.toml",
    "gamepad.toml",
    "scan.toml",
    "sessions.toml",
    "limits.toml",
    "recorder.toml",
)

Vec3 = tuple[float, float, float]
NJOINTS = 5


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class DHLink(_Frozen):
    """One row of the standard DH table: A_i = Rz(theta) Tz(d) Tx(a) Rx(alpha), theta = q_i."""

    a_m: float
    alpha_rad: float
    d_m: float


class JointLimits(_Frozen):
    name: str
    min_rad: float
    max_rad: float
    max_speed_rad_s: Annotated[float, Field(gt=0)]
    max_accel_rad_s2: Annotated[float, Field(gt=0)]

    @model_validator(mode="after")
    def _ordered(self) -> JointLimits:
        if not self.min_rad < self.max_rad:
            raise ValueError(f"joint {self.name}: min_rad must be below max_rad")
        return self


class Capsule(_Frozen):
    """A capsule fixed to DH frame ``link`` (0 = base): segment p0..p1 in that frame, radius."""

    name: str
    link: Annotated[int, Field(ge=0, le=NJOINTS)]
    p0_m: Vec3
    p1_m: Vec3
    radius_m: Annotated[float, Field(gt=0, le=0.5)]
    # static parts (the base) never move relative to the world: left out of world checks.
    world_check: bool = True
    group: str = ""


class GripperConfig(_Frozen):
    max_opening_m: Annotated[float, Field(gt=0, le=0.1)] = 0.070
    speed_m_s: Annotated[float, Field(gt=0)] = 0.03


class PtuMount(_Frozen):
    """Where the pan/tilt unit sits on the forearm (DH frame 3)."""

    # position of the PTU rotation centre in frame 3
    origin_link3_m: Vec3 = (-0.110, -0.075, 0.0)
    # pan axis in frame 3 (unit vector); pan 0 / tilt 0 looks along +x of frame 3 (the forearm)
    pan_axis_link3: Vec3 = (0.0, -1.0, 0.0)


class ArmConfig(_Frozen):
    dh: list[DHLink]
    joints: list[JointLimits]
    # Cartesian (xyz mode) speed caps; the vendor planner caps linear speed at 0.20 m/s
    max_tcp_speed_m_s: Annotated[float, Field(gt=0, le=0.6)] = 0.20
    max_tool_rate_rad_s: Annotated[float, Field(gt=0)] = 1.0
    gripper: GripperConfig = GripperConfig()
    named_poses: dict[str, list[float]]
    capsules: list[Capsule]
    # pairs of capsule groups checked for self-collision
    self_collision_groups: list[tuple[str, str]] = []
    ptu_mount: PtuMount = PtuMount()
    # time the real arm takes to home (the simulated one mimics it)
    homing_time_s: Annotated[float, Field(ge=0)] = 20.0
    initialize_time_s: Annotated[float, Field(ge=0)] = 2.0

    @field_validator("dh")
    @classmethod
    def _five_links(cls, v: list[DHLink]) -> list[DHLink]:
        if len(v) != NJOINTS:
            raise ValueError(f"the DH table needs {NJOINTS} rows, got {len(v)}")
        return v

    @field_validator("joints")
    @classmethod
    def _five_joints(cls, v: list[JointLimits]) -> list[JointLimits]:
        if len(v) != NJOINTS:
            raise ValueError(f"need {NJOINTS} joints, got {len(v)}")
        return v

    @model_validator(mode="after")
    def _poses_within_limits(self) -> ArmConfig:
        for name, q in self.named_poses.items():
            if len(q) != NJOINTS:
                raise ValueError(f"named pose {name!r} needs {NJOINTS} joint values")
            for j, (qi, lim) in enumerate(zip(q, self.joints, strict=True)):
                if not lim.min_rad <= qi <= lim.max_rad:
                    raise ValueError(f"named pose {name!r}: joint {j} ({lim.name}) out of limits")
        for required in ("home", "scan"):
            if required not in self.named_poses:
                raise ValueError(f"named pose {required!r} is required")
        groups = {c.group for c in self.capsules}
        for a, b in self.self_collision_groups:
            for g in (a, b):
                if g not in groups:
                    raise ValueError(f"self_collision_groups names unknown group {g!r}")
        return self


class SerialPort(_Frozen):
    port: str = ""
    baud: Annotated[int, Field(gt=0)] = 9600
    timeout_s: Annotated[float, Field(gt=0, le=10)] = 0.5


class DeviceConfig(_Frozen):
    driver: Literal["sim", "serial"] = "sim"
    serial: SerialPort = SerialPort()

    @model_validator(mode="after")
    def _port_for_serial(self) -> DeviceConfig:
        if self.driver == "serial" and not self.serial.port:
            raise ValueError("driver 'serial' needs serial.port")
        return self


class RangeSensorConfig(_Frozen):
    # voltage -> distance table (GP2D12 curve), volts descending with distance ascending
    table_v: list[float]
    table_m: list[float]
    # A/D: PCF8591 channel and reference
    adc_channel: Annotated[int, Field(ge=0, le=3)]
    # sensor position in the PTU head frame (x forward, y left, z up), metres
    offset_head_m: Vec3
    min_range_m: float = 0.10
    max_range_m: float = 0.80

    @model_validator(mode="after")
    def _table(self) -> RangeSensorConfig:
        if len(self.table_v) != len(self.table_m) or len(self.table_v) < 2:
            raise ValueError("table_v and table_m need the same length (at least 2)")
        if any(b >= a for a, b in zip(self.table_v, self.table_v[1:], strict=False)):
            raise ValueError("table_v must strictly decrease")
        if any(b <= a for a, b in zip(self.table_m, self.table_m[1:], strict=False)):
            raise ValueError("table_m must strictly increase")
        return self


class RangeConfig(DeviceConfig):
    serial: SerialPort = SerialPort(baud=38400)
    # 8-bit I2C write address of the PCF8591 A/D behind the BV4221
    adc_address: Annotated[int, Field(ge=0, le=254)] = 0x90
    adc_vref_v: Annotated[float, Field(gt=0)] = 5.0
    sensors: list[RangeSensorConfig]


class CameraConfig(_Frozen):
    driver: Literal["sim", "opencv"] = "sim"
    left_device: str = "0"
    right_device: str = "1"
    baseline_m: Annotated[float, Field(gt=0, le=0.2)] = 0.063
    hfov_deg: Annotated[float, Field(gt=10, lt=170)] = 63.0


class RigConfig(_Frozen):
    arm: ArmDeviceConfig = ArmDeviceConfig()
    ptu: DeviceConfig = DeviceConfig()
    range: RangeConfig
    cameras: CameraConfig = CameraConfig()


class ServoConfig(_Frozen):
    rate_hz: Annotated[float, Field(ge=50, le=1000)] = 100.0
    # a command older than this is stale: decelerate to stop
    command_timeout_s: Annotated[float, Field(gt=0, le=1.0)] = 0.1
    # a REST jog holds its velocity at most this long
    max_jog_duration_s: Annotated[float, Field(gt=0, le=1.0)] = 1.0
    # operator speed setting: fraction of the maximum joint/TCP speed
    speed_levels: list[Annotated[float, Field(gt=0, le=1)]] = [0.1, 0.25, 0.5, 0.75, 1.0]
    default_speed_level: int = 1
    # deceleration used for stops, as a fraction of each joint's max acceleration
    stop_decel_fraction: Annotated[float, Field(gt=0, le=1)] = 1.0
    # pose moves (goto) settle when every joint is within this of the goal
    goto_tolerance_rad: Annotated[float, Field(gt=0, le=0.05)] = 0.002
    # the control core stops the arm when the web process sends no heartbeat for this long
    # (it stalled or died: the same as a lost operator link; control/loop.py's watchdog covers
    # teleop commands, this covers REST jogs and plans, which hold longer)
    web_link_timeout_s: Annotated[float, Field(gt=0, le=2.0)] = 0.5
    # the web process sends its heartbeat this often
    heartbeat_period_s: Annotated[float, Field(gt=0, le=0.5)] = 0.05

    @model_validator(mode="after")
    def _levels(self) -> ServoConfig:
        if not 0 <= self.default_speed_level < len(self.speed_levels):
            raise ValueError("default_speed_level must index speed_levels")
        if sorted(self.speed_levels) != list(self.speed_levels):
            raise ValueError("speed_levels must increase")
        return self


class Primitive(_Frozen):
    """An analytic primitive of the simulated world."""

    kind: Literal["plane", "box", "cylinder", "sphere"]
    name: str
    # plane: point and normal; box: centre, half extents (axis aligned), yaw about z;
    # cylinder: centre of the axis, axis (unit), radius, half length; sphere: centre, radius
    centre_m: Vec3 = (0.0, 0.0, 0.0)
    normal: Vec3 = (0.0, 0.0, 1.0)
    half_extents_m: Vec3 = (0.1, 0.1, 0.1)
    yaw_rad: float = 0.0
    axis: Vec3 = (0.0, 0.0, 1.0)
    radius_m: float = 0.05
    half_length_m: float = 0.5


class GuardConfig(_Frozen):
    """The collision guard. See control/guard.py for how the numbers combine."""

    # never closer than this to a map point or the floor, at rest (metres)
    base_margin_m: Annotated[float, Field(ge=0.005, le=0.3)] = 0.03
    # beyond the margin, speed is scaled down smoothly across this band (metres)
    slow_down_m: Annotated[float, Field(gt=0, le=0.3)] = 0.06
    # time from a setpoint to the arm actually following it (controller + bus latency)
    latency_s: Annotated[float, Field(ge=0, le=0.5)] = 0.02
    # swept checks: the largest distance any capsule point may move between two checks
    sweep_resolution_m: Annotated[float, Field(gt=0.0005, le=0.02)] = 0.004
    # a step counts as "moving away" only if it gains at least this much clearance
    away_tolerance_m: Annotated[float, Field(ge=0, le=0.01)] = 0.00001
    # after a stop, approaching again needs this much more clearance (no stop/go chatter)
    restart_hysteresis_m: Annotated[float, Field(ge=0, le=0.02)] = 0.003
    # a step whose path clearance is within this of the current clearance counts as tangential
    closing_tolerance_m: Annotated[float, Field(ge=0, le=0.01)] = 0.001
    # the slowest the slow-down band scales to (then the hard check decides)
    min_slow_scale: Annotated[float, Field(gt=0, le=1)] = 0.2
    # self-collision (gripper against base, PTU head, upper arm) keeps this instead of the base
    # margin, with no slow-down band: the parts are close by design
    self_margin_m: Annotated[float, Field(ge=0.002, le=0.1)] = 0.01
    # the floor plane the arm stands on, in the base frame (always an obstacle)
    floor_z_m: float | None = 0.0
    # with no scanned map, the motion still allowed (a retreat from the known geometry, an
    # acknowledged unmapped move, the start-up path to a safe pose) is capped at this fraction
    no_map_speed_fraction: Annotated[float, Field(gt=0, le=0.5)] = 0.25
    # the explicit, held operator acknowledgement of motion with no map, and when it lapses
    unmapped_timeout_s: Annotated[float, Field(gt=0, le=600)] = 30.0
    # named poses reached without a map along their joint-space line (checked against the
    # known geometry): the start-up path home -> scan position -> main scan
    safe_without_map_poses: list[str] = ["scan"]
    # a step counts as on that line within this joint-space distance of it
    unmapped_line_tolerance_rad: Annotated[float, Field(gt=0, le=0.1)] = 0.01
    # known geometry (the rig's own structure, anything known from drawings): exact primitives
    # guarded from start-up, map or no map (the simulated obstacles are not declared here:
    # they must be found by scanning)
    scene: list[Primitive] = []
    # the map's uncertainty (control/guard.py): the local sampling gap is measured per point
    # from its neighbours within this radius; a point with none gets this value
    map_max_gap_m: Annotated[float, Field(gt=0.005, le=1.0)] = 0.12
    # the range sensor's output noise, 1 sigma (simulation: sim.range_noise_v; a real rig:
    # the calibration's residual), how many sigmas the margin covers, and the beam's half
    # angle (a reading may come from anywhere across the beam)
    range_noise_v: Annotated[float, Field(ge=0, le=0.5)] = 0.01
    range_sigmas: Annotated[float, Field(ge=0, le=10)] = 3.0
    beam_half_angle_rad: Annotated[float, Field(ge=0, le=0.2)] = 0.02
    # override: capped speed fraction, clearance it still keeps, and its timeout
    override_speed_fraction: Annotated[float, Field(gt=0, le=0.5)] = 0.1
    override_min_clearance_m: Annotated[float, Field(ge=0, le=0.1)] = 0.0
    override_timeout_s: Annotated[float, Field(gt=0, le=600)] = 30.0
    # exact clearance is computed out to this distance; beyond it "at least the horizon"
    horizon_m: Annotated[float, Field(gt=0, le=1.0)] = 0.15
    # unknown space (the live map's never-observed voxels): "slow" caps the speed near it,
    # from full speed at unknown_caution_m down to no_map_speed_fraction at it; "hold" also
    # holds the arm at it, as with no map, unless the unmapped acknowledgement is held
    unknown_policy: Literal["slow", "hold"] = "slow"
    unknown_caution_m: Annotated[float, Field(gt=0, le=1.0)] = 0.10
    # disabling the guard is allowed only in simulation (refused otherwise)
    enabled: bool = True

    @model_validator(mode="after")
    def _horizon_covers_slowdown(self) -> GuardConfig:
        if self.horizon_m < self.base_margin_m + self.slow_down_m:
            raise ValueError("horizon_m must be at least base_margin_m + slow_down_m")
        if self.override_min_clearance_m > self.base_margin_m:
            raise ValueError("override_min_clearance_m must not exceed base_margin_m")
        return self


class WorldConfig(_Frozen):
    primitives: list[Primitive]


class SimConfig(_Frozen):
    # simulated seconds per real second; 1 = real time (the console's default)
    time_scale: Annotated[float, Field(gt=0, le=1000)] = 1.0
    seed: int = 0
    # range sensor noise (standard deviation of the output voltage)
    range_noise_v: Annotated[float, Field(ge=0, le=0.5)] = 0.01
    # GP2D12 beam half-angle (the beam is narrow, a few degrees)
    range_beam_half_angle_rad: Annotated[float, Field(ge=0, le=0.2)] = 0.02
    world: WorldConfig


class StorageConfig(_Frozen):
    db_path: str = "rigconsole.db"
    # event log retention (storage/retention.py), at start-up and every events_prune_period_s:
    # events older than this go (90 days) ...
    events_max_age_s: Annotated[float, Field(ge=3600, le=10 * 365 * 86400)] = 90 * 86400
    # ... and beyond the newest this many the oldest go (a busy day logs tens of thousands)
    events_max_rows: Annotated[int, Field(ge=1000, le=100_000_000)] = 1_000_000
    events_prune_period_s: Annotated[float, Field(ge=1, le=86400)] = 3600


VideoPreset = Literal["640x480", "800x600", "1280x720"]
VIDEO_PRESETS: dict[str, tuple[int, int]] = {
    "640x480": (640, 480),
    "800x600": (800, 600),
    "1280x720": (1280, 720),
}


class IceServer(_Frozen):
    """A STUN or TURN server for real networks (``stun:host:port``, ``turn:host:port``)."""

    urls: list[str]
    username: str = ""
    credential: str = ""


class TurnConfig(_Frozen):
    """A TURN relay with coturn's ``use-auth-secret`` (TURN REST) scheme: the console mints
    short-lived credentials from the shared secret for each viewer and for itself, so no
    long-lived TURN password reaches a page. The secret: ``secret`` here (a file only the
    server reads) or RIGCONSOLE_TURN_SECRET."""

    urls: list[str] = []  # e.g. ["turn:turn.example.org:3478?transport=udp"]
    secret: str = ""
    credential_ttl_s: Annotated[float, Field(ge=60, le=86400)] = 3600.0
    username_label: Annotated[str, Field(min_length=1, max_length=64)] = "rigconsole"

    @model_validator(mode="after")
    def _urls_are_turn(self) -> TurnConfig:
        for url in self.urls:
            if not url.startswith(("turn:", "turns:")):
                raise ValueError(f"turn.urls takes turn: or turns: URLs, not {url!r}")
        return self


class VideoConfig(_Frozen):
    """Stereo video over WebRTC (video/). See config/video.toml for why each value."""

    codec: Literal["h264", "vp8"] = "h264"
    # x264 preset: aiortc's stock encoder runs x264's slow default (WEBSTACK.md R3)
    h264_preset: Literal["ultrafast", "superfast", "veryfast"] = "ultrafast"
    rate_hz: Annotated[float, Field(ge=5, le=60)] = 30.0
    default_preset: VideoPreset = "800x600"
    # target bitrate per eye for each preset (H.264 encoded once and shared by all viewers)
    bitrate_bps: dict[VideoPreset, Annotated[int, Field(ge=200_000, le=20_000_000)]] = {
        "640x480": 1_500_000,
        "800x600": 2_000_000,
        "1280x720": 3_000_000,
    }
    keyframe_interval_s: Annotated[float, Field(gt=0, le=10)] = 2.0
    # encode each eye once and send the same packets to every viewer (H.264 only)
    fanout: bool = True
    max_viewers: Annotated[int, Field(ge=1, le=32)] = 8
    # direct peers per role (within max_viewers); one more is refused with 409 viewer_cap
    max_viewers_per_role: dict[Role, Annotated[int, Field(ge=0, le=32)]] = DEFAULT_DIRECT_CAPS
    # supervisors (and optionally the operator) through a Janus SFU (janus_config.py)
    janus: JanusConfig = JanusConfig()
    # frames a slow viewer may fall behind before it skips to the next keyframe
    viewer_queue_frames: Annotated[int, Field(ge=2, le=120)] = 10
    ice_servers: list[IceServer] = []
    # TURN with credentials minted per viewer (video/turn.py)
    turn: TurnConfig = TurnConfig()
    # "relay": both ends (the page and aiortc) use only relayed candidates (through TURN)
    ice_transport_policy: Literal["all", "relay"] = "all"
    # aioice never offers 127.0.0.1; a browser on the console's own machine needs it
    offer_loopback_candidate: bool = True
    # simulated cameras: the world is ray cast at this width and scaled up, at most this often
    sim_render_width_px: Annotated[int, Field(ge=32, le=640)] = 128
    sim_render_max_rate_hz: Annotated[float, Field(gt=0, le=60)] = 10.0
    # real cameras: ask for MJPG (USB 2 bandwidth for two cameras) and retry a lost one
    camera_mjpg: bool = True
    camera_reopen_period_s: Annotated[float, Field(gt=0, le=60)] = 1.0

    @model_validator(mode="after")
    def _every_preset_has_a_bitrate(self) -> VideoConfig:
        missing = set(VIDEO_PRESETS) - set(self.bitrate_bps)
        if missing:
            raise ValueError(f"bitrate_bps needs every preset; missing {sorted(missing)}")
        has_turn = self.turn.urls or any(
            u.startswith(("turn:", "turns:")) for s in self.ice_servers for u in s.urls
        )
        if self.ice_transport_policy == "relay" and not has_turn:
            raise ValueError("ice_transport_policy 'relay' needs a TURN server (video.turn)")
        return self


class PlanningConfig(_Frozen):
    """Autonomous motion (planning/). The clearance a plan keeps is the guard's base margin
    plus ``extra_clearance_m``, so the guard does not stop a plan it could follow."""

    # clearance a planned path keeps beyond guard.base_margin_m (room for the guard's speed term)
    extra_clearance_m: Annotated[float, Field(ge=0, le=0.1)] = 0.012
    # edge checks: the largest distance any capsule point moves between two checked states
    edge_resolution_m: Annotated[float, Field(gt=0.0005, le=0.02)] = 0.005
    # RRT-Connect extension step, as the largest capsule-point travel (metres)
    step_m: Annotated[float, Field(gt=0.01, le=1.0)] = 0.4
    # planning gives up after this long (seconds), and reports what it tried
    time_budget_s: Annotated[float, Field(gt=0, le=30)] = 2.0
    max_nodes: Annotated[int, Field(ge=100, le=200_000)] = 20_000
    shortcut_rounds: Annotated[int, Field(ge=0, le=1000)] = 60
    # time parameterization: jerk limit = max_accel / jerk_time_s
    jerk_time_s: Annotated[float, Field(gt=0, le=1.0)] = 0.05
    # a plan may start only where the arm is: every joint within this of the plan's start
    start_tolerance_rad: Annotated[float, Field(gt=0, le=0.1)] = 0.01


class ConsoleConfig(_Frozen):
    arm: ArmConfig
    rig: RigConfig
    servo: ServoConfig = ServoConfig()
    guard: GuardConfig = GuardConfig()
    sim: SimConfig
    storage: StorageConfig = StorageConfig()
    planning: PlanningConfig = PlanningConfig()
    video: VideoConfig = VideoConfig()
    teleop: TeleopConfig = TeleopConfig()
    scan: ScanConfig = ScanConfig()  # config/scan.toml
    gamepad: GamepadConfig  # config/gamepad.toml
    sessions: SessionConfig = SessionConfig()  # config/sessions.toml
    limits: LimitsConfig = LimitsConfig()  # config/limits.toml
    recorder: RecorderConfig = RecorderConfig()  # config/recorder.toml
    mapping: MappingConfig = MappingConfig()  # the live map (mapping_config.py)
    directory: DirectoryConfig = DirectoryConfig()  # the rigs a directory page lists

    @model_validator(mode="after")
    def _guard_off_only_in_simulation(self) -> ConsoleConfig:
        real = self.rig.ptu.driver != "sim" or self.rig.range.driver != "sim"
        real = real or not self.rig.arm.simulated
        if real and not self.guard.enabled:
            raise ValueError("guard.enabled = false is allowed only on the simulated rig")
        return self

    @model_validator(mode="after")
    def _servo_at_the_controllers_period(self) -> ConsoleConfig:
        # the Controller-USB plays one setpoint per PCPeriod: the loop must send at that rate
        if self.rig.arm.driver == "er4u_usb":
            want_hz = 1000.0 / self.rig.arm.er4u.pc_period_ms
            if abs(self.servo.rate_hz - want_hz) > 0.01 * want_hz:
                raise ValueError(
                    "rig.arm.driver 'er4u_usb' streams one setpoint per er4u.pc_period_ms: "
                    f"servo.rate_hz must be {want_hz:g}"
                )
        return self


class ConfigError(ValueError):
    """A configuration file was refused: which file, which field, why."""


def _deep_merge(base: dict[str, Any], top: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in top.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict) and key != "world":
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = value
    return out


def _read_toml(path: Path) -> dict[str, Any]:
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError as exc:
        raise ConfigError(f"{path}: file not found") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from exc


def load_config(extra: Path | None = None, config_dir: Path = DEFAULT_CONFIG_DIR) -> ConsoleConfig:
    """Load the default files from ``config_dir`` and layer ``extra`` over them.

    A ``[sim.world]`` table in ``extra`` replaces the default world whole.
    """
    merged: dict[str, Any] = {}
    sources: dict[str, Path] = {}
    paths = [config_dir / name for name in DEFAULT_FILES]
    if extra is not None:
        paths.append(extra)
    for path in paths:
        data = _read_toml(path)
        for key in data:
            sources[key] = path
        merged = _deep_merge(merged, data)
    try:
        return ConsoleConfig.model_validate(merged)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(p) for p in err["loc"])
        top = str(err["loc"][0]) if err["loc"] else ""
        src = sources.get(top, paths[-1])
        if extra is not None and _mentions(extra, err["loc"]):
            src = extra
        raise ConfigError(f"{src}: field {loc}: {err['msg']}") from exc


def _mentions(path: Path, loc: tuple[int | str, ...]) -> bool:
    data: Any = _read_toml(path)
    for part in loc:
        in_dict = isinstance(data, dict) and part in data
        in_list = isinstance(data, list) and isinstance(part, int) and part < len(data)
        if in_dict or in_list:
            data = data[part]
        else:
            return False
    return True


def deg(x: float) -> float:
    """Degrees to radians, for readable defaults."""
    return math.radians(x)

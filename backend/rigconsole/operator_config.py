"""Config models for the operator console: the teleop channel and control lease
(``config/teleop.toml``), the site's default gamepad mapping (``config/gamepad.toml``) and the
login sessions (``config/sessions.toml``).

Kept beside ``config.py`` (which layers and validates every file) so that module stays small.
Axis and button numbers are indices of the W3C "standard" gamepad mapping.
"""

from __future__ import annotations

from typing import Annotated
from urllib.parse import urlsplit

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

ACTIONS = (
    "gripper",
    "stop",
    "mode",
    "scan_position",
    "speed_up",
    "speed_down",
    "main_scan",
    "local_scan",
    "load_map",
    "reset_heading",
    "override",
    "unmapped",
    "head_tracking",
)
StdButton = Annotated[int, Field(ge=0, le=31)]
StdAxis = Annotated[int, Field(ge=0, le=15)]


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class TeleopConfig(_Frozen):
    # state messages out on /ws/teleop (the issue asks for 30-60 Hz)
    state_rate_hz: Annotated[float, Field(ge=30, le=60)] = 30.0
    # a lease holder silent this long (no message at all; the page pings at 2 Hz) loses control
    lease_stale_s: Annotated[float, Field(gt=0.5, le=60)] = 3.0
    # an unanswered takeover request passes the lease after this long, unless the holder
    # commanded motion within that time (a driving operator keeps control until they agree)
    takeover_timeout_s: Annotated[float, Field(gt=1, le=120)] = 10.0
    # larger messages are refused unparsed
    max_message_bytes: Annotated[int, Field(ge=256, le=65536)] = 4096
    # head tracking -> PTU: at most this many moves per second, and only when the target moved
    # by more than the deadband (the PTU's serial link is 9600 baud)
    head_rate_hz: Annotated[float, Field(gt=0, le=30)] = 10.0
    head_deadband_rad: Annotated[float, Field(ge=0, le=0.2)] = 0.01
    # WebSocket clients per kind; one more is refused with close code 4429 and a reason
    # (each costs the web process a task and a send per frame, never the control core)
    max_state_clients: Annotated[int, Field(ge=1, le=10_000)] = 256
    max_teleop_clients: Annotated[int, Field(ge=1, le=1_000)] = 16
    max_viz_clients: Annotated[int, Field(ge=1, le=1_000)] = 32


class SessionConfig(_Frozen):
    """Login sessions (api/sessions.py): a page exchanges its token once for a cookie."""

    # a session ends this long after login, used or not (seconds; a shift is ~12 h)
    ttl_s: Annotated[float, Field(ge=60, le=7 * 24 * 3600)] = 12 * 3600.0
    # a WebSocket ticket is valid once, for this long (seconds)
    ticket_ttl_s: Annotated[float, Field(gt=0, le=300)] = 30.0
    # at most this many live sessions (the oldest is dropped), so logins cannot fill memory
    max_sessions: Annotated[int, Field(ge=1, le=100_000)] = 1000
    # browser origins allowed besides the console's own, e.g. "https://rig.example:8443"
    allowed_origins: list[str] = []

    @field_validator("allowed_origins")
    @classmethod
    def _origins(cls, v: list[str]) -> list[str]:
        for origin in v:
            parts = urlsplit(origin)
            bare = not (parts.path or parts.query or parts.fragment or parts.username)
            if parts.scheme not in ("http", "https") or not parts.hostname or not bare:
                raise ValueError(f"{origin!r} is not an origin (scheme://host[:port], no path)")
        return [o.lower() for o in v]


class Channel(_Frozen):
    """One motion channel: an axis (optionally inverted) or an analog button pair (pos - neg)."""

    name: str
    axis: StdAxis | None = None
    buttons: tuple[StdButton, StdButton] | None = None
    invert: bool = False
    deadzone: Annotated[float, Field(ge=0, lt=1)] | None = None  # None: the gamepad default

    @model_validator(mode="after")
    def _one_source(self) -> Channel:
        if (self.axis is None) == (self.buttons is None):
            raise ValueError(f"channel {self.name}: give exactly one of axis or buttons")
        return self


class GamepadConfig(_Frozen):
    # held for any motion (industrial enable switch, teleop_twist_joy's enable_button)
    deadman_button: StdButton = 4
    # while held, the right stick points the PTU (the fallback for head tracking)
    ptu_button: StdButton = 5
    deadzone: Annotated[float, Field(ge=0, lt=1)] = 0.1
    # joint mode: base, shoulder, elbow, pitch, roll; xyz mode: x, y, z, pitch, roll
    joint: list[Channel]
    xyz: list[Channel]
    ptu_pan: Channel = Channel(name="pan", axis=2, invert=True)
    ptu_tilt: Channel = Channel(name="tilt", axis=3, invert=True)
    # PTU rate at full stick deflection in the fallback (rad/s)
    ptu_rate_rad_s: Annotated[float, Field(gt=0, le=3)] = 0.8
    # action -> button
    buttons: dict[str, StdButton]

    @model_validator(mode="after")
    def _complete(self) -> GamepadConfig:
        if len(self.joint) != 5 or len(self.xyz) != 5:
            raise ValueError("joint and xyz need 5 channels each")
        unknown = sorted(set(self.buttons) - set(ACTIONS))
        if unknown:
            raise ValueError(f"unknown actions {unknown}; known: {', '.join(ACTIONS)}")
        if self.deadman_button in self.buttons.values():
            raise ValueError("the deadman button must not also trigger an action")
        return self

"""Config for video through Janus (``[video.janus]`` in config/video.toml) and the per-role
viewer caps. Kept apart from config.py so the video-audience settings read in one place.

Secrets (``api_secret``, ``admin_key``, ``room_secret``, ``room_pin``) are ``SecretStr``: a dump
of the config shows ``**********``, and nothing sends them to a page (video/janus.py joins Janus
on the viewer's behalf).
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, SecretStr, field_validator

Role = Literal["operator", "supervisor"]


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class PageIceServer(_Frozen):
    """A STUN/TURN server a page uses to reach a Janus server (TURN beside Janus)."""

    urls: list[str]
    username: str = ""
    credential: str = ""


class JanusServer(_Frozen):
    """One Janus instance: the console publishes each eye to its room once."""

    # its HTTP API as the console reaches it (may be a private address); never sent to pages
    url: Annotated[str, Field(pattern=r"^https?://[^\s]+$", max_length=500)]
    api_secret: SecretStr = SecretStr("")  # Janus's general.api_secret ("" if it has none)
    admin_key: SecretStr = SecretStr("")  # the VideoRoom plugin's admin_key (to create rooms)
    room: Annotated[int, Field(ge=1, le=2**53)] = 1234
    room_secret: SecretStr = SecretStr("")  # to edit or destroy the room
    room_pin: SecretStr = SecretStr("")  # to join the room (publish or subscribe)
    max_viewers: Annotated[int, Field(ge=1, le=100_000)] = 200  # this instance's share
    ice_servers: list[PageIceServer] = []


class LowLayer(_Frozen):
    """A second, low-bitrate encode per eye for viewers on thin links (aiortc cannot
    simulcast; this is a bitrate ladder: the viewer picks a layer when it subscribes)."""

    enabled: bool = True
    # >= 512: the capture stamp (512 px wide) must fit; height follows the aspect ratio
    width_px: Annotated[int, Field(ge=512, le=1280)] = 512
    bitrate_bps: Annotated[int, Field(ge=100_000, le=5_000_000)] = 400_000


class JanusConfig(_Frozen):
    servers: list[JanusServer] = []  # empty: Janus not configured, direct peers only
    # the operator's own picture: "direct" (lowest latency) or "janus" like everyone else
    operator_route: Literal["direct", "janus"] = "direct"
    # viewers through Janus per role, over all servers (one more: 409 viewer_cap)
    max_viewers: dict[Role, Annotated[int, Field(ge=0, le=100_000)]] = {
        "operator": 4,
        "supervisor": 200,
    }
    low_layer: LowLayer = LowLayer()
    request_timeout_s: Annotated[float, Field(gt=0, le=60)] = 5.0
    retry_period_s: Annotated[float, Field(gt=0, le=600)] = 5.0  # reconnect an unreachable one

    @field_validator("max_viewers")
    @classmethod
    def _both_roles(cls, v: dict[Role, int]) -> dict[Role, int]:
        missing = {"operator", "supervisor"} - set(v)
        if missing:
            raise ValueError(f"max_viewers needs both roles; missing {sorted(missing)}")
        return v


DEFAULT_DIRECT_CAPS: dict[Role, int] = {"operator": 4, "supervisor": 8}


class RigLink(_Frozen):
    """One rig's console in the directory (one console per rig; README "Past one machine")."""

    name: Annotated[str, Field(min_length=1, max_length=80)]
    url: Annotated[str, Field(pattern=r"^https?://[^\s]+$", max_length=500)]
    note: Annotated[str, Field(max_length=200)] = ""


class DirectoryConfig(_Frozen):
    """``[directory]``: the rigs a directory page lists (``/static/rigs.html``, GET
    /api/directory). Empty: this console lists only itself."""

    name: Annotated[str, Field(min_length=1, max_length=80)] = "this rig"
    rigs: list[RigLink] = []

"""The /ws/teleop protocol, in one place: every message is a JSON object with the protocol
version ``v``, a ``type``, and (client to server) a sequence number ``seq`` that increases per
connection and the client's clock ``t_client_ms`` (echoed back, so the page measures RTT).

Client -> server:
  hello    {label}                               name shown as the lease holder
  command  {deadman, mode, axes[5] in -1..1}     at the gamepad polling rate; motion only with
                                                 the deadman held (the watchdog stops the arm
                                                 when these stop coming)
  ptu      {pan_rad, tilt_rad}                   head tracking / right stick target, in limits
  stop     {reason}                              any operator connection, holder or not
  lease    {action: request|accept|refuse|release}
  ping     {rtt_ms?}                             answered by pong; rtt_ms reports the last RTT
Server -> client:
  welcome  {client_id, role, you_hold, command_timeout_s, state_rate_hz, ...}
  state    {seq, t_server_ms, ack_seq, state, lease, teleop}   at 30-60 Hz
  pong     {seq, t_client_ms, t_server_ms}
  ack      {seq, detail}
  error    {seq|null, code, detail}              the message changed nothing; still connected

``GET /api/teleop/schema`` serves the JSON Schema of the client messages.
"""

from __future__ import annotations

import json
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

PROTOCOL_VERSION = 1

Fraction = Annotated[float, Field(ge=-1.0, le=1.0, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]


class _In(BaseModel):
    # strict: a boolean is a boolean and a number a number (no "1", no true for 1.0)
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    v: Literal[1] = Field(description="protocol version")
    seq: int = Field(ge=0, le=2**53, description="increases with every message")
    t_client_ms: Finite = Field(description="the client's clock (performance.now()), ms")


class HelloIn(_In):
    type: Literal["hello"]
    label: str = Field(min_length=1, max_length=40, pattern=r"^[\w .@:#()-]+$")


class CommandIn(_In):
    type: Literal["command"]
    deadman: bool = Field(description="the enable button is held")
    mode: Literal["joint", "xyz"]
    axes: list[Fraction] = Field(
        min_length=5,
        max_length=5,
        description="joint: base, shoulder, elbow, pitch, roll; xyz: x, y, z, pitch, roll; "
        "fractions of each axis' maximum speed",
    )
    frame: Literal["base", "tool", "camera"] = Field(
        "base",
        description="xyz mode: the frame of x, y, z: base; tool (x along the gripper); camera "
        "(x where the PTU's cameras look, y left, z up in the image)",
    )


class PtuIn(_In):
    type: Literal["ptu"]
    pan_rad: Finite
    tilt_rad: Finite


class StopIn(_In):
    type: Literal["stop"]
    reason: str = Field("operator", max_length=64)


class LeaseIn(_In):
    type: Literal["lease"]
    action: Literal["request", "accept", "refuse", "release"]


class PingIn(_In):
    type: Literal["ping"]
    rtt_ms: Annotated[float, Field(ge=0, le=60_000, allow_inf_nan=False)] | None = None


ClientMessage = Annotated[
    HelloIn | CommandIn | PtuIn | StopIn | LeaseIn | PingIn, Field(discriminator="type")
]
_ADAPTER: TypeAdapter[ClientMessage] = TypeAdapter(ClientMessage)


class ProtocolError(ValueError):
    """A message was refused: ``code`` for programs, the text for people (no input echoed)."""

    def __init__(self, code: str, detail: str, seq: int | None = None) -> None:
        super().__init__(detail)
        self.code = code
        self.detail = detail
        self.seq = seq


def parse(text: str | bytes, max_bytes: int) -> ClientMessage:
    """Validate one client message; raise ProtocolError saying which field and why."""
    if len(text) > max_bytes:
        raise ProtocolError("too_large", f"messages are at most {max_bytes} bytes")
    try:
        raw = json.loads(text)
    except (ValueError, UnicodeDecodeError):
        raise ProtocolError("malformed", "not valid JSON") from None
    if not isinstance(raw, dict):
        raise ProtocolError("malformed", "a message is a JSON object")
    seq = raw.get("seq") if isinstance(raw.get("seq"), int) else None
    if raw.get("v") != PROTOCOL_VERSION:
        raise ProtocolError("version", f"protocol version v={PROTOCOL_VERSION} is required", seq)
    try:
        return _ADAPTER.validate_python(raw)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(p) for p in err.get("loc", ()))
        raise ProtocolError("invalid", f"{loc}: {err.get('msg', 'invalid')}", seq) from None


def out(kind: str, **fields: Any) -> dict[str, Any]:
    """A server message."""
    return {"v": PROTOCOL_VERSION, "type": kind, **fields}


def error(code: str, detail: str, seq: int | None = None) -> dict[str, Any]:
    return out("error", seq=seq, code=code, detail=detail)


def json_schema() -> dict[str, Any]:
    return {"version": PROTOCOL_VERSION, "client_messages": _ADAPTER.json_schema()}

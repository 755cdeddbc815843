"""Watching through Janus: the console joins Janus on the viewer's behalf (video/janus.py), so
a page gets Janus's SDP offer and sends its answer here, and never Janus's address or secrets
beyond what ICE needs. The page side is ``frontend/janus_view.js``."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, Path, Request
from pydantic import BaseModel, Field

from rigconsole.api.auth import Principal
from rigconsole.api.deps import CallerDep
from rigconsole.api.openapi import errors
from rigconsole.api.schemas import StrictBody
from rigconsole.errors import Refused
from rigconsole.janus_config import PageIceServer
from rigconsole.video.janus import JanusRelay
from rigconsole.video.service import VideoService

router = APIRouter(tags=["video"])
SubId = Annotated[int, Path(ge=1, le=2**53)]


class SubscribeRequest(StrictBody):
    # "low": the low-bitrate layer (video.janus.low_layer) for a thin link
    layer: Literal["high", "low"] = "high"


class SubscribeOffer(BaseModel):
    id: int = Field(description="the subscription: answer it, report stats with it, end it")
    type: Literal["offer"]
    sdp: str = Field(description="Janus's SDP offer (two video m-lines)")
    mids: list[str] = Field(description="the m-line mid of the left eye, then the right eye")
    layer: Literal["high", "low"]
    server: int = Field(description="which configured Janus server carries it (index)")
    ice_servers: list[PageIceServer] = Field(description="STUN/TURN to reach that Janus server")


class AnswerRequest(StrictBody):
    type: Literal["answer"]
    sdp: Annotated[str, Field(min_length=1, max_length=200_000)]


def _relay(request: Request) -> JanusRelay:
    video: VideoService | None = getattr(request.app.state, "video", None)
    if video is None:
        raise Refused("video_off", "video is off (RIGCONSOLE_VIDEO=0)")
    if video.janus is None:
        raise Refused("janus_unavailable", "Janus is not configured (video.janus.servers)")
    return video.janus


def _owner(principal: Principal) -> str:
    return f"{principal.role.value}:{principal.session_id or principal.via}"


@router.post(
    "/janus/subscribe", status_code=201, response_model=SubscribeOffer, responses=errors(409)
)
async def subscribe(body: SubscribeRequest, request: Request, who: CallerDep) -> dict[str, Any]:
    """Join the rig's Janus room on the caller's behalf: Janus's offer for both eyes. 409
    ``viewer_cap`` past the role's cap (the detail says how many watch), ``janus_unavailable``
    when no Janus server is up (then watch directly: ``POST /api/webrtc/offer``)."""
    relay = _relay(request)
    return await relay.subscribe(who.role.value, _owner(who), body.layer)


@router.post("/janus/subscriptions/{sub_id}/answer", status_code=204, responses=errors(409))
async def answer(sub_id: SubId, body: AnswerRequest, request: Request, who: CallerDep) -> None:
    """The page's SDP answer to Janus's offer; media then flows from Janus."""
    await _relay(request).answer(sub_id, _owner(who), body.sdp)


@router.delete("/janus/subscriptions/{sub_id}", status_code=204, responses=errors(409))
async def end(sub_id: SubId, request: Request, who: CallerDep) -> None:
    """Stop watching (Janus also ends a subscription whose page went away)."""
    await _relay(request).end(sub_id, _owner(who))

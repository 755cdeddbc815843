"""Stereo video: WebRTC signaling, the resolution preset and the live figures. The page side
is ``frontend/video.js`` (served under ``/static/``)."""

from __future__ import annotations

import time
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Request
from pydantic import BaseModel, Field

from rigconsole.api.deps import OperatorDep, ReaderDep
from rigconsole.api.openapi import errors
from rigconsole.api.responses import IceInfo, VideoInfo
from rigconsole.api.schemas import StrictBody
from rigconsole.api.state_schema import VideoStats
from rigconsole.config import VideoPreset
from rigconsole.errors import Conflict
from rigconsole.video.service import VideoService
from rigconsole.video.turn import expires_s, ice_servers

router = APIRouter(tags=["video"])


class OfferRequest(StrictBody):
    sdp: Annotated[str, Field(min_length=1, max_length=200_000)]
    type: Literal["offer"]
    # the operator's choice switches the shared stream; a supervisor's is ignored
    preset: VideoPreset | None = None


class OfferAnswer(BaseModel):
    sdp: str
    type: Literal["answer"]
    id: int
    preset: VideoPreset


class PresetRequest(StrictBody):
    preset: VideoPreset


class ClientStats(StrictBody):
    """What the page measured: received frames per second (mean and worst second), glass-to-
    glass latency from the capture stamp, received megabits per second (both eyes)."""

    id: Annotated[int, Field(ge=0, le=2**53)]
    fps: Annotated[float, Field(ge=0, le=1000)]
    fps_min: Annotated[float, Field(ge=0, le=1000)]
    latency_ms: Annotated[float, Field(ge=0, le=1e6)] | None = None
    mbps: Annotated[float, Field(ge=0, le=1e4)] | None = None


def _video(request: Request) -> VideoService:
    video: VideoService | None = getattr(request.app.state, "video", None)
    if video is None:
        raise Conflict("video is off (RIGCONSOLE_VIDEO=0)")
    return video


@router.post("/webrtc/offer", response_model=OfferAnswer, responses=errors(409, 503))
async def offer(body: OfferRequest, request: Request, role: ReaderDep) -> dict[str, Any]:
    """SDP offer in (two recvonly video m-lines: left eye, right eye), SDP answer out.
    Operator and supervisor tokens both watch; the answer carries the peer id for stats."""
    return await _video(request).answer(body.sdp, role.value, body.preset)


def _ice(video: VideoService, who: str) -> dict[str, Any]:
    now = time.time()
    return {
        "ice_servers": ice_servers(video.cfg, now, who),
        "ice_transport_policy": video.cfg.ice_transport_policy,
        "ice_expires_s": expires_s(video.cfg, now),
    }


@router.get("/video", response_model=VideoInfo, responses=errors(409))
def get_video(request: Request, role: ReaderDep) -> dict[str, Any]:
    """The stream's live figures (as in ``/api/state``'s ``video``) and the ICE servers a
    page should use: ``video.ice_servers`` plus, with ``video.turn``, a TURN credential minted
    for this page that lapses at ``ice_expires_s`` (no long-lived TURN password here), and how
    the caller should watch now (``route``: ``janus`` through POST /api/janus/subscribe, or
    ``direct``)."""
    video = _video(request)
    return {**video.stats(), **_ice(video, role.value), "route": video.route_for(role.value)}


@router.get("/video/ice", response_model=IceInfo, responses=errors(409))
def get_ice(request: Request, role: ReaderDep) -> dict[str, Any]:
    """Fresh ICE servers and TURN credential (for a page that renegotiates later)."""
    return _ice(_video(request), role.value)


@router.put("/video/preset", response_model=VideoStats, responses=errors(409))
def put_preset(body: PresetRequest, request: Request, _role: OperatorDep) -> dict[str, Any]:
    """Switch every viewer's stream to 640x480, 800x600 or 1280x720 while it runs."""
    video = _video(request)
    video.set_preset(body.preset)
    return video.stats()


@router.post("/video/stats", status_code=204, responses=errors(409))
def post_client_stats(body: ClientStats, request: Request, _role: ReaderDep) -> None:
    """The page's own figures, shown in ``/api/state`` under ``video.clients``."""
    _video(request).report_client(body.id, body.model_dump(exclude={"id"}))

"""The arm as URDF, and the flight recorder: on/off, markers, the recordings and their download."""

from __future__ import annotations

import re
from pathlib import Path as FilePath
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Path, Query, Request, Response, status
from fastapi.responses import FileResponse
from pydantic import BaseModel, Field

from rigconsole.api.deps import AnyOperatorDep, ReaderDep, RigDep
from rigconsole.api.openapi import errors
from rigconsole.api.schemas import StrictBody
from rigconsole.recording import inspect, replay
from rigconsole.recording.urdf import console_tree, urdf_xml
from rigconsole.services.recorder import Recorder

router = APIRouter(tags=["recordings"])
NAME_RE = r"^rec-[0-9]{8}-[0-9]{6}-[0-9]{3,6}\.mcap$"


class RecordingRequest(StrictBody):
    active: bool = Field(description="true starts recording (a new file), false ends the file")


class MarkerRequest(StrictBody):
    label: str = Field(min_length=1, max_length=200, description="what happened here")


class RecorderStatus(BaseModel):
    active: bool
    file: str | None = Field(description="the file being written (null when off)")
    file_bytes: int = Field(description="its size so far, bytes")
    messages: int = Field(description="messages written since start-up")
    files_written: int
    dropped: int = Field(description="items dropped because the writer's queue was full")
    queued: int
    markers: int
    video: str = Field(description="viewers | always | off (config recorder.video)")
    directory: str


class MarkerOut(BaseModel):
    label: str
    t_unix_ns: int = Field(description="the marker's time, Unix nanoseconds")
    file: str | None


class RecordingFile(BaseModel):
    name: str
    bytes: int
    modified_unix_s: float
    recording: bool = Field(description="the file being written now")


def _recorder(request: Request) -> Recorder:
    recorder: Recorder = request.app.state.recorder
    return recorder


@router.get(
    "/robot/urdf",
    response_class=Response,
    responses={
        200: {
            "content": {"application/xml": {"schema": {"type": "string", "format": "xml"}}},
            "description": "the URDF",
        }
    },
    summary="The arm as URDF",
)
def get_urdf(rig: RigDep, _role: ReaderDep) -> Response:
    """Generated from the configuration: the DH table (frames link1..link5, tcp), joint limits,
    the capsule collision model as visual and collision shapes, the PTU (ptu_pan, ptu_tilt;
    frame ptu_head) with its cameras (camera_left/right and their _optical frames) and IR
    sensors (ir0, ir1). Metres and radians."""
    try:
        limits = rig.ptu_limits_rad
    except Exception:  # the core is down: the PTU-D46's nominal range
        limits = None
    return Response(urdf_xml(console_tree(rig.cfg, limits)), media_type="application/xml")


@router.get("/recording", response_model=RecorderStatus, summary="The flight recorder")
def get_recording(request: Request, _role: ReaderDep) -> dict[str, Any]:
    return _recorder(request).status()


@router.put("/recording", response_model=RecorderStatus, summary="Recording on or off")
def put_recording(body: RecordingRequest, request: Request, role: AnyOperatorDep) -> dict[str, Any]:
    """Any operator (the control lease is not needed): on starts a new MCAP file, off finishes
    the current one (its summary and footer written). Logged as an event."""
    return _recorder(request).set_active(body.active, role.value)


@router.post(
    "/recording/markers",
    response_model=MarkerOut,
    status_code=status.HTTP_201_CREATED,
    responses=errors(409),
    summary="Mark this moment in the recording",
)
def post_marker(body: MarkerRequest, request: Request, role: AnyOperatorDep) -> dict[str, Any]:
    """A marker ("something happened here") on the recording's /markers channel and as an
    event (recording_marker); 409 while recording is off."""
    recorder = _recorder(request)
    if not recorder.active:
        raise HTTPException(status.HTTP_409_CONFLICT, "recording is off")
    return recorder.marker(body.label, role.value)


@router.get("/recordings", response_model=list[RecordingFile], summary="The recordings")
def list_recordings(request: Request, _role: ReaderDep) -> list[RecordingFile]:
    """Newest first; download one from /api/recordings/{name}."""
    recorder = _recorder(request)
    current = recorder.current_name
    out = []
    for p in reversed(recorder.files()):
        st = p.stat()
        out.append(RecordingFile(name=p.name, bytes=st.st_size, modified_unix_s=st.st_mtime,
                                 recording=p.name == current))  # fmt: skip
    return out


NameParam = Annotated[str, Path(pattern=NAME_RE, max_length=64, description="a recording")]


def _file(request: Request, name: str) -> FilePath:
    if not re.match(NAME_RE, name):
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no recording {name!r}")
    path = _recorder(request).directory / name
    if not path.is_file():
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no recording {name!r}")
    return path


@router.get(
    "/recordings/{name}",
    response_class=FileResponse,
    responses={
        **errors(404),
        200: {
            "content": {
                "application/octet-stream": {"schema": {"type": "string", "format": "binary"}}
            }
        },
    },
    summary="Download a recording (MCAP)",
)
def download(name: NameParam, request: Request, _role: ReaderDep) -> FileResponse:
    """The MCAP file as it is now (the one being written is readable up to its last chunk)."""
    path = _file(request, name)
    return FileResponse(path, media_type="application/octet-stream", filename=name)


@router.get("/recordings/{name}/info", responses=errors(404), summary="Channels, counts, duration")
def recording_info(name: NameParam, request: Request, _role: ReaderDep) -> dict[str, Any]:
    """What ``rigconsole record info`` prints: channels (topic, schema, encoding, message
    count), duration, whether the file was finished, and its markers."""
    return inspect.info(_file(request, name))


@router.get(
    "/recordings/{name}/timeline",
    responses=errors(404),
    summary="A recording's timeline, for the replay page",
)
def recording_timeline(
    name: NameParam,
    request: Request,
    rig: RigDep,
    _role: ReaderDep,
    rate_hz: Annotated[float, Query(ge=1, le=100, description="samples per second")] = 20.0,
) -> dict[str, Any]:
    """Servo samples (measured joints, status, TCP, the DH frames' origins in the base frame),
    the guard's clearance and margin, events and markers; ``t_ns`` from the first message."""
    return replay.timeline(_file(request, name), rig.kin, rate_hz)


@router.get(
    "/recordings/{name}/frame",
    response_class=Response,
    responses={
        **errors(404),
        200: {
            "content": {"image/jpeg": {"schema": {"type": "string", "format": "binary"}}},
            "description": "JPEG",
        },
    },
    summary="One eye's picture at a time of a recording",
)
def recording_frame(
    name: NameParam,
    request: Request,
    _role: ReaderDep,
    eye: Annotated[int, Query(ge=0, le=1, description="0 left, 1 right")],
    t_unix_ns: Annotated[int, Query(ge=0, le=2**63 - 1, description="Unix nanoseconds")],
) -> Response:
    """Decoded from the recorded H.264 (the last keyframe before the time, then forward)."""
    jpeg = replay.frame_jpeg(_file(request, name), eye, t_unix_ns)
    if jpeg is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, "no video at that time")
    return Response(
        jpeg, media_type="image/jpeg", headers={"Cache-Control": "private, max-age=3600"}
    )

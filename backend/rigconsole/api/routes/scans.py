"""Scans and the active map: start, watch, cancel, points in three formats, import, delete."""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import Annotated, Any, Literal

import numpy as np
from fastapi import APIRouter, HTTPException, Path, Query, Request, status
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import Response, StreamingResponse
from numpy.typing import NDArray
from pydantic import BaseModel, Field

from rigconsole.api.deps import AnyOperatorDep, OperatorDep, ReaderDep, RigDep
from rigconsole.api.limits import rate_limited
from rigconsole.api.openapi import errors
from rigconsole.api.responses import MapChoice, MapState, ScanDeleted, ScanList, ScanOut, ScanPoints
from rigconsole.api.schemas import SQLITE_MAX_INT, RowId, StrictBody
from rigconsole.errors import BadRequest
from rigconsole.mapping.formats import (
    CHUNK_LINES,
    FormatError,
    iter_3dmapdata,
    iter_ply,
    parse_3dmapdata,
)
from rigconsole.rig import RigService

router = APIRouter(tags=["scans"])
Finite = Annotated[float, Field(allow_inf_nan=False)]
# the import's body is the file's text, not JSON
IMPORT_BODY: dict[str, Any] = {
    "requestBody": {
        "required": True,
        "description": "a 3dmapdata.txt: the point count, then every x, every y, every z (m)",
        "content": {"text/plain": {"schema": {"type": "string"}}},
    }
}
ScanId = Annotated[int, Path(ge=1, le=SQLITE_MAX_INT, description="the scan's id")]


class ScanRequest(StrictBody):
    """A scan; every parameter left out comes from config ``[scan.main]`` / ``[scan.local]``."""

    kind: Literal["main", "local"] = Field(description="main: wide raster; local: narrow steps")
    pan_min_rad: Finite | None = Field(None, description="main: sector start, radians")
    pan_max_rad: Finite | None = Field(None, description="main: sector end, radians")
    tilt_min_rad: Finite | None = Field(None, description="main: lowest row, radians")
    tilt_max_rad: Finite | None = Field(None, description="main: highest row, radians")
    tilt_step_rad: Finite | None = Field(None, description="main: between rows, radians")
    pan_speed_rad_s: Finite | None = Field(None, description="main: pan speed, rad/s")
    adaptive: bool | None = Field(None, description="main: adaptive pan speed")
    adaptive_max_speed_rad_s: Finite | None = Field(None, description="main: rad/s")
    cross: bool | None = Field(None, description="main: add the vertical pass + cross filter")
    cross_step_rad: Finite | None = Field(None, description="main: between columns, radians")
    half_width_pan_rad: Finite | None = Field(None, description="local: +- pan, radians")
    half_width_tilt_rad: Finite | None = Field(None, description="local: +- tilt, radians")
    step_rad: Finite | None = Field(None, description="local: step, radians")
    repetitions: Literal[5, 7] | None = Field(None, description="local: readings per step")
    centre_pan_rad: Finite | None = Field(
        None, description="local: the grid's centre, pan, radians (default: where the PTU is)"
    )
    centre_tilt_rad: Finite | None = Field(
        None, description="local: the grid's centre, tilt, radians (give both or neither)"
    )

    def centre_rad(self) -> tuple[float, float] | None:
        """The local grid's explicit centre; a typed 422 (``BadRequest``) when only half is
        given or the scan is a main one (the PTU's limits are the scanner's to check)."""
        pan, tilt = self.centre_pan_rad, self.centre_tilt_rad
        if pan is None and tilt is None:
            return None
        if self.kind != "local":
            raise BadRequest("a centre is for a local scan", field="centre_pan_rad")
        if pan is None or tilt is None:
            field = "centre_pan_rad" if pan is None else "centre_tilt_rad"
            raise BadRequest(
                "give both centre_pan_rad and centre_tilt_rad, or neither", field=field
            )
        return (pan, tilt)


class ScanStarted(BaseModel):
    id: int


class UnknownScanStarted(BaseModel):
    id: int = Field(description="the local scan started")
    pan_rad: float = Field(description="the sector's centre: pan, radians")
    tilt_rad: float = Field(description="the sector's centre: tilt, radians")
    unknown_voxels: int = Field(description="never-observed voxels in the sector, in reach")


class MapRequest(StrictBody):
    scan_ids: list[RowId] | None = Field(
        description="the scans whose union is the active map; null = the latest complete scan",
        max_length=1000,
    )


def _record(rig: RigService, scan_id: int) -> dict[str, Any]:
    record = rig.scanner.store.get(scan_id)
    if record is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"scan {scan_id} does not exist")
    return rig.scanner.describe(record)


@router.post(
    "/scans",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=ScanStarted,
    responses=errors(503),
    dependencies=[rate_limited("scans")],
)
async def start_scan(body: ScanRequest, rig: RigDep, role: OperatorDep) -> ScanStarted:
    """Start a scan (the arm must be homed and still; it is held still until the scan ends).
    A local scan centres on ``centre_pan_rad``/``centre_tilt_rad`` when given, else on where the
    PTU points when the scan starts (still on its way after a PUT /ptu, it may be short of it)."""
    centre = body.centre_rad()
    overrides = body.model_dump(
        exclude_none=True, exclude={"kind", "centre_pan_rad", "centre_tilt_rad"}
    )
    scan_id = await run_in_threadpool(rig.scanner.start, body.kind, overrides, role.value, centre)
    return ScanStarted(id=scan_id)


@router.get("/scans", response_model=ScanList)
def list_scans(
    rig: RigDep, _role: ReaderDep, limit: Annotated[int, Query(ge=1, le=1000)] = 100
) -> dict[str, Any]:
    """The newest scans first (no points; see /scans/{id}/points)."""
    return {"scans": [rig.scanner.describe(r) for r in rig.scanner.store.recent(limit=limit)]}


@router.get("/scans/{scan_id}", response_model=ScanOut, responses=errors(404))
def get_scan(scan_id: ScanId, rig: RigDep, _role: ReaderDep) -> dict[str, Any]:
    """Status (running, complete, cancelled, failed), progress 0..1, parameters, counts."""
    return _record(rig, scan_id)


@router.post("/scans/{scan_id}/cancel", response_model=ScanOut, responses=errors(404, 409))
def cancel_scan(scan_id: ScanId, rig: RigDep, _role: AnyOperatorDep) -> dict[str, Any]:
    """Stop a running scan (any operator, like stop); it ends "cancelled", points kept."""
    _record(rig, scan_id)
    if not rig.scanner.cancel(scan_id):
        raise HTTPException(status.HTTP_409_CONFLICT, f"scan {scan_id} is not running")
    rig.scanner.wait(10.0)
    return _record(rig, scan_id)


@router.post(
    "/scans/{scan_id}/resume",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=ScanStarted,
    responses=errors(404, 409, 503),
    dependencies=[rate_limited("scans")],
)
async def resume_scan(scan_id: ScanId, rig: RigDep, role: OperatorDep) -> ScanStarted:
    """Rescan only the missing part of an ``incomplete`` scan (its ``coverage.missing``), at
    the pose it was taken at; 409 ``scan_not_incomplete`` or ``scan_pose_changed`` otherwise."""
    _record(rig, scan_id)
    try:
        await run_in_threadpool(rig.scanner.resume, scan_id, role.value)
    except KeyError:  # deleted meanwhile
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"scan {scan_id} does not exist") from None
    return ScanStarted(id=scan_id)


@router.get(
    "/scans/{scan_id}/points",
    response_model=ScanPoints,
    responses={
        **errors(404),
        200: {
            "description": "json: the points; txt: 3dmapdata.txt; ply: ASCII PLY",
            "content": {
                "text/plain": {"schema": {"type": "string"}},
                "application/x-ply": {"schema": {"type": "string"}},
            },
        },
    },
)
def scan_points(
    scan_id: ScanId,
    rig: RigDep,
    _role: ReaderDep,
    format: Literal["json", "txt", "ply"] = "json",
) -> Response:
    """Points in the base frame, metres: json, the old 3dmapdata.txt, or ASCII PLY. Streamed:
    the text is made piece by piece on a worker thread, never on the event loop."""
    _record(rig, scan_id)
    points = rig.scanner.store.points(scan_id)
    if format == "txt":
        return StreamingResponse(
            iter_3dmapdata(points),
            media_type="text/plain; charset=utf-8",
            headers={"Content-Disposition": f'attachment; filename="3dmapdata_{scan_id}.txt"'},
        )
    if format == "ply":
        return StreamingResponse(iter_ply(points), media_type="application/x-ply")
    return StreamingResponse(_iter_points_json(scan_id, points), media_type="application/json")


def _iter_points_json(scan_id: int, points: NDArray[np.float64]) -> Iterator[str]:
    """The JSON body of :class:`ScanPoints`, in pieces."""
    yield f'{{"id": {scan_id}, "frame": "base", "unit": "m", "points_m": ['
    rounded = points.round(5)
    for i in range(0, rounded.shape[0], CHUNK_LINES):
        rows = json.dumps(rounded[i : i + CHUNK_LINES].tolist())[1:-1]
        yield ("" if i == 0 else ", ") + rows
    yield "]}"


@router.delete("/scans/{scan_id}", response_model=ScanDeleted, responses=errors(404, 409))
def delete_scan(scan_id: ScanId, rig: RigDep, _role: OperatorDep) -> dict[str, Any]:
    """Delete a scan (409 while it runs); the active map drops it."""
    _record(rig, scan_id)
    rig.scanner.delete(scan_id)
    return {"deleted": scan_id, "map": rig.scanner.map_state()}


@router.post(
    "/scans/import",
    status_code=status.HTTP_201_CREATED,
    response_model=ScanOut,
    responses=errors(413),
    openapi_extra=IMPORT_BODY,
    dependencies=[rate_limited("imports")],
)
async def import_scan(request: Request, rig: RigDep, role: OperatorDep) -> dict[str, Any]:
    """Import a 3dmapdata.txt (body: the file's text; base frame, metres). Bad content is
    refused with 422 naming the line, and nothing is stored. The body streams in (at most
    limits.max_import_bytes: 413 beyond) and is parsed and stored on a worker thread."""
    chunks = [chunk async for chunk in request.stream()]
    points = await run_in_threadpool(_parse_import, chunks)
    scan_id = await run_in_threadpool(
        rig.scanner.store.add_complete, "import", points, {"format": "3dmapdata.txt"}, role.value
    )
    rig.events.record(
        "scan_imported", f"imported {points.shape[0]} points as scan {scan_id}", role=role.value
    )
    return _record(rig, scan_id)


def _parse_import(chunks: list[bytes]) -> NDArray[np.float64]:
    """The uploaded file's points (worker thread): 422 naming the line for bad content."""
    try:
        return parse_3dmapdata(b"".join(chunks).decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise BadRequest(f"not UTF-8 text (byte {exc.start})", field="body") from None
    except FormatError as exc:
        raise BadRequest(str(exc), field=f"line {exc.line}") from None


@router.put("/map", response_model=MapChoice)
def put_map(body: MapRequest, rig: RigDep, _role: OperatorDep) -> dict[str, Any]:
    """Choose the active map (the union of these scans); it feeds the collision guard."""
    return rig.scanner.set_map(body.scan_ids)


@router.post(
    "/map/scan-unknown",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=UnknownScanStarted,
    responses=errors(409, 503),
    dependencies=[rate_limited("scans")],
)
async def scan_unknown(rig: RigDep, role: OperatorDep) -> dict[str, Any]:
    """Scan what is unknown: a local scan of the PTU sector with the most never-observed
    voxels of the live map in the sensors' reach (409 ``nothing_unknown`` if there is none)."""
    return await run_in_threadpool(rig.scanner.scan_unknown, role.value)


@router.get("/map", response_model=MapState)
def get_map(rig: RigDep, _role: ReaderDep) -> dict[str, Any]:
    """The active map: scan ids, point count, whether it is the default (latest complete)."""
    return rig.scanner.map_state()

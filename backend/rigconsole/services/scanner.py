"""The scan service: runs one scan at a time in a worker thread, stores it, feeds the map.

**The arm is held still while a scan runs**: a scan starts only when the control core's
arbiter grants the hold (``begin_scan``: homed, idle, not moving); from then on every other
motion request — jogs, gotos, homing, the gripper, PTU moves from anyone but this scan — is
refused with ``scan_running`` until the hold ends, and the pose recorded at the start
(T_3^0 = A1 A2 A3) turns every reading into the base frame. If the arm moved anyway (it is
checked before every reading and at the end) the scan is marked failed, its points kept.

The scan's PTU moves and range reads go through the core (core/ports.py), which owns the
serial ports. A device fault mid-scan (a silent or garbled PTU, a lost range bridge) ends the
scan "failed" with the points read so far filtered and kept; the core records the fault and its
poller reconnects the driver; the arm is never touched.

The active map is the live map (``mapping.live``, services/live_map.py: every complete scan,
or the chosen ones, oldest first, newer rays removing stale points), or else the union of the
chosen scans (default: the latest complete scan); it is handed to the core (the guard's world)
and to ``rig.world`` (the planner's and the 3D view's), each built off its control thread and
swapped in atomically.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import ValidationError

from rigconsole.clock import Clock
from rigconsole.collision.gaps import sampling_gap_m
from rigconsole.errors import BadRequest, Conflict, Refused
from rigconsole.hardware.errors import DeviceError
from rigconsole.mapping.cloud import Cloud, filter_cloud, pose_base_ptu, readings_to_cloud
from rigconsole.mapping.coverage import Coverage, local_coverage, main_coverage
from rigconsole.mapping.patterns import (
    ArmMoved,
    Cancelled,
    ReadingLog,
    ScanIO,
    run_local,
    run_main,
)
from rigconsole.mapping.scan_input import readings_to_array
from rigconsole.mapping.sensors import Calibration
from rigconsole.mapping.uncertainty import range_uncertainty_m
from rigconsole.scan_params import LocalScanParams, MainScanParams
from rigconsole.services.live_map import LiveMapFeed
from rigconsole.storage.scans import ScanRecord, ScanStore

if TYPE_CHECKING:
    from rigconsole.rig import RigService

log = logging.getLogger(__name__)
F64 = Any
# the arm counts as unmoved within this angle
MOVED_RAD = 2e-3


@dataclass
class ActiveScan:
    id: int
    kind: str
    params: MainScanParams | LocalScanParams
    q_rad: F64
    T_base_ptu: F64  # pose_base_ptu at the scan pose
    log: ReadingLog = field(default_factory=ReadingLog)
    cancel: threading.Event = field(default_factory=threading.Event)
    progress: float = 0.0
    status: str = "running"
    point_count: int = 0
    message: str = ""
    thread: threading.Thread | None = None
    # the commanded pose at the start: the arm is held if the setpoint never leaves it (the
    # measured pose jitters with the servo; it places the readings)
    setpoint_q_rad: F64 = None
    # a resumed scan runs only these sweeps (main) or steps (local) of its pattern
    redo: tuple[int, ...] | None = None
    centre: tuple[float, float] | None = None  # a local scan's grid centre (pan, tilt)


class ScanService:
    def __init__(self, rig: RigService, store: ScanStore, clock: Clock) -> None:
        self.rig = rig
        self.store = store
        self.clock = clock
        self.cfg = rig.cfg.scan
        sensors = rig.cfg.rig.range.sensors
        self.calibrations = tuple(Calibration.from_config(s) for s in sensors)
        self.offsets_head_m = [s.offset_head_m for s in sensors]
        self._lock = threading.Lock()
        self._current: ActiveScan | None = None
        self._last: ActiveScan | None = None
        self.map_ids: list[int] = []
        self.live = LiveMapFeed(self)

    # ---- state ---------------------------------------------------------------------------
    @property
    def progress(self) -> float | None:
        """The running scan's progress 0..1, or None."""
        cur = self._current
        return cur.progress if cur is not None and cur.status == "running" else None

    @property
    def active(self) -> int | None:
        """The running scan's id, or None."""
        cur = self._current
        return cur.id if cur is not None and cur.status == "running" else None

    def state(self) -> dict[str, Any] | None:
        """The running scan, else the last one of this session, for the state stream."""
        s = self._current or self._last
        if s is None:
            return None
        count = self._live_count(s) if s.status == "running" else s.point_count
        return {
            "id": s.id,
            "kind": s.kind,
            "status": s.status,
            "progress": round(s.progress, 4),
            "point_count": count,
        }

    def _live_count(self, s: ActiveScan) -> int:
        return len(self.live_points_m(s))

    def live_points_m(self, scan: ActiveScan | None = None) -> F64:
        """(N, 3) base-frame points of the running scan so far (unfiltered), for live views."""
        s = scan or self._current
        if s is None:
            return np.empty((0, 3))
        cloud = readings_to_cloud(
            s.log.arrays(), self.calibrations, self.offsets_head_m, s.T_base_ptu
        )
        return cloud.points_base_m

    def describe(self, record: ScanRecord) -> dict[str, Any]:
        out = record.to_json()
        s = self._current
        if s is not None and s.id == record.id:
            out.update(
                progress=s.progress, point_count=self._live_count(s), reading_count=len(s.log)
            )
        out["active_map"] = record.id in self.map_ids
        return out

    # ---- starting, cancelling ------------------------------------------------------------
    def params_for(self, kind: str, overrides: dict[str, Any]) -> MainScanParams | LocalScanParams:
        base = self.cfg.main if kind == "main" else self.cfg.local
        try:
            params = type(base).model_validate({**base.model_dump(), **overrides})
        except ValidationError as exc:
            err = exc.errors()[0]
            where = ".".join(str(p) for p in err["loc"]) or None
            raise BadRequest(f"{where or 'parameters'}: {err['msg']}", field=where) from None
        if isinstance(params, MainScanParams):
            pmin, pmax, tmin, tmax = self.rig.ptu_limits_rad
            if params.pan_min_rad < pmin or params.pan_max_rad > pmax:
                raise BadRequest(
                    f"the pan sector must lie within [{pmin:.3f}, {pmax:.3f}]", field="pan_min_rad"
                )
            if params.tilt_min_rad < tmin or params.tilt_max_rad > tmax:
                raise BadRequest(
                    f"the tilt sector must lie within [{tmin:.3f}, {tmax:.3f}]",
                    field="tilt_min_rad",
                )
        return params

    def start(
        self,
        kind: str,
        overrides: dict[str, Any],
        role: str,
        centre_rad: tuple[float, float] | None = None,
    ) -> int:
        if kind not in ("main", "local"):
            raise BadRequest("kind must be 'main' or 'local'", field="kind")
        params = self.params_for(kind, overrides)
        if centre_rad is not None:
            self._check_centre(centre_rad)
        rig = self.rig
        with self._lock:
            q = self._ready_to_scan()
            scan_id = self.store.create(kind, params.model_dump(), [float(v) for v in q], role)
            try:
                scan = self._hold(scan_id, kind, params)
            except Exception:
                self.store.delete(scan_id)
                raise
            self.store.set_pose(scan_id, [float(v) for v in scan.q_rad])  # the pose that places it
            scan.centre = centre_rad
        rig.events.record(
            "scan_started", f"{kind} scan {scan_id} started", role=role, data={"id": scan_id}
        )
        self._launch(scan)
        return scan_id

    def _check_centre(self, centre_rad: tuple[float, float]) -> None:
        pmin, pmax, tmin, tmax = self.rig.ptu_limits_rad
        pan, tilt = centre_rad
        if not pmin <= pan <= pmax:
            raise BadRequest(f"centre_pan_rad must be within [{pmin:.3f}, {pmax:.3f}]",
                             field="centre_pan_rad")  # fmt: skip
        if not tmin <= tilt <= tmax:
            raise BadRequest(f"centre_tilt_rad must be within [{tmin:.3f}, {tmax:.3f}]",
                             field="centre_tilt_rad")  # fmt: skip

    def resume(self, scan_id: int, role: str) -> int:
        """Rescan only the missing part of an ``incomplete`` scan, at the same arm pose; its
        readings join the scan's own, and it ends complete (or incomplete again)."""
        record = self.store.get(scan_id)
        if record is None:
            raise KeyError(scan_id)
        if record.status != "incomplete":
            raise Refused(
                "scan_not_incomplete", f"scan {scan_id} is {record.status}, not incomplete"
            )
        coverage = record.extra.get("coverage") or {}
        params = self.params_for(record.kind, record.parameters)
        with self._lock:
            q = self._ready_to_scan()
            moved = float(np.max(np.abs(q - np.array(record.q_rad or q))))
            if moved > MOVED_RAD:
                why = (f"the arm is {moved:.3f} rad from scan {scan_id}'s pose: go back to it "
                       "(goto) or start a new scan")  # fmt: skip
                raise Refused("scan_pose_changed", why)
            scan = self._hold(scan_id, record.kind, params)  # refused: the scan is unchanged
            self.store.reopen(scan_id)
            for row in self._readings(scan_id):
                scan.log.add(row[0], row[1], row[2], (row[3], row[4]), int(row[5]))
            scan.redo = tuple(int(i) for i in coverage.get("missing", ()))
            centre = coverage.get("centre")
            scan.centre = None if centre is None else (float(centre[0]), float(centre[1]))
        self.rig.events.record(
            "scan_resumed",
            f"{record.kind} scan {scan_id} resumed: {len(scan.redo)} missing part(s)",
            role=role,
            data={"id": scan_id, "missing": list(scan.redo)},
        )
        self._launch(scan)
        return scan_id

    def _readings(self, scan_id: int) -> F64:
        rows = self.store.readings(scan_id)
        return np.empty((0, 6)) if rows is None else rows

    def _ready_to_scan(self) -> F64:
        if self.active is not None:
            raise Refused("scan_running", f"scan {self.active} is running")
        state = self.rig.state()
        if state.ptu.fault:
            raise DeviceError("ptu", state.ptu.fault)
        return np.array(state.loop.measured_q_rad, dtype=np.float64)

    def _hold(
        self, scan_id: int, kind: str, params: MainScanParams | LocalScanParams
    ) -> ActiveScan:
        """The core's arbiter grants the hold (homed, idle, still) and holds the arm."""
        rig = self.rig
        held = rig.core.call("begin_scan", scan_id=scan_id, sync_state=True)
        q = np.array(rig.snapshot().measured_q_rad, dtype=np.float64)
        T = pose_base_ptu(rig.kin, q, rig.cfg.arm.ptu_mount)
        scan = ActiveScan(scan_id, kind, params, q, T)
        scan.setpoint_q_rad = np.array(held, dtype=np.float64)
        self._current = scan
        return scan

    def _launch(self, scan: ActiveScan) -> None:
        scan.thread = threading.Thread(
            target=self._run, args=(scan,), name=f"scan-{scan.id}", daemon=True
        )
        scan.thread.start()

    def cancel(self, scan_id: int) -> bool:
        """Ask the running scan to stop; False if ``scan_id`` is not running."""
        s = self._current
        if s is None or s.id != scan_id or s.status != "running":
            return False
        s.cancel.set()
        return True

    def wait(self, timeout_s: float = 10.0) -> None:
        s = self._current
        if s is not None and s.thread is not None:
            s.thread.join(timeout_s)

    def close(self) -> None:
        s = self._current
        if s is not None:
            s.cancel.set()
        self.wait(5.0)

    # ---- the worker ----------------------------------------------------------------------
    def _io(self, scan: ActiveScan) -> ScanIO:
        rig = self.rig

        def on_progress(fraction: float) -> None:
            scan.progress = fraction

        def check_still() -> None:
            moved = float(np.max(np.abs(rig.snapshot().setpoint_q_rad - scan.setpoint_q_rad)))
            if moved > MOVED_RAD:
                raise ArmMoved(f"the arm moved {moved:.4f} rad during the scan")

        return ScanIO(
            rig.ptu_port(f"scan:{scan.id}"),
            rig.range_port(),
            self.clock,
            contextlib.nullcontext(),  # the core serialises the serial line itself
            scan.cancel,
            sweep_timeout_factor=self.cfg.sweep_timeout_factor,
            calibrations=self.calibrations,
            on_progress=on_progress,
            check_still=check_still,
        )

    def _run(self, scan: ActiveScan) -> None:
        t0 = self.clock.now()
        status, message = "complete", ""
        try:
            io = self._io(scan)
            if isinstance(scan.params, MainScanParams):
                run_main(io, scan.params, scan.log, scan.redo)
            else:
                limits = self.rig.ptu_limits_rad
                scan.centre = run_local(
                    io, scan.params, scan.log, limits, centre=scan.centre, only=scan.redo
                )
        except Cancelled:
            status, message = "cancelled", "cancelled by request"
            self._halt_ptu(scan)
        except DeviceError as exc:  # the core has recorded the fault; its poller reconnects
            status, message = "failed", f"device fault: {exc}"
            self._halt_ptu(scan)
        except ArmMoved as exc:
            status, message = "failed", str(exc)
            self._halt_ptu(scan)
        except Exception as exc:  # a bug must not leave the scan "running" forever
            log.exception("scan %d", scan.id)
            status, message = "failed", f"internal error: {exc}"
            self._halt_ptu(scan)
        moved = float(np.max(np.abs(self.rig.snapshot().setpoint_q_rad - scan.setpoint_q_rad)))
        if status == "complete" and moved > MOVED_RAD:
            status, message = "failed", f"the arm moved {moved:.4f} rad during the scan"
        self._finish(scan, status, message, self.clock.now() - t0)

    def _halt_ptu(self, scan: ActiveScan) -> None:
        self.rig.ptu_port(f"scan:{scan.id}").stop()

    def finish_cloud(self, scan: ActiveScan) -> Cloud:
        cloud = readings_to_cloud(
            scan.log.arrays(), self.calibrations, self.offsets_head_m, scan.T_base_ptu
        )
        return filter_cloud(cloud, self.cfg.filters)

    def coverage(self, scan: ActiveScan) -> Coverage:
        readings = scan.log.arrays()
        if isinstance(scan.params, MainScanParams):
            return main_coverage(readings, scan.params)
        centre = scan.centre or (0.0, 0.0)
        return local_coverage(readings, scan.params, centre, self.rig.ptu_limits_rad)

    def _judge(
        self, scan: ActiveScan, status: str, message: str
    ) -> tuple[str, str, dict[str, Any]]:
        """A scan that ran to its end but covered less than ``scan.min_coverage`` of its
        pattern is ``incomplete``, and says why and how to finish it."""
        cov = self.coverage(scan)
        figures: dict[str, Any] = cov.to_json()
        if scan.centre is not None:
            figures["centre"] = list(scan.centre)
        notes = []
        if status == "complete" and cov.fraction < self.cfg.min_coverage:
            status = "incomplete"
            notes.append(
                f"covered {cov.fraction:.0%} of the pattern (needs {self.cfg.min_coverage:.0%}); "
                f"{cov.readings_taken} of {cov.readings_planned} readings, largest gap "
                f"{math.degrees(cov.largest_gap_rad):.1f} deg; POST /api/scans/{scan.id}/resume "
                "rescans the missing part"
            )
        if cov.faster_than_sensor:
            notes.append("read faster than the sensors' 38 ms sample time (repeated values)")
        return status, "; ".join([m for m in (message, *notes) if m]), figures

    def _finish(self, scan: ActiveScan, status: str, message: str, duration_s: float) -> None:
        try:
            status, message, figures = self._judge(scan, status, message)
            cloud = self.finish_cloud(scan)
            readings = readings_to_array(scan.log.arrays())
            self.store.finish(
                scan.id,
                status=status,
                points_m=cloud.points_base_m,
                reading_count=len(scan.log),
                duration_s=duration_s,
                message=message,
                progress=1.0 if status in ("complete", "incomplete") else scan.progress,
                coverage=figures,
                readings=readings,
            )
            scan.point_count = len(cloud)
        finally:
            scan.status, scan.message = status, message
            self._last, self._current = scan, None
            with contextlib.suppress(Exception):  # a dead core holds nothing
                self.rig.core.call("end_scan", scan_id=scan.id, sync_state=True)
        self.rig.events.record(
            f"scan_{status}",
            f"{scan.kind} scan {scan.id} {status}" + (f": {message}" if message else ""),
            data={"id": scan.id, "points": scan.point_count, "readings": len(scan.log)},
        )
        if status == "complete" and self.store.selection() is None:
            self.refresh_map()

    # ---- the active map ------------------------------------------------------------------
    def load_map(self) -> None:
        """At start-up: an event for every scan a crash interrupted, then the stored active
        map (if any) into the collision world."""
        for scan_id, kind in self.store.interrupted:
            self.rig.events.record(
                "scan_interrupted",
                f"{kind} scan {scan_id} was interrupted (the console stopped while it ran): "
                "marked failed",
                data={"id": scan_id, "kind": kind},
            )
        self.store.interrupted = []
        if self.store.active_ids():
            self.refresh_map()

    def refresh_map(self) -> dict[str, Any]:
        """Hand the active map to the collision worlds: the live map (mapping.live: every
        complete scan, or the chosen ones, oldest first, rays carving stale points away), or
        the union of the chosen scans."""
        if self.rig.cfg.mapping.live:
            chosen = self.store.selection()
            ids = (
                chosen
                if chosen is not None
                else self.store.complete_ids(self.rig.cfg.mapping.max_scans)
            )
            ids = sorted(i for i in ids if self.store.get(i) is not None)
            out = self.live.update(ids)
            points, inflation_m, unknown = out.points_m, out.inflation_m, out.unknown
            map_id = "live:" + ",".join(map(str, ids))
            self.rig.viz.show_removed(out.removed_m)
        else:
            ids = [i for i in self.store.active_ids() if self.store.get(i) is not None]
            points, inflation_m = self._map_with_uncertainty(ids)
            map_id, unknown = "scans:" + ",".join(map(str, ids)), None
        self.map_ids = ids
        self.rig.set_map(points, map_id, inflation_m, unknown=unknown)
        return {
            "scan_ids": ids,
            "point_count": int(points.shape[0]),
            "default": self.store.selection() is None,
        }

    def _map_with_uncertainty(self, ids: list[int]) -> tuple[F64, F64]:
        """The union of the scans and each point's uncertainty (mapping/uncertainty.py): the
        sampling gap over the union, the range and beam terms from each scan's PTU origin."""
        rig, gcfg = self.rig, self.rig.cfg.guard
        chunks, sensor_terms = [], []
        for i in ids:
            pts = self.store.points(i)
            record = self.store.get(i)
            chunks.append(pts)
            if record is None or record.q_rad is None or not self.calibrations:
                sensor_terms.append(np.zeros(len(pts)))  # an import: no sensor origin
                continue
            T = pose_base_ptu(rig.kin, np.array(record.q_rad), rig.cfg.arm.ptu_mount)
            origin = tuple(float(v) for v in T[:3, 3])
            terms = range_uncertainty_m(pts, origin, self.calibrations[0], gcfg)
            sensor_terms.append(terms)
        points = np.concatenate(chunks) if chunks else np.empty((0, 3))
        extra = np.concatenate(sensor_terms) if sensor_terms else np.empty(0)
        return points, sampling_gap_m(points, gcfg.map_max_gap_m) + extra

    def scan_unknown(self, role: str) -> dict[str, Any]:
        """A local scan of the PTU sector with the most unknown voxels in the sensors' reach
        (the live map's), from the arm's pose now. 409 ``nothing_unknown`` if there is none."""
        q = np.array(self.rig.snapshot().measured_q_rad, dtype=np.float64)
        T = pose_base_ptu(self.rig.kin, q, self.rig.cfg.arm.ptu_mount)
        sector = self.live.next_sector(T, self.rig.ptu_limits_rad, self.cfg.local)
        if sector is None:
            raise Refused("nothing_unknown", "no unknown space in the sensors' reach")
        scan_id = self.start("local", {}, role, centre_rad=(sector.pan_rad, sector.tilt_rad))
        return {"id": scan_id, **sector.__dict__}

    def set_map(self, scan_ids: list[int] | None) -> dict[str, Any]:
        if scan_ids is not None:
            for i in scan_ids:
                record = self.store.get(i)
                if record is None:
                    raise BadRequest(f"scan {i} does not exist", field="scan_ids")
                if record.status == "running":
                    raise Conflict(f"scan {i} is still running")
        self.store.set_selection(scan_ids)
        return self.refresh_map()

    def map_state(self) -> dict[str, Any]:
        n = self.rig.world.current().n_points
        return {
            "scan_ids": list(self.map_ids),
            "point_count": self._map_point_count(),
            "default": self.store.selection() is None,
            "world_point_count": n,
            "live": self.live.summary(),
        }

    def _map_point_count(self) -> int:
        live = self.live.current
        if self.rig.cfg.mapping.live and live is not None and live.scan_ids == self.map_ids:
            return int(np.count_nonzero(live.kept))
        return int(self.store.union(self.map_ids).shape[0])

    def delete(self, scan_id: int) -> None:
        if self.active == scan_id:
            raise Conflict(f"scan {scan_id} is running: cancel it first")
        if not self.store.delete(scan_id):
            raise KeyError(scan_id)
        chosen = self.store.selection()
        if chosen is not None and scan_id in chosen:
            self.store.set_selection([i for i in chosen if i != scan_id])
        if scan_id in self.map_ids:
            self.refresh_map()

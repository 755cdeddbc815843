"""The scan service's live map (mapping/livemap.py) fed from the stored scans.

Every input comes from the store — the points as stored (float32), the raw readings, the arm
pose — for the incremental update as a scan completes and for the rebuild at start-up alike,
so a restart gives the same map bit for bit. Updates run on the caller's thread (the scan's
worker, or a request's worker thread), never the event loop or the control loop; the result
goes to both collision worlds through ``rig.set_map`` (built off their loops, swapped in).
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from rigconsole.collision import UnknownSpace
from rigconsole.collision.gaps import sampling_gap_m
from rigconsole.mapping.explore import Sector, best_sector, unknown_directions
from rigconsole.mapping.livemap import LiveMap, Removal, ScanInput
from rigconsole.mapping.scan_input import make_scan_input, readings_from_array
from rigconsole.scan_params import LocalScanParams

if TYPE_CHECKING:
    from rigconsole.rig import RigService
    from rigconsole.services.scanner import ScanService

log = logging.getLogger(__name__)
F64 = NDArray[np.float64]


@dataclass(frozen=True)
class MapOutput:
    points_m: F64
    inflation_m: F64
    removed_m: F64  # points removed recently (the 3D view shows them for a while)
    update_s: float
    unknown: UnknownSpace | None = None  # the workspace's unknown voxels


class LiveMapFeed:
    """Keeps one :class:`LiveMap` in step with the stored scans."""

    def __init__(self, scanner: ScanService) -> None:
        self.scanner = scanner
        self.rig: RigService = scanner.rig
        self.cfg = self.rig.cfg.mapping
        self._lock = threading.Lock()
        self._map: LiveMap | None = None
        self._removed_at: dict[int, float] = {}  # removing scan -> wall time

    @property
    def current(self) -> LiveMap | None:
        return self._map

    def scan_input(self, scan_id: int) -> ScanInput:
        """One stored scan as the live map takes it."""
        store, rig = self.scanner.store, self.rig
        record = store.get(scan_id)
        raw = store.readings(scan_id)
        return make_scan_input(
            scan_id,
            store.points(scan_id),
            None if raw is None else readings_from_array(raw),
            None if record is None else record.q_rad,
            rig.cfg,
            rig.kin,
            rig.capsules,
            self.scanner.calibrations,
        )

    def update(self, ids: list[int]) -> MapOutput:
        """The live map of these scans (oldest first): extended when it already holds a
        prefix of them, rebuilt otherwise. Logs every removal as an event."""
        t0 = time.perf_counter()
        with self._lock:
            live = self._map
            if live is None or live.scan_ids != ids[: len(live.scan_ids)]:
                live = LiveMap(self.cfg, self.rig.cfg.guard.beam_half_angle_rad)
                self._removed_at = {}
            fresh = live.scan_ids == []
            for scan_id in ids[len(live.scan_ids) :]:
                removal = live.add_scan(self.scan_input(scan_id))
                if removal is not None:
                    self._removed_at[scan_id] = time.time()
                    if not fresh:
                        self._log(removal)
            self._map = live
            points, terms = live.kept_points()
            gap = sampling_gap_m(points, self.rig.cfg.guard.map_max_gap_m)
            removed = live.removed_since(self._recent())
            spec = live.grid.spec
            unknown = (  # a map of points only (imports) knows nothing of free space
                UnknownSpace.of(live.grid.unknown_mask(), spec.lo_m, spec.voxel_m)
                if bool(live.grid.seen.any())
                else None
            )
        return MapOutput(points, gap + terms, removed, time.perf_counter() - t0, unknown)

    def _recent(self) -> set[int]:
        horizon = time.time() - self.cfg.removed_visible_s
        return {s for s, at in self._removed_at.items() if at >= horizon}

    def _log(self, removal: Removal) -> None:
        data: dict[str, Any] = removal.to_json()
        self.rig.events.record(
            "map_points_removed",
            f"scan {removal.scan_id} removed {data['count']} stale map points "
            f"(from scans {', '.join(map(str, removal.from_scans))})",
            data=data,
        )

    def next_sector(
        self, T_base_ptu: F64, limits_rad: tuple[float, float, float, float],
        local: LocalScanParams,
    ) -> Sector | None:  # fmt: skip
        """The local-scan-sized PTU sector with the most unknown voxels in reach (None: no
        live map yet, or nothing unknown in reach)."""
        live = self._map
        if live is None:
            return None
        centres = live.grid.spec.centres_m(np.flatnonzero(~live.grid.seen))
        reach = max(s.max_range_m for s in self.rig.cfg.rig.range.sensors)
        dirs = unknown_directions(centres, T_base_ptu, self.cfg.carve_min_range_m, reach)
        return best_sector(dirs, limits_rad, local.half_width_pan_rad, local.half_width_tilt_rad)

    def summary(self) -> dict[str, Any]:
        live = self._map
        if live is None:
            return {"live": self.cfg.live, "removed_points": 0, "voxels": None}
        return {
            "live": self.cfg.live,
            "removed_points": int(np.count_nonzero(~live.kept)),
            "voxels": live.grid.counts(),
            "memory_bytes": live.nbytes,
        }

"""The live map: scans applied oldest first, each one's rays carving the workspace's occupancy
(mapping/occupancy.py) and judging the points of every older scan (mapping/ray_kernels.py).

A point is **stale** once at least ``stale_min_rays`` rays of newer scans whose beams contained
it read past it (nearer than the reading minus the slack: the sensor's noise model), and those
contradictions outnumber the newer confirmations (echoes within the slack of the point) by
``stale_ratio``. A stale point leaves the map for good, recorded with the scan that removed it.
So a newer scan of a region supersedes an older one there, and what it did not look at stays.
A newer scan's points are never judged by older rays (something that appeared stays).

Deterministic: the same scans in the same order give the same map, bit for bit (the scan
service rebuilds it from the stored scans at every start, and updates it incrementally with
the same code as scans complete). Imported scans (no readings) add points and carve nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from rigconsole.mapping.occupancy import GridSpec, OccupancyGrid
from rigconsole.mapping.ray_kernels import point_evidence
from rigconsole.mapping.rays import Rays
from rigconsole.mapping_config import MappingConfig

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


@dataclass(frozen=True)
class ScanInput:
    """One stored scan as the live map takes it."""

    scan_id: int
    points_m: F64  # (N, 3) its filtered points
    sensor_terms_m: F64  # (N,) each point's range + beam uncertainty (0 for imports)
    rays: Rays | None  # None: an import (points only)
    body: tuple[F64, F64, F64] | None = None  # the arm's capsules at the scan pose


@dataclass(frozen=True)
class Removal:
    """Points one scan removed: which scan, how many, from which older scans, where."""

    scan_id: int
    points_m: F64
    from_scans: tuple[int, ...]

    def to_json(self) -> dict[str, object]:
        return {
            "scan_id": self.scan_id,
            "count": len(self.points_m),
            "from_scans": list(self.from_scans),
        }


@dataclass
class LiveMap:
    cfg: MappingConfig
    beam_half_angle_rad: float
    grid: OccupancyGrid = field(init=False)
    scan_ids: list[int] = field(default_factory=list)
    points_m: F64 = field(default_factory=lambda: np.empty((0, 3)))
    terms_m: F64 = field(default_factory=lambda: np.empty(0))
    point_scan: I64 = field(default_factory=lambda: np.empty(0, np.int64))
    contra: NDArray[np.int32] = field(default_factory=lambda: np.empty(0, np.int32))
    support: NDArray[np.int32] = field(default_factory=lambda: np.empty(0, np.int32))
    removed_by: I64 = field(default_factory=lambda: np.empty(0, np.int64))
    removals: list[Removal] = field(default_factory=list)

    def __post_init__(self) -> None:
        spec = GridSpec.from_config(self.cfg)
        self.grid = OccupancyGrid(spec, self.cfg, self.beam_half_angle_rad)

    def add_scan(self, scan: ScanInput) -> Removal | None:
        """Apply one scan (newer than every scan applied so far); returns what it removed."""
        if self.scan_ids and scan.scan_id <= self.scan_ids[-1]:
            raise ValueError("scans must be applied oldest first")
        removal = None
        if scan.rays is not None and len(scan.rays):
            removal = self._judge(scan.scan_id, scan.rays)
            self.grid.apply_scan(scan.rays, scan.body)
        n = len(scan.points_m)
        self.points_m = np.concatenate([self.points_m, np.asarray(scan.points_m).reshape(-1, 3)])
        self.terms_m = np.concatenate([self.terms_m, np.asarray(scan.sensor_terms_m)])
        self.point_scan = np.concatenate([self.point_scan, np.full(n, scan.scan_id, np.int64)])
        self.contra = np.concatenate([self.contra, np.zeros(n, np.int32)])
        self.support = np.concatenate([self.support, np.zeros(n, np.int32)])
        self.removed_by = np.concatenate([self.removed_by, np.full(n, -1, np.int64)])
        self.scan_ids.append(scan.scan_id)
        if removal is not None:
            self.removals.append(removal)
        return removal

    def _judge(self, scan_id: int, rays: Rays) -> Removal | None:
        live = self.removed_by < 0
        if not np.any(live):
            return None
        spec = self.grid.spec
        contra, support = point_evidence(
            rays.origin_m,
            rays.direction,
            rays.range_m,
            rays.slack_m,
            rays.carves,
            rays.hit,
            self.points_m,
            live,
            np.asarray(spec.lo_m),
            spec.voxel_m,
            np.asarray(spec.dims, np.int64),
            math.tan(self.beam_half_angle_rad),
            self.cfg.carve_min_range_m,
        )
        self.contra += contra
        self.support += support
        stale = (
            live
            & (self.contra >= self.cfg.stale_min_rays)
            & (self.contra > self.cfg.stale_ratio * self.support)
        )
        if not np.any(stale):
            return None
        self.removed_by[stale] = scan_id
        sources = tuple(int(s) for s in np.unique(self.point_scan[stale]))
        return Removal(scan_id, self.points_m[stale].copy(), sources)

    # ---- reading it ------------------------------------------------------------------------
    @property
    def kept(self) -> NDArray[np.bool_]:
        out: NDArray[np.bool_] = self.removed_by < 0
        return out

    def kept_points(self) -> tuple[F64, F64]:
        """(K, 3) the points still believed and (K,) their sensor terms."""
        k = self.kept
        return self.points_m[k], self.terms_m[k]

    def removed_since(self, scan_ids: set[int]) -> F64:
        """(R, 3) the points the given scans removed."""
        pick = np.isin(self.removed_by, list(scan_ids)) if scan_ids else np.zeros(0, bool)
        out: F64 = self.points_m[pick] if scan_ids else np.empty((0, 3))
        return out

    @property
    def nbytes(self) -> int:
        arrays = (self.points_m, self.terms_m, self.point_scan, self.contra, self.support)
        return self.grid.nbytes + sum(a.nbytes for a in arrays) + self.removed_by.nbytes


def build(cfg: MappingConfig, beam_half_angle_rad: float, scans: list[ScanInput]) -> LiveMap:
    """A live map from scans (oldest first): the rebuild after a restart."""
    live = LiveMap(cfg, beam_half_angle_rad)
    for scan in sorted(scans, key=lambda s: s.scan_id):
        live.add_scan(scan)
    return live

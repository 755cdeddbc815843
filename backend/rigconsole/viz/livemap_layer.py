"""The live map in the 3D view: the unknown space near the arm (never-observed voxels within
``NEAR_M`` of its capsules, as a light cloud of voxel centres) and the points the live map
removed as stale, in magenta, for ``mapping.removed_visible_s``.

Node names: ``/map/unknown``, ``/map/removed``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
import viser

from rigconsole.mapping.livemap import LiveMap
from rigconsole.viz.geometry import F64, cloud_frame, distance_to_capsules

NEAR_M = 0.25  # unknown space shown within this of the arm's surface
MAX_UNKNOWN_POINTS = 20_000
UNKNOWN_COLOR = (150, 190, 255)
REMOVED_COLOR = (255, 0, 200)
# the arm must move this far (any capsule end) before the unknown shell is recomputed, and
# while it keeps moving the shell is recomputed at most this often (a display, not the guard)
REFRESH_MOVE_M = 0.03
REFRESH_MIN_S = 0.5
_CHUNK = 8192  # points per distance chunk: bounded temporaries (~2 MB), not ~50 MB at once


def unknown_near(live: LiveMap, segments: tuple[F64, F64, F64], near_m: float) -> F64:
    """(K, 3) centres of the never-observed voxels within ``near_m`` of the capsules, in the
    grid's flat order. Only the voxels of the capsules' bounding box (in index space) are
    looked at, in bounded chunks: the arm's neighbourhood, not the whole workspace
    (:func:`unknown_near_reference` is the whole-grid twin the tests compare with)."""
    p0, p1, radius = segments
    spec = live.grid.spec
    lo, hi = _box(segments, near_m)
    dims = np.asarray(spec.dims)
    rel_lo = (lo - np.asarray(spec.lo_m)) / spec.voxel_m - 0.5
    rel_hi = (hi - np.asarray(spec.lo_m)) / spec.voxel_m - 0.5
    # a superset of the box in whole voxels; the exact test on the centres follows
    i_lo = np.clip(np.floor(rel_lo), 0, dims - 1).astype(np.int64)
    i_hi = np.clip(np.ceil(rel_hi), 0, dims - 1).astype(np.int64)
    nx, ny, nz = spec.dims
    unseen = ~live.grid.seen.reshape(nz, ny, nx)[
        i_lo[2] : i_hi[2] + 1, i_lo[1] : i_hi[1] + 1, i_lo[0] : i_hi[0] + 1
    ]
    iz, iy, ix = np.nonzero(unseen)
    flat = (ix + i_lo[0]) + nx * ((iy + i_lo[1]) + ny * (iz + i_lo[2]))
    centres = spec.centres_m(flat)
    centres = centres[np.all((centres >= lo) & (centres <= hi), axis=1)]
    d = distance_to_capsules(centres, p0, p1, radius, chunk=_CHUNK)
    out: F64 = centres[d <= near_m]
    return out


def unknown_near_reference(live: LiveMap, segments: tuple[F64, F64, F64], near_m: float) -> F64:
    """The brute-force twin of :func:`unknown_near`: every unseen voxel of the grid."""
    p0, p1, radius = segments
    lo, hi = _box(segments, near_m)
    centres = live.grid.spec.centres_m(np.flatnonzero(~live.grid.seen))
    centres = centres[np.all((centres >= lo) & (centres <= hi), axis=1)]
    d = distance_to_capsules(centres, p0, p1, radius)
    out: F64 = centres[d <= near_m]
    return out


def _box(segments: tuple[F64, F64, F64], near_m: float) -> tuple[F64, F64]:
    p0, p1, radius = segments
    pad = float(radius.max()) + near_m
    return np.minimum(p0, p1).min(axis=0) - pad, np.maximum(p0, p1).max(axis=0) + pad


class LiveMapLayer:
    def __init__(
        self,
        server: viser.ViserServer,
        removed_visible_s: float,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.server = server
        self.removed_visible_s = removed_visible_s
        self.clock = clock
        self._refreshed_s = -math.inf
        self.pending = False  # the arm moved since the shell was last computed
        self.unknown: viser.PointCloudHandle | None = None
        self.removed: viser.PointCloudHandle | None = None
        self._removed_until = 0.0
        self._key: tuple[int, int] | None = None
        self._ends: F64 | None = None
        self.unknown_count = 0

    def show_removed(self, points_m: F64) -> None:
        pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        self._clear_removed()
        if len(pts) == 0:
            return
        self.removed = _cloud(self.server, "/map/removed", pts, REMOVED_COLOR, 0.008)
        self._removed_until = self.clock() + self.removed_visible_s

    def update(self, live: LiveMap | None, segments: tuple[F64, F64, F64]) -> None:
        """Refresh the unknown shell when the map changed or the arm moved; expire the
        removed points."""
        now = self.clock()
        if self.removed is not None and now > self._removed_until:
            self._clear_removed()
        if live is None:
            return
        key = (id(live), len(live.scan_ids))
        ends = np.concatenate([segments[0], segments[1]])
        moved = self._ends is None or float(np.max(np.abs(ends - self._ends))) > REFRESH_MOVE_M
        if key == self._key and not moved:
            self.pending = False
            return
        if key == self._key and now - self._refreshed_s < REFRESH_MIN_S:
            self.pending = True  # shown where the arm was; caught up at the next interval
            return
        self._key, self._ends, self._refreshed_s, self.pending = key, ends, now, False
        pts = unknown_near(live, segments, NEAR_M)
        if len(pts) > MAX_UNKNOWN_POINTS:
            pts = pts[:: len(pts) // MAX_UNKNOWN_POINTS + 1]
        self.unknown_count = len(pts)
        if self.unknown is not None:
            self.unknown.remove()
            self.unknown = None
        if len(pts):
            self.unknown = _cloud(self.server, "/map/unknown", pts, UNKNOWN_COLOR, 0.012)

    def _clear_removed(self) -> None:
        if self.removed is not None:
            self.removed.remove()
            self.removed = None


def _cloud(
    server: viser.ViserServer, name: str, pts: F64, color: tuple[int, int, int], size_m: float
) -> viser.PointCloudHandle:
    centre, rel, precision = cloud_frame(pts)
    colors = np.tile(np.array(color, dtype=np.uint8), (len(pts), 1))
    return server.scene.add_point_cloud(
        name,
        rel,
        colors,
        point_size=size_m,
        precision=precision,  # type: ignore[arg-type]
        position=centre,
        point_shading="flat",
    )

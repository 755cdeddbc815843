"""The collision world: a scanned cloud (and an optional floor) turned into a query structure.

:class:`CollisionWorld` is immutable: a new scan builds a new world, and
:class:`WorldHolder` swaps it in atomically when its build is done, so the control loop never
waits for a build and never sees half of one. :func:`warmup` compiles the numba kernels
(cached on disk, ``cache=True``) so the first control tick does not pay for it.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rigconsole.collision.clearance import (
    _F_HEADER,
    _HEADER,
    _MAX_CELLS,
    _MAX_FINE_PER_CELL,
    Bools,
    ClearanceResult,
    VoxelGrid,
    _cell,
    _jit,
    clearance_brute,
)

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
log = logging.getLogger(__name__)

DEFAULT_HORIZON_M = 0.10
_FINE_TARGET_POINTS = 24.0  # points per fine cell the subdivision aims at


# ---- building the grid (numba) -----------------------------------------------------------------
def _bounds_py(points: F64) -> tuple[F64, F64, bool]:
    """Bounding box of the cloud and whether every coordinate is finite (one pass)."""
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    finite = True
    for i in range(points.shape[0]):
        for k in range(3):
            v = points[i, k]
            finite = finite and math.isfinite(v)
            lo[k], hi[k] = min(lo[k], v), max(hi[k], v)
    return lo, hi, finite


def _sphere_py(pts: F64, s: int, e: int, out: F64, o: int) -> None:
    """Bounding sphere of pts[s:e] into out[o:o+4]: centre = box centre, radius inflated."""
    lx, ly, lz = pts[s, 0], pts[s, 1], pts[s, 2]
    hx, hy, hz = lx, ly, lz
    for i in range(s + 1, e):
        lx, ly, lz = min(lx, pts[i, 0]), min(ly, pts[i, 1]), min(lz, pts[i, 2])
        hx, hy, hz = max(hx, pts[i, 0]), max(hy, pts[i, 1]), max(hz, pts[i, 2])
    cx, cy, cz = 0.5 * (lx + hx), 0.5 * (ly + hy), 0.5 * (lz + hz)
    r2 = 0.0
    for i in range(s, e):
        dx, dy, dz = pts[i, 0] - cx, pts[i, 1] - cy, pts[i, 2] - cz
        r2 = max(r2, dx * dx + dy * dy + dz * dz)
    out[o], out[o + 1], out[o + 2] = cx, cy, cz
    out[o + 3] = math.sqrt(r2) * (1.0 + 1e-9) + 1e-12


def _coarse_order_py(points: F64, geo: F64, dims: I64) -> tuple[F64, I64, I64, int]:
    """Counting sort by coarse cell: points and their indices in cell order, CSR starts."""
    nx, ny, nz = dims[0], dims[1], dims[2]
    n = points.shape[0]
    ckey = np.empty(n, np.int64)
    start = np.zeros(nx * ny * nz + 1, np.int64)
    for i in range(n):
        ix = _cell(points[i, 0], geo[0], geo[4], nx)
        iy = _cell(points[i, 1], geo[1], geo[4], ny)
        iz = _cell(points[i, 2], geo[2], geo[4], nz)
        ckey[i] = ix + nx * (iy + ny * iz)
        start[ckey[i] + 1] += 1
    n_occ = 0
    for c in range(nx * ny * nz):
        n_occ += start[c + 1] > 0
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    pts, order = np.empty((n, 3)), np.empty(n, np.int64)
    for i in range(n):
        dst = fill[ckey[i]]
        fill[ckey[i]] += 1
        pts[dst, 0], pts[dst, 1], pts[dst, 2], order[dst] = (
            points[i, 0],
            points[i, 1],
            points[i, 2],
            i,
        )
    return pts, order, start, n_occ


def _build_py(points: F64, geo: F64, dims: I64) -> tuple[F64, I64, F64, I64]:
    """Sort by (coarse cell, fine cell); pack the CSR tables and bounding spheres (clearance.py)."""
    n, ncell = points.shape[0], dims[0] * dims[1] * dims[2]
    pts, order, start, kc = _coarse_order(points, geo, dims)
    k = min(max(round(math.sqrt(n / max(kc, 1) / _FINE_TARGET_POINTS)), 1), _MAX_FINE_PER_CELL)
    inv_fine = k / geo[3]
    lookup, c_fstart = np.full(ncell, -1, np.int64), np.empty(kc + 1, np.int64)
    c_sph, f_sph, f_pstart = np.empty(4 * kc), np.empty(4 * n), np.empty(n + 1, np.int64)
    big = 0  # the fullest cell: scratch for sorting one cell in place
    for c in range(ncell):
        big = max(big, start[c + 1] - start[c])
    src, src_order = np.empty((big, 3)), np.empty(big, np.int64)
    fbin, count = np.empty(big, np.int64), np.zeros(k * k * k + 1, np.int64)
    node, kf = 0, 0
    for c in range(ncell):
        s, e = start[c], start[c + 1]
        if e == s:
            continue
        ox = geo[0] + (c % dims[0]) * geo[3]
        oy = geo[1] + ((c // dims[0]) % dims[1]) * geo[3]
        oz = geo[2] + (c // (dims[0] * dims[1])) * geo[3]
        count[:] = 0
        for j in range(e - s):
            x, y, z = pts[s + j, 0], pts[s + j, 1], pts[s + j, 2]
            src[j, 0], src[j, 1], src[j, 2], src_order[j] = x, y, z, order[s + j]
            fx, fy = _cell(x, ox, inv_fine, k), _cell(y, oy, inv_fine, k)
            fbin[j] = fx + k * (fy + k * _cell(z, oz, inv_fine, k))
            count[fbin[j] + 1] += 1
        for b in range(k * k * k):
            count[b + 1] += count[b]
        for j in range(e - s):
            dst = s + count[fbin[j]]
            count[fbin[j]] += 1
            pts[dst, 0], pts[dst, 1], pts[dst, 2] = src[j, 0], src[j, 1], src[j, 2]
            order[dst] = src_order[j]
        lookup[c], c_fstart[node] = node, kf
        _sphere(pts, s, e, c_sph, 4 * node)
        prev = 0
        for b in range(k * k * k):  # count[b] is now the end of fine bin b
            if count[b] > prev:
                f_pstart[kf] = s + prev
                _sphere(pts, s + prev, s + count[b], f_sph, 4 * kf)
                kf += 1
            prev = count[b]
        node += 1
    c_fstart[kc], f_pstart[kf] = kf, n
    fnodes = np.zeros(_F_HEADER + 4 * (kc + kf))
    fnodes[:5] = geo
    fnodes[_F_HEADER : _F_HEADER + 4 * kc] = c_sph
    fnodes[_F_HEADER + 4 * kc :] = f_sph[: 4 * kf]
    cfs, fps = _HEADER + ncell, _HEADER + ncell + kc + 1
    inodes = np.zeros(fps + kf + 1, np.int64)
    header = inodes[:_HEADER]
    header[0], header[1], header[2], header[6] = n, kc, kf, k
    header[3], header[4], header[5] = dims[0], dims[1], dims[2]
    header[7], header[8], header[9] = cfs, fps, _F_HEADER + 4 * kc
    inodes[_HEADER:cfs] = lookup
    inodes[cfs:fps] = c_fstart
    inodes[fps:] = f_pstart[: kf + 1]
    return pts, order, fnodes, inodes


_bounds = _jit(_bounds_py)
_sphere = _jit(_sphere_py)
_coarse_order = _jit(_coarse_order_py)
_build = _jit(_build_py)


def build_grid(points_m: F64, *, cell_m: float) -> VoxelGrid:
    """Voxel grid of a cloud (N, 3) with coarse cells of edge ``cell_m`` (doubled while the
    dense cell table would exceed 4 M cells, which only a cloud kilometres across needs)."""
    pts = np.ascontiguousarray(points_m, dtype=np.float64).reshape(-1, 3)
    if not cell_m > 0:
        raise ValueError("cell_m must be positive")
    lo, hi, finite = _bounds(pts)
    if not finite:
        raise ValueError("points_m must be finite")
    if len(pts) == 0:
        lo, hi = np.zeros(3), np.zeros(3)
    while True:
        dims = (np.floor((hi - lo) / cell_m).astype(np.int64) + 1).clip(1)
        if int(np.prod(dims)) <= _MAX_CELLS:
            break
        cell_m *= 2.0
    sorted_m, order, fnodes, inodes = _build(pts, np.array([*lo, cell_m, 1.0 / cell_m]), dims)
    return VoxelGrid(sorted_m, order, fnodes, inodes)


# ---- the world -------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class CollisionWorld:
    """An immutable snapshot of the obstacles: a cloud in the base frame and an optional floor.

    Build with :meth:`build`. ``horizon_m`` is the default horizon of :meth:`clearance`;
    ``built_at`` is wall time (``time.time``), ``build_s`` the build's duration.
    """

    grid: VoxelGrid
    floor_z_m: float | None
    horizon_m: float
    build_s: float
    built_at: float
    map_id: str
    version: int

    @classmethod
    def build(
        cls,
        points_base_m: F64,
        *,
        floor_z_m: float | None = None,
        horizon_m: float = DEFAULT_HORIZON_M,
        cell_m: float | None = None,
        map_id: str = "",
        version: int = 0,
        wall_clock: Callable[[], float] = time.time,
    ) -> CollisionWorld:
        """points_base_m (N, 3), N may be 0. ``cell_m`` defaults to the horizon (2.5..25 cm)."""
        if not horizon_m > 0:
            raise ValueError("horizon_m must be positive")
        cell = cell_m if cell_m is not None else min(max(horizon_m, 0.025), 0.25)
        t0 = time.perf_counter()
        grid = build_grid(points_base_m, cell_m=cell)
        build_s = time.perf_counter() - t0
        return cls(grid, floor_z_m, float(horizon_m), build_s, wall_clock(), map_id, version)

    @classmethod
    def empty(
        cls, *, floor_z_m: float | None = None, horizon_m: float = DEFAULT_HORIZON_M
    ) -> CollisionWorld:
        """A world without points (the floor only, if given): every query reports no point."""
        return cls.build(np.zeros((0, 3)), floor_z_m=floor_z_m, horizon_m=horizon_m)

    @property
    def n_points(self) -> int:
        return self.grid.n_points

    @property
    def points_m(self) -> F64:
        """(N, 3) the cloud, in cell order."""
        return self.grid.points_m

    def clearance(
        self,
        p0_m: F64,
        p1_m: F64,
        radius_m: F64,
        mask: Bools | None = None,
        *,
        horizon_m: float | None = None,
    ) -> ClearanceResult:
        """Clearance of capsules (C, 3), (C, 3), (C,) to the points and the floor.

        ``mask`` (C,) picks the capsules that take part (``CapsuleModel.world_mask``; all if
        None). ``horizon_m``: None = the world's, ``math.inf`` = exact unbounded.
        """
        horizon = self.horizon_m if horizon_m is None else horizon_m
        return self.grid.clearance(
            p0_m, p1_m, radius_m, horizon_m=horizon, mask=mask, floor_z_m=self.floor_z_m
        )

    def clear_batch(
        self, p0_m: F64, p1_m: F64, radius_m: F64, margin_m: float, mask: Bools | None = None
    ) -> Bools:
        """(B, C, 3) segments -> (B,) True where every capsule's clearance exceeds margin_m."""
        return self.grid.clear_batch(
            p0_m, p1_m, radius_m, margin_m, mask=mask, floor_z_m=self.floor_z_m
        )

    def clearance_brute(
        self,
        p0_m: F64,
        p1_m: F64,
        radius_m: F64,
        mask: Bools | None = None,
        *,
        horizon_m: float = math.inf,
    ) -> ClearanceResult:
        """The reference: every point against every segment (slow; tests and benchmarks)."""
        return clearance_brute(
            self.grid.points_m,
            p0_m,
            p1_m,
            radius_m,
            mask=mask,
            floor_z_m=self.floor_z_m,
            horizon_m=horizon_m,
        )


def warmup() -> float:
    """Compile (or load from the on-disk cache) every kernel; returns the seconds it took."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(0)
    world = CollisionWorld.build(rng.uniform(-1, 1, (200, 3)), floor_z_m=-1.0)
    p0, p1, radius = rng.uniform(-1, 1, (2, 3)), rng.uniform(-1, 1, (2, 3)), np.full(2, 0.05)
    world.clearance(p0, p1, radius)
    world.clearance(p0, p1, radius, horizon_m=math.inf)
    world.clear_batch(p0[None], p1[None], radius, 0.01)
    return time.perf_counter() - t0


# ---- holding the current world ---------------------------------------------------------------
@dataclass(frozen=True)
class WorldSettings:
    """How :class:`WorldHolder` builds its worlds (see :meth:`CollisionWorld.build`)."""

    floor_z_m: float | None = None
    horizon_m: float = DEFAULT_HORIZON_M
    cell_m: float | None = None


Builder = Callable[[F64, WorldSettings, str, int], CollisionWorld]


def _default_builder(
    points_m: F64, settings: WorldSettings, map_id: str, version: int
) -> CollisionWorld:
    return CollisionWorld.build(
        points_m,
        floor_z_m=settings.floor_z_m,
        horizon_m=settings.horizon_m,
        cell_m=settings.cell_m,
        map_id=map_id,
        version=version,
    )


class WorldHolder:
    """Holds the current :class:`CollisionWorld`; rebuilds on a thread and swaps atomically.

    Readers call :meth:`current` (one attribute read, no lock) and keep using the world they
    got. A rebuild swaps in its world when it is done, unless a newer rebuild got there first.
    ``builder`` is injectable so tests can hold a build in progress.
    """

    def __init__(
        self,
        settings: WorldSettings | None = None,
        *,
        world: CollisionWorld | None = None,
        builder: Builder = _default_builder,
    ) -> None:
        self.settings = settings or WorldSettings()
        self._builder = builder
        empty = np.zeros((0, 3))
        if world is None:  # start empty (not through ``builder``, which may be a test's gate)
            world = _default_builder(empty, self.settings, "", 0)
        self._current = world
        self._lock = threading.Lock()  # writers only: version numbers and the swap
        self._next_version = self._current.version + 1

    def current(self) -> CollisionWorld:
        """The newest finished world (never blocks)."""
        return self._current

    def rebuild(
        self, points_base_m: F64, *, map_id: str = "", settings: WorldSettings | None = None
    ) -> CollisionWorld:
        """Build now, on the caller's thread, and swap in the result."""
        version = self._take_version()
        world = self._builder(points_base_m, settings or self.settings, map_id, version)
        self._swap(world)
        return world

    def rebuild_async(
        self, points_base_m: F64, *, map_id: str = "", settings: WorldSettings | None = None
    ) -> Future[CollisionWorld]:
        """Build on a background thread; the future resolves to the new world once swapped in."""
        version = self._take_version()
        points = np.array(points_base_m, dtype=np.float64)  # a copy: the caller may reuse it
        future: Future[CollisionWorld] = Future()
        use = settings or self.settings

        def run() -> None:
            try:
                world = self._builder(points, use, map_id, version)
            except Exception as exc:
                log.exception("collision world build %d failed", version)
                future.set_exception(exc)
                return
            self._swap(world)
            future.set_result(world)

        threading.Thread(target=run, name=f"collision-world-{version}", daemon=True).start()
        return future

    def warmup(self) -> float:
        """Compile the kernels now (see :func:`warmup`), before the first control tick."""
        return warmup()

    def _take_version(self) -> int:
        with self._lock:
            version = self._next_version
            self._next_version += 1
            return version

    def _swap(self, world: CollisionWorld) -> None:
        with self._lock:
            if world.version > self._current.version:
                self._current = world

"""The live map's ray kernels (numba), each with a brute-force numpy reference the tests hold
it equal to.

The beam is a cone of half-angle a around the ray's axis from the sensor's origin o along the
unit direction u. A place c is *in the beam* between t_lo and t_hi when, with v = c - o and
t = v . u, t_lo <= t <= t_hi and the distance from the axis sqrt(|v|^2 - t^2) <= t tan(a):
a beam that reaches it would have lit it. Nothing outside the cone is ever carved, so a ray
passing beside a surface leaves it alone.

- :func:`carve_counts`: per voxel, how many rays saw it free (its centre in the beam and its
  whole extent nearer than the reading minus the slack) and how many ended in it (echoes).
- :func:`point_evidence`: per map point, how many rays of a newer scan contradict it (in the
  beam, nearer than the reading minus the slack) and how many confirm it (in the beam, within
  the slack of an echo's distance).

Both walk each ray's axis in one-cell steps and visit only the cells a ball around each step
covers (the cone's radius there plus 0.6 cells), stamping what they tested with the ray's index so
nothing is counted twice.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
I32 = NDArray[np.int32]
I64 = NDArray[np.int64]
Bools = NDArray[np.bool_]

_jit: Any = numba.njit(cache=True, nogil=True, error_model="numpy")
# the walk samples the axis every cell; every place in the beam lies within half a cell (along
# the axis) of a sample, so a ball of the beam's radius there plus 0.6 cells holds it
_BALL = 0.6


def _span_py(c: float, rad: float, lo: float, voxel: float, n: int) -> tuple[int, int]:
    a = math.floor((c - rad - lo) / voxel)
    b = math.floor((c + rad - lo) / voxel)
    return max(a, 0), min(b, n - 1)


_span = _jit(_span_py)


def _carve_py(
    origin: F64,
    direction: F64,
    t_end: F64,
    carves: Bools,
    end_m: F64,
    hit: Bools,
    geo: F64,
    dims: I64,
    t_lo: float,
    free_n: I32,
    hit_n: I32,
    stamp: I64,
) -> None:
    """t_end (N,): the farthest centre distance along the axis a free voxel may have; end_m
    (N, 3): the echo's point. Counts into free_n / hit_n (flat voxel index x + nx (y + ny z))."""
    lo0, lo1, lo2, voxel, tan_a = geo[0], geo[1], geo[2], geo[3], geo[4]
    nx, ny, nz = dims[0], dims[1], dims[2]
    step = voxel
    for r in range(origin.shape[0]):
        ox, oy, oz = origin[r, 0], origin[r, 1], origin[r, 2]
        ux, uy, uz = direction[r, 0], direction[r, 1], direction[r, 2]
        if carves[r] and t_end[r] >= t_lo:
            t = t_lo
            while t <= t_end[r] + step:
                cx, cy, cz = ox + t * ux, oy + t * uy, oz + t * uz
                rad = t * tan_a + _BALL * voxel
                ax, bx = _span(cx, rad, lo0, voxel, nx)
                ay, by = _span(cy, rad, lo1, voxel, ny)
                az, bz = _span(cz, rad, lo2, voxel, nz)
                for iz in range(az, bz + 1):
                    for iy in range(ay, by + 1):
                        for ix in range(ax, bx + 1):
                            k = ix + nx * (iy + ny * iz)
                            if stamp[k] == r:
                                continue
                            stamp[k] = r
                            vx = lo0 + (ix + 0.5) * voxel - ox
                            vy = lo1 + (iy + 0.5) * voxel - oy
                            vz = lo2 + (iz + 0.5) * voxel - oz
                            tv = vx * ux + vy * uy + vz * uz
                            if tv < t_lo or tv > t_end[r]:
                                continue
                            lat2 = vx * vx + vy * vy + vz * vz - tv * tv
                            if lat2 <= (tv * tan_a) ** 2:
                                free_n[k] += 1
                t += step
        if hit[r]:
            ix = math.floor((end_m[r, 0] - lo0) / voxel)
            iy = math.floor((end_m[r, 1] - lo1) / voxel)
            iz = math.floor((end_m[r, 2] - lo2) / voxel)
            if 0 <= ix < nx and 0 <= iy < ny and 0 <= iz < nz:
                hit_n[ix + nx * (iy + ny * iz)] += 1


_carve = _jit(_carve_py)


def carve_limits(range_m: F64, slack_m: F64, voxel_m: float) -> F64:
    """(N,) the farthest voxel centre a ray may free: its whole voxel (half a diagonal around
    the centre) nearer than the reading minus the slack."""
    out: F64 = range_m - slack_m - 0.5 * math.sqrt(3.0) * voxel_m
    return out


def carve_counts(
    origin: F64,
    direction: F64,
    range_m: F64,
    slack_m: F64,
    carves: Bools,
    hit: Bools,
    lo_m: F64,
    voxel_m: float,
    dims: I64,
    tan_half_angle: float,
    t_lo_m: float,
) -> tuple[I32, I32]:
    """(free_n, hit_n), each (nx * ny * nz,) int32: see the module's docstring."""
    n_vox = int(np.prod(dims))
    free_n, hit_n = np.zeros(n_vox, np.int32), np.zeros(n_vox, np.int32)
    stamp = np.full(n_vox, -1, np.int64)
    geo = np.array([*lo_m, voxel_m, tan_half_angle], dtype=np.float64)
    t_end = carve_limits(range_m, slack_m, voxel_m)
    end = origin + range_m[:, None] * direction
    _carve(
        np.ascontiguousarray(origin, np.float64),
        np.ascontiguousarray(direction, np.float64),
        np.ascontiguousarray(t_end),
        np.ascontiguousarray(carves, np.bool_),
        np.ascontiguousarray(end),
        np.ascontiguousarray(hit, np.bool_),
        geo,
        np.asarray(dims, np.int64),
        float(t_lo_m),
        free_n,
        hit_n,
        stamp,
    )
    return free_n, hit_n


def carve_counts_reference(
    origin: F64,
    direction: F64,
    range_m: F64,
    slack_m: F64,
    carves: Bools,
    hit: Bools,
    lo_m: F64,
    voxel_m: float,
    dims: I64,
    tan_half_angle: float,
    t_lo_m: float,
) -> tuple[I32, I32]:
    """The reference: every voxel centre against every ray (numpy; small grids only)."""
    nx, ny, nz = (int(v) for v in dims)
    iz, iy, ix = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    idx = np.stack([ix.ravel(), iy.ravel(), iz.ravel()], axis=1)
    centres = np.asarray(lo_m) + (idx + 0.5) * voxel_m
    free_n, hit_n = np.zeros(nx * ny * nz, np.int32), np.zeros(nx * ny * nz, np.int32)
    t_end = carve_limits(range_m, slack_m, voxel_m)
    for r in range(len(range_m)):
        if carves[r] and t_end[r] >= t_lo_m:
            v = centres - origin[r]
            t = v @ direction[r]
            lat2 = np.sum(v * v, axis=1) - t * t
            ok = (t >= t_lo_m) & (t <= t_end[r]) & (lat2 <= (t * tan_half_angle) ** 2)
            free_n += ok.astype(np.int32)
        if hit[r]:
            cell = np.floor((origin[r] + range_m[r] * direction[r] - lo_m) / voxel_m).astype(int)
            if np.all(cell >= 0) and np.all(cell < [nx, ny, nz]):
                hit_n[cell[0] + nx * (cell[1] + ny * cell[2])] += 1
    return free_n, hit_n


# ---- points ------------------------------------------------------------------------------------
def _evidence_py(
    origin: F64,
    direction: F64,
    range_m: F64,
    slack_m: F64,
    carves: Bools,
    hit: Bools,
    pts: F64,
    eligible: Bools,
    cstart: I64,
    geo: F64,
    dims: I64,
    t_lo: float,
    contra: I32,
    support: I32,
    stamp: I64,
) -> None:
    """pts (M, 3) sorted by cell (CSR ``cstart`` over the dense grid); counts per point."""
    lo0, lo1, lo2, cell, tan_a = geo[0], geo[1], geo[2], geo[3], geo[4]
    nx, ny, nz = dims[0], dims[1], dims[2]
    step = cell
    for r in range(origin.shape[0]):
        if not (carves[r] or hit[r]):
            continue
        ox, oy, oz = origin[r, 0], origin[r, 1], origin[r, 2]
        ux, uy, uz = direction[r, 0], direction[r, 1], direction[r, 2]
        far = range_m[r] + slack_m[r]
        t = t_lo
        while t <= far + step:
            cx, cy, cz = ox + t * ux, oy + t * uy, oz + t * uz
            rad = t * tan_a + _BALL * cell
            ax, bx = _span(cx, rad, lo0, cell, nx)
            ay, by = _span(cy, rad, lo1, cell, ny)
            az, bz = _span(cz, rad, lo2, cell, nz)
            for iz in range(az, bz + 1):
                for iy in range(ay, by + 1):
                    for ix in range(ax, bx + 1):
                        k = ix + nx * (iy + ny * iz)
                        for j in range(cstart[k], cstart[k + 1]):
                            if stamp[j] == r or not eligible[j]:
                                continue
                            stamp[j] = r
                            vx, vy, vz = pts[j, 0] - ox, pts[j, 1] - oy, pts[j, 2] - oz
                            tv = vx * ux + vy * uy + vz * uz
                            d2 = vx * vx + vy * vy + vz * vz
                            if tv < t_lo or d2 - tv * tv > (tv * tan_a) ** 2:
                                continue
                            dist = math.sqrt(d2)
                            if carves[r] and dist <= range_m[r] - slack_m[r]:
                                contra[j] += 1
                            elif hit[r] and abs(dist - range_m[r]) <= slack_m[r]:
                                support[j] += 1
            t += step


_evidence = _jit(_evidence_py)


def point_cells(points_m: F64, lo_m: F64, cell_m: float, dims: I64) -> tuple[I64, I64, Bools]:
    """Sort points by cell: (order, CSR starts over the dense grid (n_cells + 1,), inside (M,)
    in the sorted order). Points outside the grid go last, in no cell."""
    cells = np.floor((points_m - lo_m) / cell_m).astype(np.int64)
    inside = np.all((cells >= 0) & (cells < dims), axis=1)
    n_cells = int(np.prod(dims))
    flat = np.where(inside, cells[:, 0] + dims[0] * (cells[:, 1] + dims[1] * cells[:, 2]), n_cells)
    order = np.argsort(flat, kind="stable")
    counts = np.bincount(flat, minlength=n_cells + 1)[:n_cells]
    cstart = np.zeros(n_cells + 1, np.int64)
    np.cumsum(counts, out=cstart[1:])
    return order, cstart, inside[order]


def point_evidence(
    origin: F64,
    direction: F64,
    range_m: F64,
    slack_m: F64,
    carves: Bools,
    hit: Bools,
    points_m: F64,
    eligible: Bools,
    lo_m: F64,
    cell_m: float,
    dims: I64,
    tan_half_angle: float,
    t_lo_m: float,
) -> tuple[I32, I32]:
    """(contra, support) per point (M,) int32, for the points with ``eligible`` (the points of
    older scans): see the module's docstring. Points outside the grid get no evidence."""
    pts = np.ascontiguousarray(points_m, np.float64).reshape(-1, 3)
    order, cstart, inside = point_cells(pts, np.asarray(lo_m), cell_m, np.asarray(dims))
    m = len(pts)
    contra, support = np.zeros(m, np.int32), np.zeros(m, np.int32)
    geo = np.array([*lo_m, cell_m, tan_half_angle], dtype=np.float64)
    _evidence(
        np.ascontiguousarray(origin, np.float64),
        np.ascontiguousarray(direction, np.float64),
        np.ascontiguousarray(range_m, np.float64),
        np.ascontiguousarray(slack_m, np.float64),
        np.ascontiguousarray(carves, np.bool_),
        np.ascontiguousarray(hit, np.bool_),
        np.ascontiguousarray(pts[order]),
        np.ascontiguousarray(np.asarray(eligible, np.bool_)[order] & inside),
        cstart,
        geo,
        np.asarray(dims, np.int64),
        float(t_lo_m),
        contra,
        support,
        np.full(m, -1, np.int64),
    )
    out_c, out_s = np.empty(m, np.int32), np.empty(m, np.int32)
    out_c[order], out_s[order] = contra, support
    return out_c, out_s


def point_evidence_reference(
    origin: F64,
    direction: F64,
    range_m: F64,
    slack_m: F64,
    carves: Bools,
    hit: Bools,
    points_m: F64,
    eligible: Bools,
    lo_m: F64,
    cell_m: float,
    dims: I64,
    tan_half_angle: float,
    t_lo_m: float,
) -> tuple[I32, I32]:
    """The reference: every point against every ray (numpy)."""
    pts = np.asarray(points_m, np.float64).reshape(-1, 3)
    cells = np.floor((pts - lo_m) / cell_m)
    ok_pt = np.asarray(eligible, bool) & np.all((cells >= 0) & (cells < dims), axis=1)
    contra, support = np.zeros(len(pts), np.int32), np.zeros(len(pts), np.int32)
    for r in range(len(range_m)):
        v = pts - origin[r]
        t = v @ direction[r]
        d2 = np.sum(v * v, axis=1)
        beam = ok_pt & (t >= t_lo_m) & (d2 - t * t <= (t * tan_half_angle) ** 2)
        dist = np.sqrt(d2)
        c = beam & carves[r] & (dist <= range_m[r] - slack_m[r])
        s = beam & ~c & hit[r] & (np.abs(dist - range_m[r]) <= slack_m[r])
        contra += c.astype(np.int32)
        support += s.astype(np.int32)
    return contra, support


def warmup() -> None:
    """Compile (or load from numba's cache) both kernels: the first scan must not pay."""
    o, u = np.zeros((1, 3)), np.array([[1.0, 0.0, 0.0]])
    r, sl, yes = np.array([0.5]), np.array([0.01]), np.ones(1, bool)
    lo, dims = np.array([-0.1, -0.1, -0.1]), np.array([4, 4, 4], np.int64)
    carve_counts(o, u, r, sl, yes, yes, lo, 0.1, dims, 0.02, 0.05)
    point_evidence(
        o, u, r, sl, yes, yes, np.array([[0.2, 0.0, 0.0]]), yes, lo, 0.1, dims, 0.02, 0.05
    )

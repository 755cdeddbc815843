"""The map's local sampling gap, measured per point from its neighbours at map build time.

A map is a sample of the surfaces: between the points the surface is closer to the arm than
the nearest point. For each point p_i, ``sampling_gap_m`` looks at its neighbours within
``max_gap_m`` in 26 direction bins (the sign pattern of the unit direction, each component
counted as 0 within ±sin 22.5° — the faces, edges and corners of a cube: bins about 45° across)
and takes, over the bins that hold any neighbour and point along the surface, the largest of
the nearest distances:

    gap_i = max over non-empty tangent bins b of  min { |p_j - p_i| : p_j in b, |p_j - p_i| <= max }

Where the neighbours within ``max_gap_m`` span a plane (principal axes), the bins are 6
sectors of 60° in that tangent plane (so a square raster's 8 neighbours always put one in
each: gap_i <= sqrt(h^2 + v^2)), and neighbours more than 45° off it are left out (the
back of a thin wall, another surface across free space: not a gap in this one). Where they
lie on a line (a lone scan row) there is no plane, and the 26 direction bins count.

On a raster with spacing h along rows and v between rows this is the diagonal neighbour's
distance sqrt(h^2 + v^2) (rows thinned to every k-th: about k v; random thinning: the local hole
size), twice the farthest any surface point between p_i and its neighbours can be from the
nearest of them (half the diagonal). Bins with no neighbour within
``max_gap_m`` are the surface's edge (or its normal) and are skipped; a point with no neighbour
at all gets ``max_gap_m``. This is an estimate for a locally smooth surface, not a bound on
what was never seen: unscanned space is not in any map.

Holes wider than ``max_gap_m`` read as the surface's edge (bounded work per point).
``sampling_gap_m`` is the numba kernel (a uniform hash of cells ``max_gap_m / 2``);
``sampling_gap_brute`` the numpy reference every pair against every pair.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from rigconsole.collision.kernels import _jit

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

_BIN_SIN = math.sin(math.radians(22.5))
_PLANE_RATIO = 0.05  # the neighbours span a plane: middle eigenvalue >= this x the largest
_OFF_PLANE_COS = math.cos(math.radians(45.0))  # farther off the plane: not a gap in it
_CELLS_PER_GAP = 2
_SECTORS = 6  # ... and on it, the neighbours compete in 60-degree sectors


def _bin_py(dx: float, dy: float, dz: float, inv_d: float) -> int:
    """The direction bin 0..26 (13 = no direction) of the offset (dx, dy, dz)."""
    b = 0
    for v in (dx * inv_d, dy * inv_d, dz * inv_d):
        b = 3 * b + (0 if v < -_BIN_SIN else (2 if v > _BIN_SIN else 1))
    return b


def _gaps_py(pts: F64, max_gap: float, out: F64) -> None:
    n = pts.shape[0]
    if n == 0:
        return
    lo = np.empty(3)
    for k in range(3):
        lo[k] = pts[0, k]
        for i in range(n):
            lo[k] = min(lo[k], pts[i, k])
    inv = _CELLS_PER_GAP / max_gap  # cells of max_gap / 2, searched 2 deep
    cell = np.empty((n, 3), np.int64)
    dims = np.zeros(3, np.int64)
    for i in range(n):
        for k in range(3):
            cell[i, k] = np.int64(math.floor((pts[i, k] - lo[k]) * inv))
            dims[k] = max(dims[k], cell[i, k] + 1)
    # hash the cells (a dense table could be huge for a sparse, wide map): sort by cell key
    key = np.empty(n, np.int64)
    for i in range(n):
        key[i] = cell[i, 0] + dims[0] * (cell[i, 1] + dims[1] * cell[i, 2])
    order = np.argsort(key)
    skey = key[order]
    near = np.empty(27)
    m2 = max_gap * max_gap
    mom = np.empty(10)  # count, sums of x, y, z, sums of xx, xy, xz, yy, yz, zz (offsets)
    for i in range(n):
        for b in range(27):
            near[b] = math.inf
        for a in range(10):
            mom[a] = 0.0
        _moments(mom, 0.0, 0.0, 0.0)  # p_i itself
        ix, iy, iz = cell[i, 0], cell[i, 1], cell[i, 2]
        for cz in range(max(iz - _CELLS_PER_GAP, 0), min(iz + _CELLS_PER_GAP + 1, dims[2])):
            for cy in range(max(iy - _CELLS_PER_GAP, 0), min(iy + _CELLS_PER_GAP + 1, dims[1])):
                for cx in range(max(ix - _CELLS_PER_GAP, 0), min(ix + _CELLS_PER_GAP + 1, dims[0])):
                    c = cx + dims[0] * (cy + dims[1] * cz)
                    s = np.searchsorted(skey, c)
                    while s < n and skey[s] == c:
                        j = order[s]
                        s += 1
                        dx, dy = pts[j, 0] - pts[i, 0], pts[j, 1] - pts[i, 1]
                        dz = pts[j, 2] - pts[i, 2]
                        d2 = dx * dx + dy * dy + dz * dz
                        if d2 > m2 or d2 <= 0.0:
                            continue
                        _moments(mom, dx, dy, dz)
        t, plane = _frame(mom)
        for cz in range(max(iz - _CELLS_PER_GAP, 0), min(iz + _CELLS_PER_GAP + 1, dims[2])):
            for cy in range(max(iy - _CELLS_PER_GAP, 0), min(iy + _CELLS_PER_GAP + 1, dims[1])):
                for cx in range(max(ix - _CELLS_PER_GAP, 0), min(ix + _CELLS_PER_GAP + 1, dims[0])):
                    c = cx + dims[0] * (cy + dims[1] * cz)
                    s = np.searchsorted(skey, c)
                    while s < n and skey[s] == c:
                        j = order[s]
                        s += 1
                        dx, dy = pts[j, 0] - pts[i, 0], pts[j, 1] - pts[i, 1]
                        dz = pts[j, 2] - pts[i, 2]
                        d2 = dx * dx + dy * dy + dz * dz
                        if d2 > m2 or d2 <= 0.0:
                            continue
                        d = math.sqrt(d2)
                        if not plane:
                            b = _bin(dx, dy, dz, 1.0 / d)
                        elif abs(dx * t[0, 0] + dy * t[1, 0] + dz * t[2, 0]) > _OFF_PLANE_COS * d:
                            continue
                        else:
                            b = _sector(dx * t[0, 1] + dy * t[1, 1] + dz * t[2, 1],
                                        dx * t[0, 2] + dy * t[1, 2] + dz * t[2, 2])  # fmt: skip
                        near[b] = min(near[b], d)
        gap = 0.0
        for b in range(27):
            if near[b] < math.inf:
                gap = max(gap, near[b])
        out[i] = gap if gap > 0.0 else max_gap


def _moments_py(mom: F64, x: float, y: float, z: float) -> None:
    mom[0] += 1.0
    mom[1] += x
    mom[2] += y
    mom[3] += z
    mom[4] += x * x
    mom[5] += x * y
    mom[6] += x * z
    mom[7] += y * y
    mom[8] += y * z
    mom[9] += z * z


def _frame_py(mom: F64) -> tuple[F64, bool]:
    """The principal axes (columns, least first: the normal, then the tangent plane's) of p_i
    and its neighbours within max_gap, and whether they span a plane (the middle eigenvalue at
    least ``_PLANE_RATIO`` of the largest)."""
    m = mom[0]
    mx, my, mz = mom[1] / m, mom[2] / m, mom[3] / m
    cov = np.empty((3, 3))
    cov[0, 0] = mom[4] / m - mx * mx
    cov[0, 1] = cov[1, 0] = mom[5] / m - mx * my
    cov[0, 2] = cov[2, 0] = mom[6] / m - mx * mz
    cov[1, 1] = mom[7] / m - my * my
    cov[1, 2] = cov[2, 1] = mom[8] / m - my * mz
    cov[2, 2] = mom[9] / m - mz * mz
    w, v = np.linalg.eigh(cov)
    return v, m >= 4 and w[2] > 0.0 and w[1] >= _PLANE_RATIO * w[2]


def _sector_py(u: float, v: float) -> int:
    """Which of ``_SECTORS`` equal angular sectors of the tangent plane (u, v) points into."""
    a = math.atan2(v, u) + math.pi
    return min(int(a / (2.0 * math.pi) * _SECTORS), _SECTORS - 1)


_bin = _jit(_bin_py)
_moments = _jit(_moments_py)
_frame = _jit(_frame_py)
_sector = _jit(_sector_py)
_gaps = _jit(_gaps_py)


def sampling_gap_m(points_m: F64, max_gap_m: float) -> F64:
    """(N, 3) -> (N,) each point's local sampling gap (module docstring), metres."""
    pts = np.ascontiguousarray(points_m, dtype=np.float64).reshape(-1, 3)
    if not max_gap_m > 0:
        raise ValueError("max_gap_m must be positive")
    out = np.empty(len(pts))
    _gaps(pts, float(max_gap_m), out)
    return out


def sampling_gap_brute(points_m: F64, max_gap_m: float) -> F64:
    """The reference: every point against every point (numpy, O(N^2))."""
    pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
    out = np.empty(len(pts))
    for i in range(len(pts)):
        off = pts - pts[i]
        d = np.linalg.norm(off, axis=1)
        keep = (d > 0) & (d <= max_gap_m)
        if not np.any(keep):
            out[i] = max_gap_m
            continue
        u = off[keep] / d[keep, None]
        nb = np.vstack([np.zeros(3), off[keep]])
        if len(nb) >= 4:
            c = nb - nb.mean(axis=0)
            w, v = np.linalg.eigh(c.T @ c / len(nb))
            plane = bool(w[2] > 0.0 and w[1] >= _PLANE_RATIO * w[2])
        else:
            plane = False
        dk = d[keep]
        if plane:
            along = np.abs(u @ v[:, 0]) <= _OFF_PLANE_COS
            u, dk = u[along], dk[along]
            ang = np.arctan2(u @ v[:, 2], u @ v[:, 1]) + np.pi
            bins = np.minimum((ang / (2 * np.pi) * _SECTORS).astype(np.int64), _SECTORS - 1)
        else:
            comp = np.where(u < -_BIN_SIN, 0, np.where(u > _BIN_SIN, 2, 1))
            bins = comp[:, 0] * 9 + comp[:, 1] * 3 + comp[:, 2]
        if len(dk) == 0:
            out[i] = max_gap_m
            continue
        nearest = np.full(27, np.inf)
        np.minimum.at(nearest, bins, dk)
        out[i] = float(np.max(nearest[np.isfinite(nearest)]))
    return out

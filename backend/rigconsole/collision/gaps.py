"""The map's local sampling gap, measured per point from its neighbours at map build time.

A map is a sample of the surfaces: between the points the surface is closer to the arm than
the nearest point. For each point p_i, ``sampling_gap_m`` looks at its neighbours within
``max_gap_m`` in 26 direction bins (the sign pattern of the unit direction, each component
counted as 0 within ±sin 22.5° — the faces, edges and corners of a cube: bins about 45° across)
and takes, over the bins that hold any neighbour, the largest of the nearest distances:

    gap_i = max over non-empty bins b of  min { |p_j - p_i| : p_j in bin b, |p_j - p_i| <= max }

On a raster with spacing h along rows and v between rows this is the diagonal neighbour's
distance sqrt(h^2 + v^2) (rows thinned to every k-th: about k v; random thinning: the local hole
size), twice the farthest any surface point between p_i and its neighbours can be from the
nearest of them (half the diagonal). Bins with no neighbour within
``max_gap_m`` are the surface's edge (or its normal) and are skipped; a point with no neighbour
at all gets ``max_gap_m``. This is an estimate for a locally smooth surface, not a bound on
what was never seen: unscanned space is not in any map.

``sampling_gap_m`` is the numba kernel (a uniform hash of cell ``max_gap_m``);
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
    inv = 1.0 / max_gap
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
    for i in range(n):
        for b in range(27):
            near[b] = math.inf
        ix, iy, iz = cell[i, 0], cell[i, 1], cell[i, 2]
        for cz in range(max(iz - 1, 0), min(iz + 2, dims[2])):
            for cy in range(max(iy - 1, 0), min(iy + 2, dims[1])):
                for cx in range(max(ix - 1, 0), min(ix + 2, dims[0])):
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
                        b = _bin(dx, dy, dz, 1.0 / d)
                        near[b] = min(near[b], d)
        gap = 0.0
        for b in range(27):
            if near[b] < math.inf:
                gap = max(gap, near[b])
        out[i] = gap if gap > 0.0 else max_gap


_bin = _jit(_bin_py)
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
        comp = np.where(u < -_BIN_SIN, 0, np.where(u > _BIN_SIN, 2, 1))
        bins = comp[:, 0] * 9 + comp[:, 1] * 3 + comp[:, 2]
        nearest = np.full(27, np.inf)
        np.minimum.at(nearest, bins, d[keep])
        out[i] = float(np.max(nearest[np.isfinite(nearest)]))
    return out

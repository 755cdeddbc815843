"""Building the voxel grid (numba): points sorted by coarse and fine cell, CSR tables,
bounding spheres grown by the points' inflations (see kernels.py and clearance.py)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from rigconsole.collision.clearance import _MAX_CELLS, _MAX_FINE_PER_CELL, VoxelGrid
from rigconsole.collision.kernels import _F_HEADER, _HEADER, _cell, _jit

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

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


def _inflate_py(fnodes: F64, inodes: I64, infl: F64) -> float:
    """Grow every cell's bounding sphere by the largest inflation of its points (infl in cell
    order); returns the largest inflation (see kernels.py)."""
    kc, cfs, fps, fsph = inodes[1], inodes[7], inodes[8], inodes[9]
    top = 0.0
    for node in range(kc):
        node_top = 0.0
        for f in range(inodes[cfs + node], inodes[cfs + node + 1]):
            f_top = 0.0
            for p in range(inodes[fps + f], inodes[fps + f + 1]):
                f_top = max(f_top, infl[p])
            fnodes[fsph + 4 * f + 3] += f_top
            node_top = max(node_top, f_top)
        fnodes[_F_HEADER + 4 * node + 3] += node_top
        top = max(top, node_top)
    return top


_inflate = _jit(_inflate_py)
_bounds = _jit(_bounds_py)
_sphere = _jit(_sphere_py)
_coarse_order = _jit(_coarse_order_py)
_build = _jit(_build_py)


def build_grid(points_m: F64, *, cell_m: float, inflation_m: F64 | None = None) -> VoxelGrid:
    """Voxel grid of a cloud (N, 3) with coarse cells of edge ``cell_m`` (doubled while the
    dense cell table would exceed 4 M cells, which only a cloud kilometres across needs).
    ``inflation_m`` (N,): each point's inflation u_i >= 0 (kernels.py); zeros if None."""
    pts = np.ascontiguousarray(points_m, dtype=np.float64).reshape(-1, 3)
    if not cell_m > 0:
        raise ValueError("cell_m must be positive")
    infl = np.zeros(len(pts)) if inflation_m is None else np.asarray(inflation_m, np.float64)
    if infl.shape != (len(pts),) or not np.all(np.isfinite(infl)) or np.any(infl < 0):
        raise ValueError("inflation_m must be (N,) finite and >= 0")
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
    infl_sorted = np.ascontiguousarray(infl[order])
    fnodes[5] = _inflate(fnodes, inodes, infl_sorted) if len(pts) else 0.0
    packed = np.ascontiguousarray(np.column_stack([sorted_m, infl_sorted]))
    return VoxelGrid(packed, order, fnodes, inodes)

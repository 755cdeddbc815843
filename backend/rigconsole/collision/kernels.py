"""The voxel grid's query kernels (numba), used by :class:`clearance.VoxelGrid` and the
planner's whole-edge kernel. Every map point may carry an inflation ``u_i`` (metres, the map's
local uncertainty: see control/guard.py): its clearance to a capsule is then
``|p_i - axis| - radius - u_i``, as if the point were a sphere of radius ``u_i``. The bounding
spheres of the cells are inflated by the largest ``u_i`` inside them at build time, and the
cell walk is padded by the map's largest ``u_i`` (``fnodes[5]``), so every pruning bound stays
a true lower bound and the answers stay exact (``clearance.clearance_brute`` is the reference).
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
Bools = NDArray[np.bool_]

_jit: Any = numba.njit(cache=True, nogil=True, error_model="numpy")
# The query kernels allocate nothing (the caller passes output and scratch arrays) and are
# compiled without numba's reference counting (NRT, the `_nrt` flag): its atomic counts on every
# array passed to a helper cost ~120 ns per capsule, 1.5 us -> 0.45 us for 9 capsules.
_NO_NRT: dict[str, Any] = {"cache": True, "nogil": True, "error_model": "numpy", "_nrt": False}
_kernel: Any = numba.njit(**_NO_NRT)
_inline: Any = numba.njit(**_NO_NRT, inline="always")
_DEGENERATE_M2 = 1e-24  # same threshold as capsules.point_segment_distance
_NO_FLOOR = -math.inf
_FLOOR = -2  # the kernels' code for "the closest thing is the floor" (points are >= 0)


# ---- kernels (numba) -------------------------------------------------------------------------
# The grid travels as three flat arrays (each argument costs ~60 ns on a call from Python):
#   pts (N, 4), in cell order: x, y, z and the point's inflation u (metres);
#   fnodes: origin x, y, z, cell_m, 1 / cell_m, max u, 0, 0 | coarse spheres (Kc x 4) | fine
#     spheres (Kf x 4), where a sphere is centre x, y, z and radius (grown by its largest u);
#   inodes: the header below | lookup (nx ny nz: coarse node or -1) | coarse -> first fine node
#     (Kc + 1) | fine -> first point (Kf + 1).
_H_N, _H_KC, _H_KF, _H_NX, _H_NY, _H_NZ, _H_K, _H_CFS, _H_FPS, _H_FSPH = range(10)
_HEADER = 10
_F_HEADER = 8


Seg = tuple[float, float, float, float, float, float, float]  # a, b - a, 1 / |b - a|^2


def _seg_py(ax: float, ay: float, az: float, bx: float, by: float, bz: float) -> Seg:
    dx, dy, dz = bx - ax, by - ay, bz - az
    dd = dx * dx + dy * dy + dz * dz
    return ax, ay, az, dx, dy, dz, (1.0 / dd if dd > _DEGENERATE_M2 else 0.0)


def _seg_d2_py(px: float, py: float, pz: float, seg: Seg) -> float:
    """Squared distance from point p to the segment a + t d, t in [0, 1]."""
    ax, ay, az, dx, dy, dz, inv_dd = seg
    wx, wy, wz = px - ax, py - ay, pz - az
    t = min(max((wx * dx + wy * dy + wz * dz) * inv_dd, 0.0), 1.0)
    ex, ey, ez = wx - t * dx, wy - t * dy, wz - t * dz
    return ex * ex + ey * ey + ez * ez


def _cell_py(x: float, origin: float, inv_cell_m: float, n: int) -> int:
    """Cell index of coordinate x, clamped to the grid (monotonic in x)."""
    f = math.floor((x - origin) * inv_cell_m)
    return 0 if f < 0 else (n - 1 if f > n - 1 else int(f))


def _cell_span_py(
    a: float, d: float, pad: float, origin: float, inv_cell: float, n: int
) -> tuple[int, int]:
    """First and last cell the coordinate range a..a + d, grown by pad, touches (first > last
    when the range misses the grid)."""
    lo, hi = min(a, a + d) - pad, max(a, a + d) + pad
    if hi < origin or (lo - origin) * inv_cell > n:
        return 0, -1
    return _cell(lo, origin, inv_cell, n), _cell(hi, origin, inv_cell, n)


def _gather_py(fn: F64, ino: I64, seg: Seg, lim: float, scratch: F64) -> int:
    """Coarse cells that may hold a point within lim of the segment, into scratch (lower bounds
    at [0, n), nodes at [Kc, Kc + n)); returns n.

    Walks the segment's box grown by lim; a cell counts if its bounding sphere comes within lim.
    (Clipping each row to the segment's reach visited fewer cells but cost 5x more in a probe.)
    """
    kc, nx, ny, nz = ino[_H_KC], ino[_H_NX], ino[_H_NY], ino[_H_NZ]
    pad = (lim + fn[5]) * (1.0 + 1e-9) + 1e-9  # rounding in the cell arithmetic; max u
    ax, ay, az, dx, dy, dz, _ = seg
    x0, x1 = _cell_span(ax, dx, pad, fn[0], fn[4], nx)
    y0, y1 = _cell_span(ay, dy, pad, fn[1], fn[4], ny)
    z0, z1 = _cell_span(az, dz, pad, fn[2], fn[4], nz)
    n = 0
    for iz in range(z0, z1 + 1):
        for iy in range(y0, y1 + 1):
            row = _HEADER + nx * (iy + ny * iz)
            for ix in range(x0, x1 + 1):
                node = ino[row + ix]
                if node >= 0:
                    o = _F_HEADER + 4 * node
                    d2 = _seg_d2(fn[o], fn[o + 1], fn[o + 2], seg)
                    if d2 < (lim + fn[o + 3]) * (lim + fn[o + 3]):
                        scratch[n], scratch[kc + n] = math.sqrt(d2) - fn[o + 3], node
                        n += 1
    return n


def _sort_candidates_py(lb: F64, node: F64, n: int) -> None:
    """Sort the first n candidates by lower bound, in place (Shell sort, gaps 1, 4, 13, ...)."""
    gap = 1
    while gap < n // 3:
        gap = 3 * gap + 1
    while gap > 0:
        for i in range(gap, n):
            key_lb, key_node, j = lb[i], node[i], i
            while j >= gap and lb[j - gap] > key_lb:
                lb[j], node[j] = lb[j - gap], node[j - gap]
                j -= gap
            lb[j], node[j] = key_lb, key_node
        gap //= 3


def _search_py(
    pts: F64, fn: F64, ino: I64, seg: Seg, r: float, best_c: float, scratch: F64
) -> tuple[float, int]:
    """Smallest clearance below best_c of capsule (seg, r): (clearance, point) or (best_c, -1).

    Coarse cells nearest first (stop at the first that cannot improve); inside a cell the
    nearest fine cell first, then the others that can still improve.
    """
    lim = best_c + r  # a point improves on best_c only if its axis distance - u is below lim
    if not lim + fn[5] > 0.0:
        return best_c, -1
    kc, cfs, fps, fsph = ino[_H_KC], ino[_H_CFS], ino[_H_FPS], ino[_H_FSPH]
    n = _gather(fn, ino, seg, lim, scratch)
    _sort_candidates(scratch[:kc], scratch[kc : 2 * kc], n)
    fine_d2 = scratch[2 * kc :]
    best_p = -1
    for q in range(n):
        if scratch[q] >= lim:
            break
        node = int(scratch[kc + q])
        f0, f1 = ino[cfs + node], ino[cfs + node + 1]
        first = f0
        for f in range(f0, f1):
            fine_d2[f - f0] = _seg_d2(
                fn[fsph + 4 * f], fn[fsph + 4 * f + 1], fn[fsph + 4 * f + 2], seg
            )
            first = f if fine_d2[f - f0] < fine_d2[first - f0] else first
        for j in range(f0 - 1, f1):
            f = first if j < f0 else j  # the nearest fine cell, then the rest
            rf = lim + fn[fsph + 4 * f + 3]
            if (j >= f0 and f == first) or fine_d2[f - f0] >= rf * rf:
                continue
            for p in range(ino[fps + f], ino[fps + f + 1]):
                u = pts[p, 3]
                d2 = _seg_d2(pts[p, 0], pts[p, 1], pts[p, 2], seg)
                if d2 < ((lim + u) * (1.0 + 1e-12)) ** 2 and math.sqrt(d2) - r - u < best_c:
                    best_c, best_p = math.sqrt(d2) - r - u, p
                    lim = best_c + r
    return best_c, best_p


def _clearance_py(
    pts: F64,
    fn: F64,
    ino: I64,
    p0: F64,
    p1: F64,
    radius: F64,
    mask: Bools,
    out: F64,
    scratch: F64,
    horizon: float,
    floor_z: float,
) -> tuple[float, int, int]:
    """Kernels (a) and (b): per-capsule clearance into out[:C], the closest point into
    out[C:C+3]; returns (minimum, capsule, kind: point index, _FLOOR or -1).

    horizon = inf is kernel (b): search rings of doubling radius until one holds a point (a
    ring of radius R finds every point with clearance below R, so its best is the minimum).
    """
    n_caps = radius.shape[0]
    best_c, best_cap, best_kind = math.inf, -1, -1
    for c in range(n_caps):
        out[c] = math.inf
        if not mask[c]:
            continue
        seg, r = _seg(p0[c, 0], p0[c, 1], p0[c, 2], p1[c, 0], p1[c, 1], p1[c, 2]), radius[c]
        if not math.isfinite(seg[0] + seg[1] + seg[2] + seg[3] + seg[4] + seg[5]):
            out[c] = math.nan
            return math.nan, c, -1
        start, kind = horizon, -1
        floor_c = min(p0[c, 2], p1[c, 2]) - r - floor_z  # +inf without a floor (-inf)
        if floor_c < start:
            start, kind = floor_c, _FLOOR
        ring = fn[3] if math.isinf(horizon) else start
        cc, p = start, -1
        for _ in range(200):  # rings only for (b); only non-finite input could exhaust them
            bound = min(ring, start)
            cc, p = _search(pts, fn, ino, seg, r, bound, scratch)
            if p >= 0 or bound >= start or ino[_H_N] == 0:
                break
            ring *= 2.0
        out[c] = cc if p >= 0 else start
        kind = p if p >= 0 else kind
        if kind != -1 and out[c] < best_c:
            best_c, best_cap, best_kind = out[c], c, kind
    if best_kind >= 0:
        for k in range(3):
            out[n_caps + k] = pts[best_kind, k]
    elif best_kind == _FLOOR:
        low = p0[best_cap] if p0[best_cap, 2] <= p1[best_cap, 2] else p1[best_cap]
        out[n_caps], out[n_caps + 1], out[n_caps + 2] = low[0], low[1], floor_z
    return best_c, best_cap, best_kind


def _any_within_py(
    pts: F64, fn: F64, ino: I64, seg: Seg, r: float, margin: float, scratch: F64
) -> bool:
    """True if some point has clearance <= margin to capsule (seg, r); exits at the first."""
    lim = margin + r
    if lim + fn[5] < 0.0:
        return False
    kc, cfs, fps, fsph = ino[_H_KC], ino[_H_CFS], ino[_H_FPS], ino[_H_FSPH]
    for q in range(_gather(fn, ino, seg, lim, scratch)):
        node = int(scratch[kc + q])
        for f in range(ino[cfs + node], ino[cfs + node + 1]):
            o = fsph + 4 * f
            rf = lim + fn[o + 3]
            if _seg_d2(fn[o], fn[o + 1], fn[o + 2], seg) > rf * rf:
                continue
            for p in range(ino[fps + f], ino[fps + f + 1]):
                u = pts[p, 3]
                d2 = _seg_d2(pts[p, 0], pts[p, 1], pts[p, 2], seg)
                if d2 <= ((lim + u) * (1.0 + 1e-12)) ** 2 and math.sqrt(d2) - r - u <= margin:
                    return True
    return False


def _clear_batch_py(
    pts: F64,
    fn: F64,
    ino: I64,
    p0: F64,
    p1: F64,
    radius: F64,
    mask: Bools,
    out: Bools,
    scratch: F64,
    margin: float,
    floor_z: float,
) -> None:
    """Kernel (c): out[i] = True if every capsule's clearance exceeds margin in configuration i."""
    for i in range(p0.shape[0]):
        out[i] = True
        for c in range(radius.shape[0]):
            if not mask[c]:
                continue
            a, b, r = p0[i, c], p1[i, c], radius[c]
            seg = _seg(a[0], a[1], a[2], b[0], b[1], b[2])
            if (
                not math.isfinite(seg[0] + seg[1] + seg[2] + seg[3] + seg[4] + seg[5])
                or min(a[2], b[2]) - r - floor_z <= margin
                or _any_within(pts, fn, ino, seg, r, margin, scratch)
            ):
                out[i] = False
                break


_seg = _jit(_seg_py)
_seg_d2 = _jit(_seg_d2_py)
_cell = _jit(_cell_py)
_cell_span = _jit(_cell_span_py)
_gather = _inline(_gather_py)
_sort_candidates = _inline(_sort_candidates_py)
_search = _inline(_search_py)
_clearance = _kernel(_clearance_py)
_any_within = _inline(_any_within_py)
_clear_batch = _kernel(_clear_batch_py)
# the public seam other packages call (the planner's compiled edge check, planning/kernels.py)
clear_batch_kernel = _clear_batch

"""Compiled self-clearance for many configurations at once (the guard's swept check).

The same five-candidate exact segment distance as :func:`capsules.segment_segment_distance`
(the numpy reference, which the tests compare against): the unconstrained critical point when
it is unique and inside the unit square, else the four end-point-to-segment distances.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

_jit: Any = numba.njit(cache=True, nogil=True, error_model="numpy")
_DEGENERATE_M2 = 1e-24


@_jit
def _point_segment(px, py, pz, ax, ay, az, bx, by, bz):  # type: ignore[no-untyped-def]
    dx, dy, dz = bx - ax, by - ay, bz - az
    dd = dx * dx + dy * dy + dz * dz
    wx, wy, wz = px - ax, py - ay, pz - az
    t = 0.0
    if dd > _DEGENERATE_M2:
        t = min(1.0, max(0.0, (wx * dx + wy * dy + wz * dz) / dd))
    ex, ey, ez = wx - t * dx, wy - t * dy, wz - t * dz
    return math.sqrt(ex * ex + ey * ey + ez * ez)


@_jit
def _segment_segment(a0, a1, b0, b1):  # type: ignore[no-untyped-def]
    best = min(
        _point_segment(a0[0], a0[1], a0[2], b0[0], b0[1], b0[2], b1[0], b1[1], b1[2]),
        _point_segment(a1[0], a1[1], a1[2], b0[0], b0[1], b0[2], b1[0], b1[1], b1[2]),
        _point_segment(b0[0], b0[1], b0[2], a0[0], a0[1], a0[2], a1[0], a1[1], a1[2]),
        _point_segment(b1[0], b1[1], b1[2], a0[0], a0[1], a0[2], a1[0], a1[1], a1[2]),
    )
    d1 = a1 - a0
    d2 = b1 - b0
    r = a0 - b0
    a = d1[0] * d1[0] + d1[1] * d1[1] + d1[2] * d1[2]
    e = d2[0] * d2[0] + d2[1] * d2[1] + d2[2] * d2[2]
    b = d1[0] * d2[0] + d1[1] * d2[1] + d1[2] * d2[2]
    c = d1[0] * r[0] + d1[1] * r[1] + d1[2] * r[2]
    f = d2[0] * r[0] + d2[1] * r[1] + d2[2] * r[2]
    det = a * e - b * b
    if det > 1e-12 * max(a * e, _DEGENERATE_M2):
        u = (b * f - c * e) / det
        v = (a * f - b * c) / det
        if 0.0 < u < 1.0 and 0.0 < v < 1.0:
            gx = r[0] + u * d1[0] - v * d2[0]
            gy = r[1] + u * d1[1] - v * d2[1]
            gz = r[2] + u * d1[2] - v * d2[2]
            best = min(best, math.sqrt(gx * gx + gy * gy + gz * gz))
    return best


@_jit
def _self_clearance(p0, p1, radius, pairs, out_c, out_k):  # type: ignore[no-untyped-def]
    for s in range(p0.shape[0]):
        best = np.inf
        arg = -1
        for k in range(pairs.shape[0]):
            i, j = pairs[k, 0], pairs[k, 1]
            c = _segment_segment(p0[s, i], p1[s, i], p0[s, j], p1[s, j]) - radius[i] - radius[j]
            if c < best:
                best, arg = c, k
        out_c[s] = best
        out_k[s] = arg


def self_clearance_batch(p0_m: F64, p1_m: F64, radius_m: F64, pairs: I64) -> tuple[F64, I64]:
    """(S, C, 3) segments -> (clearance_m (S,), pair index (S,)) over the capsule pairs (P, 2);
    +inf and -1 without pairs."""
    p0 = np.ascontiguousarray(p0_m, dtype=np.float64)
    p1 = np.ascontiguousarray(p1_m, dtype=np.float64)
    n = p0.shape[0]
    out_c = np.full(n, np.inf)
    out_k = np.full(n, -1, dtype=np.int64)
    if len(pairs):
        _self_clearance(p0, p1, np.ascontiguousarray(radius_m, dtype=np.float64),
                        np.ascontiguousarray(pairs, dtype=np.int64), out_c, out_k)  # fmt: skip
    return out_c, out_k

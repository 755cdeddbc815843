"""Compiled exact segment-segment distance and self-clearance for many configurations at once
(the guard's swept check; the planner's fused edge kernel calls the same ``seg_seg``).

The numpy reference is :func:`capsules.segment_segment_distance`; the tests compare both.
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


def seg_seg_py(
    px: float,
    py: float,
    pz: float,
    qx: float,
    qy: float,
    qz: float,
    rx: float,
    ry: float,
    rz: float,
    sx: float,
    sy: float,
    sz: float,
) -> float:
    """Distance between segments p..q and r..s (Ericson, Real-Time Collision Detection 5.1.9)."""
    d1x, d1y, d1z = qx - px, qy - py, qz - pz
    d2x, d2y, d2z = sx - rx, sy - ry, sz - rz
    wx, wy, wz = px - rx, py - ry, pz - rz
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * wx + d2y * wy + d2z * wz
    if a <= _DEGENERATE_M2 and e <= _DEGENERATE_M2:
        s, t = 0.0, 0.0
    elif a <= _DEGENERATE_M2:
        s, t = 0.0, min(max(f / e, 0.0), 1.0)
    else:
        c = d1x * wx + d1y * wy + d1z * wz
        if e <= _DEGENERATE_M2:
            s, t = min(max(-c / a, 0.0), 1.0), 0.0
        else:
            b = d1x * d2x + d1y * d2y + d1z * d2z
            den = a * e - b * b
            s = min(max((b * f - c * e) / den, 0.0), 1.0) if den > 1e-18 else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t, s = 0.0, min(max(-c / a, 0.0), 1.0)
            elif t > 1.0:
                t, s = 1.0, min(max((b - c) / a, 0.0), 1.0)
    ex = wx + d1x * s - d2x * t
    ey = wy + d1y * s - d2y * t
    ez = wz + d1z * s - d2z * t
    return math.sqrt(ex * ex + ey * ey + ez * ez)


seg_seg = _jit(seg_seg_py)


@_jit
def _self_clearance(p0, p1, radius, pairs, out_c, out_k):  # type: ignore[no-untyped-def]
    for s in range(p0.shape[0]):
        best = np.inf
        arg = -1
        for k in range(pairs.shape[0]):
            i, j = pairs[k, 0], pairs[k, 1]
            a0, a1, b0, b1 = p0[s, i], p1[s, i], p0[s, j], p1[s, j]
            d = seg_seg(
                a0[0], a0[1], a0[2], a1[0], a1[1], a1[2], b0[0], b0[1], b0[2], b1[0], b1[1], b1[2]
            )
            c = d - radius[i] - radius[j]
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

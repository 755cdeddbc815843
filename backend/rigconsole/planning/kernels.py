"""Compiled helpers for the planner: capsule segments for a batch of configurations (forward
kinematics on the DH chain) and the self-collision test, both in numba.

The numpy versions (:meth:`CapsuleModel.segments`, :meth:`CapsuleModel.self_clearance`) are the
reference the tests compare these against; they cost ~150 us and ~300 us for 40
configurations, which would dominate a plan that should take a few milliseconds.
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
_DEGENERATE_M2 = 1e-24


def _segments_py(
    q: F64, a: F64, alpha: F64, d: F64, link: I64, p0l: F64, p1l: F64, p0: F64, p1: F64
) -> None:
    """q (B, 5) -> capsule axis ends p0, p1 (B, C, 3) in the base frame (written in place).

    A_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i); frame 0 is the base, frame i after joint i.
    """
    n_caps = link.shape[0]
    frames = np.empty((6, 3, 4))
    for b in range(q.shape[0]):
        for r in range(3):
            for c in range(4):
                frames[0, r, c] = 1.0 if r == c else 0.0
        for i in range(5):
            ct, st = math.cos(q[b, i]), math.sin(q[b, i])
            ca, sa = math.cos(alpha[i]), math.sin(alpha[i])
            # the DH matrix's rows (rotation | translation)
            m00, m01, m02, m03 = ct, -st * ca, st * sa, a[i] * ct
            m10, m11, m12, m13 = st, ct * ca, -ct * sa, a[i] * st
            m20, m21, m22, m23 = 0.0, sa, ca, d[i]
            for r in range(3):
                x, y, z, t = frames[i, r, 0], frames[i, r, 1], frames[i, r, 2], frames[i, r, 3]
                frames[i + 1, r, 0] = x * m00 + y * m10 + z * m20
                frames[i + 1, r, 1] = x * m01 + y * m11 + z * m21
                frames[i + 1, r, 2] = x * m02 + y * m12 + z * m22
                frames[i + 1, r, 3] = x * m03 + y * m13 + z * m23 + t
        for c in range(n_caps):
            k = link[c]
            for r in range(3):
                p0[b, c, r] = (
                    frames[k, r, 0] * p0l[c, 0]
                    + frames[k, r, 1] * p0l[c, 1]
                    + frames[k, r, 2] * p0l[c, 2]
                    + frames[k, r, 3]
                )
                p1[b, c, r] = (
                    frames[k, r, 0] * p1l[c, 0]
                    + frames[k, r, 1] * p1l[c, 1]
                    + frames[k, r, 2] * p1l[c, 2]
                    + frames[k, r, 3]
                )


def _seg_seg_py(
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


def _self_clearance_py(p0: F64, p1: F64, radius: F64, pairs: I64, out: F64) -> None:
    """Minimum self clearance over ``pairs`` per configuration: (B, C, 3) x2 -> out (B,)."""
    for b in range(p0.shape[0]):
        best = math.inf
        for k in range(pairs.shape[0]):
            i, j = pairs[k, 0], pairs[k, 1]
            dist = _seg_seg(
                p0[b, i, 0],
                p0[b, i, 1],
                p0[b, i, 2],
                p1[b, i, 0],
                p1[b, i, 1],
                p1[b, i, 2],
                p0[b, j, 0],
                p0[b, j, 1],
                p0[b, j, 2],
                p1[b, j, 0],
                p1[b, j, 1],
                p1[b, j, 2],
            )
            best = min(best, dist - radius[i] - radius[j])
        out[b] = best


def _self_clear_py(p0: F64, p1: F64, radius: F64, pairs: I64, margin: float, out: Bools) -> None:
    """out[b] = every pair's clearance exceeds margin (exits at the first that does not)."""
    for b in range(p0.shape[0]):
        ok = True
        for k in range(pairs.shape[0]):
            i, j = pairs[k, 0], pairs[k, 1]
            dist = _seg_seg(
                p0[b, i, 0],
                p0[b, i, 1],
                p0[b, i, 2],
                p1[b, i, 0],
                p1[b, i, 1],
                p1[b, i, 2],
                p0[b, j, 0],
                p0[b, j, 1],
                p0[b, j, 2],
                p1[b, j, 0],
                p1[b, j, 1],
                p1[b, j, 2],
            )
            if not dist - radius[i] - radius[j] > margin:
                ok = False
                break
        out[b] = ok


_seg_seg = _jit(_seg_seg_py)
segments_kernel = _jit(_segments_py)
self_clearance_kernel = _jit(_self_clearance_py)
self_clear_kernel = _jit(_self_clear_py)

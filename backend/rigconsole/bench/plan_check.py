"""Brute-force clearance of a whole path, compiled: every checked state of the path against
every map point near its capsules (no spatial structure, no pruning bound beyond a box test),
and the floor. The bench's and the tests' check of every returned plan; the numpy
``collision.clearance_brute`` is its reference (tests/unit/test_planning_compiled.py).
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from rigconsole.planning.checker import StateChecker
from rigconsole.planning.planner import dense_states

F64 = NDArray[np.float64]
Bools = NDArray[np.bool_]
CROP_PAD_M = 0.15  # a point outside a state's capsule-ends box grown by this is not near

_jit: Any = numba.njit(cache=True, nogil=True, error_model="numpy")


def _min_clearance_py(
    pts: F64, p0: F64, p1: F64, radius: F64, mask: Bools, floor_z: float, pad: float
) -> float:
    """min over states s, capsules c (mask) and points p of |p - segment| - radius, and of
    the floor's clearance; points outside a state's ends box + pad count as pad - radius."""
    best = math.inf
    for s in range(p0.shape[0]):
        lo = np.full(3, math.inf)
        hi = np.full(3, -math.inf)
        r_max = 0.0
        for c in range(p0.shape[1]):
            if not mask[c]:
                continue
            r_max = max(r_max, radius[c])
            best = min(best, min(p0[s, c, 2], p1[s, c, 2]) - radius[c] - floor_z)
            for k in range(3):
                lo[k] = min(lo[k], p0[s, c, k], p1[s, c, k])
                hi[k] = max(hi[k], p0[s, c, k], p1[s, c, k])
        best = min(best, pad - r_max)
        for i in range(pts.shape[0]):
            x, y, z = pts[i, 0], pts[i, 1], pts[i, 2]
            if x < lo[0] - pad or x > hi[0] + pad or y < lo[1] - pad or y > hi[1] + pad:
                continue
            if z < lo[2] - pad or z > hi[2] + pad:
                continue
            for c in range(p0.shape[1]):
                if not mask[c]:
                    continue
                dx = p1[s, c, 0] - p0[s, c, 0]
                dy = p1[s, c, 1] - p0[s, c, 1]
                dz = p1[s, c, 2] - p0[s, c, 2]
                wx, wy, wz = x - p0[s, c, 0], y - p0[s, c, 1], z - p0[s, c, 2]
                dd = dx * dx + dy * dy + dz * dz
                t = 0.0 if dd <= 1e-24 else min(max((wx * dx + wy * dy + wz * dz) / dd, 0.0), 1.0)
                ex, ey, ez = wx - t * dx, wy - t * dy, wz - t * dz
                best = min(best, math.sqrt(ex * ex + ey * ey + ez * ez) - radius[c])
    return best


min_clearance_kernel = _jit(_min_clearance_py)


def path_min_clearance(
    checker: StateChecker, points_m: F64, q_path_rad: F64, floor_z_m: float | None
) -> float:
    """Smallest world clearance over every checked state of the polyline q_path_rad (the
    edge-resolution samples of each of its edges, ends included), brute force."""
    caps = checker.capsules
    states = dense_states(checker, np.asarray(q_path_rad, dtype=np.float64))
    p0, p1 = caps.segments(states)
    ends = np.concatenate([p0[:, caps.world_mask], p1[:, caps.world_mask]], axis=1)
    lo, hi = ends.min(axis=(0, 1)) - CROP_PAD_M, ends.max(axis=(0, 1)) + CROP_PAD_M
    pts = np.ascontiguousarray(points_m[np.all((points_m >= lo) & (points_m <= hi), axis=1)])
    floor = -math.inf if floor_z_m is None else float(floor_z_m)
    return float(min_clearance_kernel(pts, np.ascontiguousarray(p0), np.ascontiguousarray(p1),
                                      np.ascontiguousarray(caps.radius_m),
                                      np.ascontiguousarray(caps.world_mask), floor,
                                      CROP_PAD_M))  # fmt: skip

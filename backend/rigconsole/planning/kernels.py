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

from rigconsole.collision.kernels import clear_batch_kernel as _world_clear_batch
from rigconsole.collision.scene import scene_clear_one as _scene_clear
from rigconsole.collision.self_fast import seg_seg as _seg_seg

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
Bools = NDArray[np.bool_]

_jit: Any = numba.njit(cache=True, nogil=True, error_model="numpy")
_SPHERE_SPARE_M = 1e-9  # rounding allowance of the bounding-sphere shortcut (coordinates ~1 m)


def _segments_py(
    q: F64, a: F64, alpha: F64, d: F64, link: I64, p0l: F64, p1l: F64, p0: F64, p1: F64
) -> None:
    """q (B, 5) -> capsule axis ends p0, p1 (B, C, 3) in the base frame (written in place).

    A_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i); frame 0 is the base, frame i after joint i.
    """
    frames = np.empty((6, 3, 4))
    ca, sa = np.empty(5), np.empty(5)
    _alpha_trig(alpha, ca, sa)
    _segments_into(q, a, ca, sa, d, link, p0l, p1l, frames, p0, p1)


def _alpha_trig_py(alpha: F64, ca: F64, sa: F64) -> None:
    """cos and sin of the DH twists (the same libm calls as every kernel here)."""
    for i in range(5):
        ca[i], sa[i] = math.cos(alpha[i]), math.sin(alpha[i])


def _segments_into_py(
    q: F64, a: F64, ca_: F64, sa_: F64, d: F64, link: I64, p0l: F64, p1l: F64, frames: F64,
    p0: F64, p1: F64,
) -> None:  # fmt: skip
    """:func:`_segments_py` with the twists' cos and sin (:func:`_alpha_trig`) and the caller's
    scratch ``frames`` (6, 3, 4): allocates nothing."""
    n_caps = link.shape[0]
    for b in range(q.shape[0]):
        for r in range(3):
            for c in range(4):
                frames[0, r, c] = 1.0 if r == c else 0.0
        for i in range(5):
            ct, st = math.cos(q[b, i]), math.sin(q[b, i])
            ca, sa = ca_[i], sa_[i]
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


_segments_into = _jit(_segments_into_py)
_alpha_trig = _jit(_alpha_trig_py)
alpha_trig_kernel = _alpha_trig
segments_kernel = _jit(_segments_py)
self_clear_kernel = _jit(_self_clear_py)


def _self_clear_one_py(
    p0: F64, p1: F64, radius: F64, pairs: I64, margin: float, mid: F64, half: F64
) -> bool:
    """:func:`_self_clear_py` for configuration 0 of p0, p1 (1, C, 3), the same answer with
    fewer exact distances: a pair whose axes' bounding spheres (midpoint, half length) are
    farther apart than margin + both radii + ``_SPHERE_SPARE_M`` is clear (every point of a
    segment is within its half length of its midpoint), the spare covering rounding. The
    rest go through the exact segment distance as in :func:`_self_clear_py`."""
    for c in range(radius.shape[0]):
        hx = 0.5 * (p1[0, c, 0] - p0[0, c, 0])
        hy = 0.5 * (p1[0, c, 1] - p0[0, c, 1])
        hz = 0.5 * (p1[0, c, 2] - p0[0, c, 2])
        mid[c, 0], mid[c, 1], mid[c, 2] = p0[0, c, 0] + hx, p0[0, c, 1] + hy, p0[0, c, 2] + hz
        half[c] = math.sqrt(hx * hx + hy * hy + hz * hz)
    for k in range(pairs.shape[0]):
        i, j = pairs[k, 0], pairs[k, 1]
        dx, dy, dz = mid[i, 0] - mid[j, 0], mid[i, 1] - mid[j, 1], mid[i, 2] - mid[j, 2]
        lower = math.sqrt(dx * dx + dy * dy + dz * dz) - half[i] - half[j]
        if lower - radius[i] - radius[j] > margin + _SPHERE_SPARE_M:
            continue
        dist = _seg_seg(
            p0[0, i, 0],
            p0[0, i, 1],
            p0[0, i, 2],
            p1[0, i, 0],
            p1[0, i, 1],
            p1[0, i, 2],
            p0[0, j, 0],
            p0[0, j, 1],
            p0[0, j, 2],
            p1[0, j, 0],
            p1[0, j, 1],
            p1[0, j, 2],
        )
        if not dist - radius[i] - radius[j] > margin:
            return False
    return True


# ---- a whole edge in one call ------------------------------------------------------------------
EDGE_FORWARD = 0  # samples 0, 1, ..., n: the first invalid one is the valid prefix's length
EDGE_COARSE = 1  # samples 0, n, then n/2, n/4, 3n/4, ... (van der Corput): any invalid one


def _edge_state_ok_py(
    qa: F64, qb: F64, t: float, qmin: F64, qmax: F64, a: F64, ca: F64, sa: F64, d: F64,
    link: I64, p0l: F64, p1l: F64, radius: F64, mask: Bools, pairs: I64, world_margin: float,
    self_margin: float, pts: F64, fn: F64, ino: I64, scratch: F64, floor_z: float, scp: F64,
    qbuf: F64, frames: F64, p0: F64, p1: F64, ok: Bools, mid: F64, half: F64,
) -> bool:  # fmt: skip
    """Sample t = k / n along qa -> qb (exactly ``qa + (qb - qa) * (k / n)``, as edge_samples
    computes it) is inside the limits, clear of the world, the static scene and of itself
    (StateChecker.valid). (At most 30 arguments: more, and CPython passes them as *args, which
    numba cannot inline.)"""
    inside = True
    for j in range(5):
        v = qa[j] + (qb[j] - qa[j]) * t
        qbuf[0, j] = v
        if not (v >= qmin[j] and v <= qmax[j]):
            inside = False
    if not inside:
        return False
    _nn_segments_into(qbuf, a, ca, sa, d, link, p0l, p1l, frames, p0, p1)
    _world_clear_batch(pts, fn, ino, p0, p1, radius, mask, ok, scratch, world_margin, floor_z)
    if not ok[0]:
        return False
    if scp.shape[0] and not _scene_clear(scp, p0[0], p1[0], radius, mask, world_margin):
        return False  # the static scene (collision/scene.py), exact
    clear: bool = _self_clear_one(p0, p1, radius, pairs, self_margin, mid, half)
    return clear


def _edge_py(
    qa: F64, qb: F64, n: int, mode: int, qmin: F64, qmax: F64, a: F64, ca: F64, sa: F64, d: F64,
    link: I64, p0l: F64, p1l: F64, radius: F64, mask: Bools, pairs: I64, world_margin: float,
    self_margin: float, pts: F64, fn: F64, ino: I64, scratch: F64, floor_z: float, scp: F64,
    qbuf: F64, frames: F64, p0: F64, p1: F64, ok: Bools, mid: F64, half: F64,
) -> tuple[int, int]:  # fmt: skip
    """Check the n + 1 samples of qa -> qb, stopping at the first invalid one found.

    Returns (index of the invalid sample found, or n + 1 when every sample is valid; the
    number of samples checked). EDGE_FORWARD finds the first invalid sample; EDGE_COARSE
    checks the ends, then ever finer midpoints, so a blocked edge usually fails in a few
    checks. Both check every sample of a valid edge exactly once.
    """
    checked = 0
    if mode == EDGE_FORWARD:
        for k in range(n + 1):
            checked += 1
            if not _edge_state_ok(qa, qb, k / n, qmin, qmax, a, ca, sa, d, link, p0l, p1l, radius,
                                  mask, pairs, world_margin, self_margin, pts, fn, ino, scratch,
                                  floor_z, scp, qbuf, frames, p0, p1, ok, mid,
                                  half):  # fmt: skip
                return k, checked
        return n + 1, checked
    for k in (0, n):
        checked += 1
        if not _edge_state_ok(qa, qb, k / n, qmin, qmax, a, ca, sa, d, link, p0l, p1l, radius,
                              mask, pairs, world_margin, self_margin, pts, fn, ino, scratch,
                              floor_z, scp, qbuf, frames, p0, p1, ok, mid, half):  # fmt: skip
            return k, checked
    step = 1
    while step * 2 < n:
        step *= 2
    while step >= 1:  # the odd multiples of step below n: every 0 < k < n exactly once
        for k in range(step, n, 2 * step):
            checked += 1
            if not _edge_state_ok(qa, qb, k / n, qmin, qmax, a, ca, sa, d, link, p0l, p1l,
                                  radius, mask, pairs, world_margin, self_margin, pts, fn,
                                  ino, scratch, floor_z, scp, qbuf, frames, p0, p1,
                                  ok, mid, half):  # fmt: skip
                return k, checked
        step //= 2
    return n + 1, checked


# compiled without numba's reference counting, the helpers inlined (as collision/clearance.py's
# query kernels): with it, every array handed to a helper costs an atomic count, ~2 us a state
_NO_NRT: dict[str, Any] = {"cache": True, "nogil": True, "error_model": "numpy", "_nrt": False}
_nn_segments_into = numba.njit(**_NO_NRT, inline="always")(_segments_into_py)
_self_clear_one = numba.njit(**_NO_NRT, inline="always")(_self_clear_one_py)
_edge_state_ok = numba.njit(**_NO_NRT, inline="always")(_edge_state_ok_py)
edge_kernel = numba.njit(**_NO_NRT)(_edge_py)

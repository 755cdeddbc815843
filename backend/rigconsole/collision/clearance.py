"""Clearance of the arm's capsules to a point cloud: a brute-force reference and a voxel grid.

Clearance of a capsule to a point is ``|point - axis segment| - radius``: the distance from the
capsule's surface, negative when the point is inside. The clearance of the arm is the minimum
over the capsules that take part and the points (and, optionally, a floor plane z = floor_z_m,
whose clearance to a capsule is ``min(end-point z) - radius - floor_z_m``).

:func:`clearance_brute` is the old system's method (every point against every segment, numpy)
and the reference for the tests. :class:`VoxelGrid` is the fast path: points sorted by coarse
cell (edge ``cell_m``, about the horizon) and, inside each coarse cell, by fine cell (edge
``cell_m / fine_per_cell``, chosen so a fine cell holds a few tens of points); a dense table maps
coarse cells to their points (CSR). Every cell keeps a bounding sphere of its own points, so a
query visits the coarse cells around each segment nearest first and skips any cell that cannot
beat the best clearance so far. All results are exact (the same formula as the reference).

Capsule selection: every query takes ``mask`` (C,) bool; capsules outside it take no part and
report ``+inf`` in ``per_capsule_m`` (pass ``CapsuleModel.world_mask`` for world checks).

Horizon: a bounded query (finite ``horizon_m``) answers exactly below the horizon; beyond it it
answers "at least the horizon": ``clearance_m == horizon_m``, ``beyond_horizon=True``,
``capsule_index == -1`` (capping at the horizon, rather than +inf, keeps a caller whose margin
exceeds the horizon on the safe side). ``horizon_m = inf`` is the exact unbounded query; with no
obstacle at all it reports ``clearance_m = inf`` and ``capsule_index = -1``.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from rigconsole.collision.kernels import (
    _DEGENERATE_M2,
    _F_HEADER,
    _FLOOR,
    _H_K,
    _H_KC,
    _H_NX,
    _H_NY,
    _H_NZ,
    _HEADER,
    _NO_FLOOR,
    _clear_batch,
    _clearance,
)

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
Bools = NDArray[np.bool_]
Obstacle = Literal["none", "point", "floor", "scene"]

_MAX_CELLS = 1 << 22  # dense coarse table at most 4 M cells (16 MB); coarser cells beyond
_MAX_FINE_PER_CELL = 8
__all__ = ["_F_HEADER", "_HEADER", "ClearanceResult", "VoxelGrid", "clearance_brute"]


@dataclass(frozen=True, eq=False)
class ClearanceResult:
    """Clearance of the arm to the world at one configuration (metres, base frame).

    clearance_m: minimum over the participating capsules; capped at ``horizon_m`` when nothing
        is nearer (then ``beyond_horizon``); +inf for an unbounded query with no obstacle.
    capsule_index: capsule with the minimum, -1 if nothing lies within the horizon.
    point_m: (3,) the closest obstacle point (for the floor: the foot point below the lower
        end of the capsule axis), None with ``capsule_index == -1``.
    point_index: the closest map point's index in cell order (its inflation is
        ``VoxelGrid.inflation_m[point_index]``), -1 when the closest thing is not a point.
    per_capsule_m: (C,) each capsule's clearance, capped the same way; +inf outside ``mask``.
    obstacle: what the closest thing is.
    """

    clearance_m: float
    capsule_index: int
    point_m: F64 | None
    per_capsule_m: F64
    obstacle: Obstacle
    beyond_horizon: bool
    horizon_m: float
    point_index: int = -1  # the closest map point's index in cell order (-1: not a point)


def _result(
    per: F64, best_c: float, cap: int, kind: int, point: F64, horizon_m: float
) -> ClearanceResult:
    if math.isnan(best_c):
        raise ValueError("capsule segments must be finite")
    if cap < 0:
        clear = horizon_m if math.isfinite(horizon_m) else math.inf
        beyond = math.isfinite(horizon_m)
        return ClearanceResult(clear, -1, None, per, "none", beyond, horizon_m)
    obstacle: Obstacle = "floor" if kind == _FLOOR else "point"
    index = kind if kind >= 0 else -1
    return ClearanceResult(best_c, cap, point, per, obstacle, False, horizon_m, index)


def _check_capsules(
    p0_m: F64, p1_m: F64, radius_m: F64, mask: Bools | None
) -> tuple[F64, F64, F64, Bools]:
    """Shapes checked (the kernels do not check bounds); C-contiguous, writeable float64 (a
    read-only array would make numba compile a new variant inside the control loop)."""
    p0 = np.ascontiguousarray(p0_m, dtype=np.float64)
    p1 = np.ascontiguousarray(p1_m, dtype=np.float64)
    radius = np.ascontiguousarray(radius_m, dtype=np.float64)
    n_caps = radius.shape[0]
    if p0.shape[-2:] != (n_caps, 3) or p1.shape != p0.shape or radius.ndim != 1:
        raise ValueError(f"p0/p1 must be (..., {n_caps}, 3) like radius (C,); got {p0.shape}")
    use = np.ones(n_caps, dtype=np.bool_) if mask is None else np.ascontiguousarray(mask, bool)
    if use.shape != (n_caps,):
        raise ValueError(f"mask must be ({n_caps},), got {use.shape}")
    if not (p0.flags.writeable and p1.flags.writeable and radius.flags.writeable):
        p0, p1, radius = p0.copy(), p1.copy(), radius.copy()
    return p0, p1, radius, use if use.flags.writeable else use.copy()


# ---- the reference ---------------------------------------------------------------------------
def clearance_brute(
    points_m: F64,
    p0_m: F64,
    p1_m: F64,
    radius_m: F64,
    *,
    mask: Bools | None = None,
    floor_z_m: float | None = None,
    horizon_m: float = math.inf,
    inflation_m: F64 | None = None,
) -> ClearanceResult:
    """Every point against every capsule segment (vectorized numpy): the old system's method.

    points_m (N, 3); p0_m, p1_m (C, 3); radius_m (C,); ``inflation_m`` (N,) each point's
    inflation u_i (clearance ``|p_i - axis| - radius - u_i``; zeros if None). Same conventions
    as the fast path.
    """
    pts = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
    infl = np.zeros(len(pts)) if inflation_m is None else np.asarray(inflation_m, np.float64)
    p0, p1, radius, use = _check_capsules(p0_m, p1_m, radius_m, mask)
    n_caps = len(radius)
    per = np.full(n_caps, np.inf)
    src = np.full(n_caps, -1, dtype=np.int64)
    for c in np.flatnonzero(use):
        if len(pts):
            d = p1[c] - p0[c]
            dd = float(d @ d)
            w = pts - p0[c]
            t = np.clip(w @ d / dd, 0.0, 1.0) if dd > _DEGENERATE_M2 else np.zeros(len(pts))
            e = w - t[:, None] * d
            dist = np.sqrt(np.einsum("ij,ij->i", e, e)) - infl
            k = int(np.argmin(dist))
            per[c], src[c] = dist[k] - radius[c], k
        if floor_z_m is not None:
            floor_c = min(p0[c, 2], p1[c, 2]) - radius[c] - floor_z_m
            if floor_c < per[c]:
                per[c], src[c] = floor_c, _FLOOR
    if not np.isfinite(p0[use]).all() or not np.isfinite(p1[use]).all():
        raise ValueError("capsule segments must be finite")
    capped = use & (per >= horizon_m)
    per[capped] = horizon_m
    src[capped] = -1
    cap = int(np.argmin(per)) if n_caps else -1
    if cap < 0 or src[cap] == -1:
        return _result(per, math.inf, -1, -1, np.zeros(3), horizon_m)
    if src[cap] == _FLOOR:
        low = p0[cap] if p0[cap, 2] <= p1[cap, 2] else p1[cap]
        point = np.array([low[0], low[1], floor_z_m])
    else:
        point = pts[src[cap]].copy()
    return _result(per, float(per[cap]), cap, int(src[cap]), point, horizon_m)


# ---- the structure ---------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class VoxelGrid:
    """Points sorted by coarse and fine cell, with CSR tables (built by ``world.build_grid``).

    ``packed_m`` (N, 4) are the cloud's points in cell order with each point's inflation u_i
    (kernels.py) as the fourth column; ``order`` (N,) maps them back (points_m[i] =
    cloud[order[i]]); ``fnodes``/``inodes`` pack the cell tables (see above). Queries may run
    on several threads at once (each thread has its own scratch memory).
    """

    packed_m: F64
    order: I64
    fnodes: F64
    inodes: I64
    _tls: threading.local = field(default_factory=threading.local, init=False, repr=False)

    @property
    def n_points(self) -> int:
        return int(self.packed_m.shape[0])

    @property
    def points_m(self) -> F64:
        """(N, 3) the points in cell order (a view)."""
        return self.packed_m[:, :3]

    @property
    def inflation_m(self) -> F64:
        """(N,) each point's inflation u_i in cell order (a view)."""
        return self.packed_m[:, 3]

    @property
    def max_inflation_m(self) -> float:
        return float(self.fnodes[5])

    @property
    def cell_m(self) -> float:
        return float(self.fnodes[3])

    @property
    def origin_m(self) -> F64:
        return self.fnodes[:3].copy()

    @property
    def dims(self) -> tuple[int, int, int]:
        return int(self.inodes[_H_NX]), int(self.inodes[_H_NY]), int(self.inodes[_H_NZ])

    @property
    def fine_per_cell(self) -> int:
        return int(self.inodes[_H_K])

    def scratch(self) -> F64:
        """This thread's scratch for the query kernels (``kernels.clear_batch_kernel``), for a
        caller that runs them itself: candidate cells (2 Kc) and fine cells (k^3)."""
        return self._scratch()

    def _scratch(self) -> F64:
        """This thread's scratch for the kernels: candidate cells (2 Kc) and fine cells (k^3)."""
        try:
            scratch: F64 = self._tls.scratch
        except AttributeError:
            scratch = np.empty(2 * int(self.inodes[_H_KC]) + int(self.inodes[_H_K]) ** 3)
            self._tls.scratch = scratch
        return scratch

    def clearance(
        self,
        p0_m: F64,
        p1_m: F64,
        radius_m: F64,
        *,
        horizon_m: float,
        mask: Bools | None = None,
        floor_z_m: float | None = None,
    ) -> ClearanceResult:
        """Whole-arm clearance at one configuration: p0_m, p1_m (C, 3), radius_m (C,).

        Finite ``horizon_m``: kernel (a), exact below the horizon; ``math.inf``: kernel (b).
        """
        p0, p1, radius, use = _check_capsules(p0_m, p1_m, radius_m, mask)
        if p0.ndim != 2 or not horizon_m > 0:
            raise ValueError("clearance takes p0/p1 (C, 3) and a positive horizon_m (or inf)")
        floor_z = _NO_FLOOR if floor_z_m is None else float(floor_z_m)
        n_caps = radius.shape[0]
        out = np.empty(n_caps + 3)
        best_c, cap, kind = _clearance(
            self.packed_m,
            self.fnodes,
            self.inodes,
            p0,
            p1,
            radius,
            use,
            out,
            self._scratch(),
            float(horizon_m),
            floor_z,
        )
        return _result(out[:n_caps], best_c, cap, kind, out[n_caps:], float(horizon_m))

    def clear_batch(
        self,
        p0_m: F64,
        p1_m: F64,
        radius_m: F64,
        margin_m: float,
        *,
        mask: Bools | None = None,
        floor_z_m: float | None = None,
    ) -> Bools:
        """Kernel (c): (B, C, 3) segments -> (B,) True where the clearance exceeds margin_m.

        Exits each configuration at its first point within the margin; a non-finite segment
        is never clear.
        """
        p0, p1, radius, use = _check_capsules(p0_m, p1_m, radius_m, mask)
        if p0.ndim != 3:
            raise ValueError("clear_batch takes a batch: p0/p1 (B, C, 3)")
        floor_z = _NO_FLOOR if floor_z_m is None else float(floor_z_m)
        out = np.empty(p0.shape[0], dtype=np.bool_)
        _clear_batch(
            self.packed_m,
            self.fnodes,
            self.inodes,
            p0,
            p1,
            radius,
            use,
            out,
            self._scratch(),
            float(margin_m),
            floor_z,
        )
        return out

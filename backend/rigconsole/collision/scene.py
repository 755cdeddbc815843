"""The static scene: known geometry (the rig's own structure, anything known from drawings) as
exact analytic primitives, part of every collision world from start-up, map or no map.

The primitives are those of the simulated world (``config.Primitive``; sim/world.py): a
``plane`` (the half-space below it), a ``box`` (turned by ``yaw_rad`` about z), a finite
``cylinder`` and a ``sphere``. Each has an exact signed distance function, convex in the query
point, so the smallest signed distance from a capsule axis p0 + s (p1 - p0), s in [0, 1], is
a convex function of s: planes and spheres in closed form, boxes and cylinders by golden-section
search to 1e-10 m along the axis (the distance is 1-Lipschitz, so the answer is within 1e-10 m).
A capsule's clearance to a primitive is that distance minus its radius.

The kernels are numba; the reference is ``sim.world.SimWorld.capsule_clearance`` (a vectorized
bracketing grid search) and its brute-force twin, which the tests compare them against.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from rigconsole.collision.clearance import ClearanceResult
from rigconsole.collision.kernels import _inline, _kernel
from rigconsole.config import Primitive

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
Bools = NDArray[np.bool_]

PLANE, BOX, CYLINDER, SPHERE = 0, 1, 2, 3
_KINDS = {"plane": PLANE, "box": BOX, "cylinder": CYLINDER, "sphere": SPHERE}
# one row per primitive: centre (3) | plane normal (3) | half sizes (3) | local axes as the
# columns of a 3x3 rotation, row-major (9) | bounding-sphere radius about the centre (1) |
# the kind (1, as a float: the planner's edge kernel takes one array for the scene)
_COLS = 20
_GOLDEN_TOL_M = 1e-10
_INV_PHI = (math.sqrt(5.0) - 1.0) / 2.0


def _perp_basis(axis: F64) -> tuple[F64, F64]:
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(axis, helper)
    u = u / float(np.linalg.norm(u))
    return u, np.cross(axis, u)


def _unit(v: Sequence[float], what: str) -> F64:
    a = np.asarray(v, dtype=np.float64)
    n = float(np.linalg.norm(a))
    if n < 1e-12:
        raise ValueError(f"{what} must not be zero")
    return a / n


def _row(p: Primitive) -> F64:
    row = np.zeros(_COLS)
    row[0:3] = p.centre_m
    rot = np.eye(3)
    if p.kind == "plane":
        row[3:6] = _unit(p.normal, f"{p.name}: normal")
        row[18] = math.inf
    elif p.kind == "box":
        if min(p.half_extents_m) <= 0:
            raise ValueError(f"{p.name}: half_extents_m must be positive")
        row[6:9] = p.half_extents_m
        c, s = math.cos(p.yaw_rad), math.sin(p.yaw_rad)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        row[18] = float(np.linalg.norm(p.half_extents_m))
    elif p.kind == "cylinder":
        if p.radius_m <= 0 or p.half_length_m <= 0:
            raise ValueError(f"{p.name}: radius_m and half_length_m must be positive")
        axis = _unit(p.axis, f"{p.name}: axis")
        rot = np.column_stack([*_perp_basis(axis), axis])
        row[6:9] = (p.radius_m, p.half_length_m, 0.0)
        row[18] = math.hypot(p.radius_m, p.half_length_m)
    else:
        if p.radius_m <= 0:
            raise ValueError(f"{p.name}: radius_m must be positive")
        row[6] = p.radius_m
        row[18] = p.radius_m
    row[9:18] = rot.reshape(-1)
    row[19] = _KINDS[p.kind]
    return row


# ---- kernels (numba) -----------------------------------------------------------------------
def _point_sd_py(par: F64, i: int, kind: int, x: float, y: float, z: float) -> float:
    """Signed distance from (x, y, z) to primitive i (negative inside); box and cylinder."""
    rx, ry, rz = x - par[i, 0], y - par[i, 1], z - par[i, 2]
    lx = rx * par[i, 9] + ry * par[i, 12] + rz * par[i, 15]
    ly = rx * par[i, 10] + ry * par[i, 13] + rz * par[i, 16]
    lz = rx * par[i, 11] + ry * par[i, 14] + rz * par[i, 17]
    if kind == BOX:
        qx, qy, qz = abs(lx) - par[i, 6], abs(ly) - par[i, 7], abs(lz) - par[i, 8]
        out = math.sqrt(max(qx, 0.0) ** 2 + max(qy, 0.0) ** 2 + max(qz, 0.0) ** 2)
        box: float = out + min(max(qx, max(qy, qz)), 0.0)
        return box
    qr, qa = math.sqrt(lx * lx + ly * ly) - par[i, 6], abs(lz) - par[i, 7]
    cyl: float = math.sqrt(max(qr, 0.0) ** 2 + max(qa, 0.0) ** 2) + min(max(qr, qa), 0.0)
    return cyl


def _seg_sd_py(par: F64, i: int, a: F64, b: F64) -> tuple[float, float]:
    """(smallest signed distance from the segment a..b to primitive i, where along it: s)."""
    kind = int(par[i, 19])
    dx, dy, dz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    if kind == PLANE:
        h0 = (a[0] - par[i, 0]) * par[i, 3] + (a[1] - par[i, 1]) * par[i, 4]
        h0 += (a[2] - par[i, 2]) * par[i, 5]
        rate = dx * par[i, 3] + dy * par[i, 4] + dz * par[i, 5]
        return (h0 + rate, 1.0) if rate < 0.0 else (h0, 0.0)
    if kind == SPHERE:
        wx, wy, wz = par[i, 0] - a[0], par[i, 1] - a[1], par[i, 2] - a[2]
        dd = dx * dx + dy * dy + dz * dz
        t = min(max((wx * dx + wy * dy + wz * dz) / dd, 0.0), 1.0) if dd > 1e-24 else 0.0
        ex, ey, ez = wx - t * dx, wy - t * dy, wz - t * dz
        return math.sqrt(ex * ex + ey * ey + ez * ez) - par[i, 6], t
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    lo, hi = 0.0, 1.0
    m1, m2 = hi - _INV_PHI, _INV_PHI
    f1 = _point_sd(par, i, kind, a[0] + m1 * dx, a[1] + m1 * dy, a[2] + m1 * dz)
    f2 = _point_sd(par, i, kind, a[0] + m2 * dx, a[1] + m2 * dy, a[2] + m2 * dz)
    for _ in range(200):
        if (hi - lo) * length <= _GOLDEN_TOL_M:
            break
        if f1 <= f2:
            hi, m2, f2 = m2, m1, f1
            m1 = hi - _INV_PHI * (hi - lo)
            f1 = _point_sd(par, i, kind, a[0] + m1 * dx, a[1] + m1 * dy, a[2] + m1 * dz)
        else:
            lo, m1, f1 = m1, m2, f2
            m2 = lo + _INV_PHI * (hi - lo)
            f2 = _point_sd(par, i, kind, a[0] + m2 * dx, a[1] + m2 * dy, a[2] + m2 * dz)
    best, s = (f1, m1) if f1 <= f2 else (f2, m2)
    for t in (0.0, 1.0):  # a convex minimum at an end: the ends themselves
        f = _point_sd(par, i, kind, a[0] + t * dx, a[1] + t * dy, a[2] + t * dz)
        if f < best:
            best, s = f, t
    return best, s


def _lower_bound_py(par: F64, i: int, a: F64, b: F64) -> float:
    """A lower bound on the segment's distance to primitive i (its bounding sphere)."""
    dx, dy, dz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    wx, wy, wz = par[i, 0] - a[0], par[i, 1] - a[1], par[i, 2] - a[2]
    dd = dx * dx + dy * dy + dz * dz
    t = min(max((wx * dx + wy * dy + wz * dz) / dd, 0.0), 1.0) if dd > 1e-24 else 0.0
    ex, ey, ez = wx - t * dx, wy - t * dy, wz - t * dz
    bound: float = math.sqrt(ex * ex + ey * ey + ez * ez) - par[i, 18]
    return bound


def _scene_clearance_py(
    par: F64, p0: F64, p1: F64, radius: F64, mask: Bools, out: F64, where: I64
) -> None:
    """Per-capsule clearance to the scene into out (C,) (+inf outside mask or without
    primitives); where[c] = the closest primitive (-1 if none), out[C + c] its s."""
    n_caps = radius.shape[0]
    for c in range(n_caps):
        out[c], out[n_caps + c], where[c] = math.inf, 0.0, -1
        if not mask[c]:
            continue
        for i in range(par.shape[0]):
            if _lower_bound(par, i, p0[c], p1[c]) - radius[c] >= out[c]:
                continue
            d, s = _seg_sd(par, i, p0[c], p1[c])
            if d - radius[c] < out[c]:
                out[c], out[n_caps + c], where[c] = d - radius[c], s, i
        # a non-finite capsule is never clear
        if not math.isfinite(p0[c, 0] + p0[c, 1] + p0[c, 2] + p1[c, 0] + p1[c, 1] + p1[c, 2]):
            out[c] = math.nan


def _scene_clear_one_py(
    par: F64, p0: F64, p1: F64, radius: F64, mask: Bools, margin: float
) -> bool:
    """Every capsule of one configuration (C, 3) clears the scene by more than margin."""
    for c in range(radius.shape[0]):
        if not mask[c]:
            continue
        if not math.isfinite(p0[c, 0] + p0[c, 1] + p0[c, 2] + p1[c, 0] + p1[c, 1] + p1[c, 2]):
            return False
        for i in range(par.shape[0]):
            if _lower_bound(par, i, p0[c], p1[c]) - radius[c] > margin:
                continue
            d, _ = _seg_sd(par, i, p0[c], p1[c])
            if not d - radius[c] > margin:
                return False
    return True


def _scene_clear_batch_py(
    par: F64, p0: F64, p1: F64, radius: F64, mask: Bools, margin: float, out: Bools
) -> None:
    for b in range(p0.shape[0]):
        out[b] = _scene_clear_one(par, p0[b], p1[b], radius, mask, margin)


# compiled like the grid's query kernels (kernels.py): no allocation, no reference counting
_point_sd = _inline(_point_sd_py)
_seg_sd = _inline(_seg_sd_py)
_lower_bound = _inline(_lower_bound_py)
_scene_clear_one = _inline(_scene_clear_one_py)
scene_clear_one = _kernel(_scene_clear_one_py)  # called from the planner's edge kernel
_scene_clearance = _kernel(_scene_clearance_py)
_scene_clear_batch = _kernel(_scene_clear_batch_py)


# ---- the scene -------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class StaticScene:
    """Known primitives, packed for the kernels: ``params`` (P, 20), ``kinds`` (P,)."""

    names: tuple[str, ...]
    params: F64
    kinds: I64
    primitives: tuple[Primitive, ...]
    EMPTY: ClassVar[StaticScene]

    @classmethod
    def from_primitives(cls, primitives: Sequence[Primitive]) -> StaticScene:
        rows = [_row(p) for p in primitives]
        params = np.ascontiguousarray(np.array(rows).reshape(-1, _COLS), dtype=np.float64)
        kinds = np.array([_KINDS[p.kind] for p in primitives], dtype=np.int64)
        return cls(tuple(p.name for p in primitives), params, kinds, tuple(primitives))

    @property
    def n_primitives(self) -> int:
        return len(self.names)

    def clearance(
        self, p0_m: F64, p1_m: F64, radius_m: F64, mask: Bools | None = None
    ) -> ClearanceResult:
        """Exact clearance of capsules (C, 3), (C, 3), (C,) to the scene (unbounded)."""
        p0, p1, radius, use = _prepared(p0_m, p1_m, radius_m, mask)
        n_caps = len(radius)
        out, where = np.empty(2 * n_caps), np.empty(n_caps, dtype=np.int64)
        _scene_clearance(self.params, p0, p1, radius, use, out, where)
        return self._result(out[:n_caps], out[n_caps:], where, p0, p1)

    def clear_batch(
        self, p0_m: F64, p1_m: F64, radius_m: F64, margin_m: float, mask: Bools | None = None
    ) -> Bools:
        """(B, C, 3) segments -> (B,) True where every capsule clears the scene by margin_m."""
        p0, p1, radius, use = _prepared(p0_m, p1_m, radius_m, mask)
        out = np.empty(p0.shape[0], dtype=np.bool_)
        _scene_clear_batch(self.params, p0, p1, radius, use, float(margin_m), out)
        return out

    def _result(self, per: F64, s: F64, where: I64, p0: F64, p1: F64) -> ClearanceResult:
        if np.any(np.isnan(per)):
            raise ValueError("capsule segments must be finite")
        cap = int(np.argmin(per)) if len(per) else -1
        if cap < 0 or where[cap] < 0:
            return ClearanceResult(math.inf, -1, None, per, "none", False, math.inf)
        on_axis = p0[cap] + s[cap] * (p1[cap] - p0[cap])
        point = self.surface_point(int(where[cap]), on_axis)
        return ClearanceResult(float(per[cap]), cap, point, per, "scene", False, math.inf)

    def surface_point(self, i: int, q_m: F64) -> F64:
        """The point of primitive i's solid nearest q (q itself if inside), base frame."""
        row, kind = self.params[i], int(self.kinds[i])
        c = row[0:3]
        if kind == PLANE:
            h = float((q_m - c) @ row[3:6])
            foot: F64 = q_m - max(h, 0.0) * row[3:6]
            return foot
        if kind == SPHERE:
            d = q_m - c
            n = float(np.linalg.norm(d))
            return q_m if n <= row[6] else c + d * (row[6] / n)
        rot = row[9:18].reshape(3, 3)
        local = (q_m - c) @ rot
        if kind == BOX:
            local = np.clip(local, -row[6:9], row[6:9])
        else:
            radial = float(np.hypot(local[0], local[1]))
            if radial > row[6]:
                local[:2] *= row[6] / radial
            local[2] = np.clip(local[2], -row[7], row[7])
        out: F64 = c + rot @ local
        return out

    @staticmethod
    def warmup() -> None:
        """Compile the kernels (every kind) before the first control tick."""
        prims = [
            Primitive(kind="plane", name="p"),
            Primitive(kind="box", name="b", centre_m=(1.0, 0.0, 0.0)),
            Primitive(kind="cylinder", name="c", centre_m=(0.0, 1.0, 0.0)),
            Primitive(kind="sphere", name="s", centre_m=(0.0, 0.0, 1.0)),
        ]
        scene = StaticScene.from_primitives(prims)
        p0, p1, r = np.zeros((1, 3)), np.ones((1, 3)), np.full(1, 0.05)
        scene.clearance(p0, p1, r)
        scene.clear_batch(p0[None], p1[None], r, 0.01)


StaticScene.EMPTY = StaticScene.from_primitives([])


def _prepared(
    p0_m: F64, p1_m: F64, radius_m: F64, mask: Bools | None
) -> tuple[F64, F64, F64, Bools]:
    p0 = np.array(p0_m, dtype=np.float64, order="C")
    p1 = np.array(p1_m, dtype=np.float64, order="C")
    radius = np.array(radius_m, dtype=np.float64, order="C").reshape(-1)
    if p0.shape[-2:] != (len(radius), 3) or p1.shape != p0.shape:
        raise ValueError(f"p0/p1 must be (..., {len(radius)}, 3) like radius (C,)")
    use = np.ones(len(radius), dtype=np.bool_) if mask is None else np.array(mask, dtype=np.bool_)
    return p0, p1, radius, use


def combine_results(
    grid: ClearanceResult, scene: ClearanceResult, horizon_m: float
) -> ClearanceResult:
    """The nearer of the map's (grid, floor) and the scene's answers, capsule by capsule; the
    scene's values are capped at the horizon like the grid's."""
    per_scene = scene.per_capsule_m.copy()
    if math.isfinite(horizon_m):
        per_scene = np.minimum(per_scene, horizon_m)
    per = np.minimum(grid.per_capsule_m, per_scene)
    if scene.capsule_index < 0 or scene.clearance_m >= grid.clearance_m:
        return ClearanceResult(
            grid.clearance_m,
            grid.capsule_index,
            grid.point_m,
            per,
            grid.obstacle,
            grid.beyond_horizon,
            grid.horizon_m,
            grid.point_index,
        )
    if math.isfinite(horizon_m) and scene.clearance_m >= horizon_m:
        return grid
    return ClearanceResult(
        scene.clearance_m, scene.capsule_index, scene.point_m, per, "scene", False, horizon_m
    )

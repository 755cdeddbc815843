"""The simulated world: analytic solid primitives, ray casting and exact ground truth.

Every primitive is a convex solid (all coordinates in the base frame, metres):

* ``plane``: the half-space below the plane through ``centre_m`` with outward ``normal``;
* ``box``: axis-aligned half extents ``half_extents_m`` about ``centre_m``, turned by ``yaw_rad``
  about the base z axis;
* ``cylinder``: finite, capped, axis ``axis`` through ``centre_m``, ``radius_m``,
  ``half_length_m`` either side of the centre;
* ``sphere``: ``centre_m``, ``radius_m``.

Each has an exact signed distance function (negative inside), which is a convex function of
the query point. The distance from a segment to a primitive is therefore convex in the segment
parameter, so :meth:`SimWorld.capsule_clearance` finds it by a bracketing grid search (closed
forms for planes and spheres), vectorized across capsules and primitives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, overload

import numpy as np
from numpy.typing import NDArray

from rigconsole.config import Primitive, WorldConfig

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

# grid points per bracket in the segment search (odd: the best sample stays on the grid)
_SEARCH_POINTS = 33
# the segment search stops when the bracket is this short along the segment (metres)
_SEARCH_TOL_M = 1e-9
# a sampled surface point touching or inside another primitive is not exposed
_EXPOSED_TOL_M = 1e-6
# how many of the ``half_m`` entries are sizes that must be positive, per kind
_SIZES = {"plane": 0, "box": 3, "cylinder": 2, "sphere": 1}


@dataclass(frozen=True)
class _Kind:
    """The primitives of one kind as arrays; ``index`` maps back to the config's order."""

    index: I64
    centre_m: F64  # (P, 3)
    vec: F64  # (P, 3): plane normal or cylinder axis (unit); unused otherwise
    # (P, 3) half sizes of the rounded-box components (see _components); sphere: radius first
    half_m: F64
    rot: F64  # (P, 3, 3): local-to-base rotation (columns = local axes; a cylinder's z = axis)


@dataclass(frozen=True)
class _Geometry:
    """One world's primitives as arrays, swapped whole by :meth:`SimWorld.replace`."""

    cfg: WorldConfig
    n: int
    kinds: dict[str, _Kind]


def _geometry(cfg: WorldConfig) -> _Geometry:
    groups: dict[str, list[int]] = {"plane": [], "box": [], "cylinder": [], "sphere": []}
    for i, prim in enumerate(cfg.primitives):
        groups[prim.kind].append(i)
    kinds = {kind: _build(cfg, kind, idx) for kind, idx in groups.items()}
    return _Geometry(cfg, len(cfg.primitives), kinds)


def _build(cfg: WorldConfig, kind: str, idx: list[int]) -> _Kind:
    prims = [cfg.primitives[i] for i in idx]
    centre = np.array([p.centre_m for p in prims], dtype=np.float64).reshape(-1, 3)
    vec = np.zeros((len(prims), 3))
    half = np.zeros((len(prims), 3))
    rot = np.tile(np.eye(3), (len(prims), 1, 1))
    for j, p in enumerate(prims):
        if kind == "plane":
            vec[j] = _unit(p.normal, f"{p.name}: normal")
        elif kind == "box":
            half[j] = p.half_extents_m
            rot[j] = _yaw(p.yaw_rad)
        elif kind == "cylinder":
            vec[j] = _unit(p.axis, f"{p.name}: axis")
            rot[j] = np.column_stack([*_perp_basis(vec[j]), vec[j]])
            half[j] = (p.radius_m, p.half_length_m, np.inf)
        else:
            half[j] = (p.radius_m, 0.0, 0.0)
        if np.any(half[j, : _SIZES[kind]] <= 0):
            raise ValueError(f"{p.name}: sizes must be positive")
    return _Kind(np.array(idx, dtype=np.int64), centre, vec, half, rot)


def _unit(v: tuple[float, float, float], what: str) -> F64:
    a = np.asarray(v, dtype=np.float64)
    n = float(np.linalg.norm(a))
    if n < 1e-12:
        raise ValueError(f"{what} must not be zero")
    return a / n


def _yaw(angle_rad: float) -> F64:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rowmin(a: F64) -> F64:
    result: F64 = np.min(a, axis=1, initial=np.inf)
    return result


def _dot(a: F64, b: F64) -> F64:
    result: F64 = np.sum(a * b, axis=-1)
    return result


class SimWorld:
    """Analytic primitives built from a :class:`WorldConfig`. Queries are vectorized numpy."""

    def __init__(self, cfg: WorldConfig) -> None:
        self._geom = _geometry(cfg)
        # bumped by every :meth:`replace` (simulated cameras re-render, truth is recomputed)
        self.version = 0

    @property
    def cfg(self) -> WorldConfig:
        return self._geom.cfg

    @property
    def names(self) -> list[str]:
        return [p.name for p in self._geom.cfg.primitives]

    @property
    def n_primitives(self) -> int:
        return self._geom.n

    def replace(self, cfg: WorldConfig) -> None:
        """Swap in another world (a scenario moved, added or removed a primitive). Built and
        validated first (ValueError), then swapped whole: a query running on another thread
        sees the old world or the new one, never a mix."""
        self._geom = _geometry(cfg)
        self.version += 1

    # ---- signed distances --------------------------------------------------------------------
    def signed_distance_per_primitive(self, points_m: F64) -> F64:
        """Exact signed distance (N, P) from points (N, 3) to each primitive (negative inside)."""
        g = self._geom
        p = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        out = np.empty((p.shape[0], g.n))
        planes, spheres = g.kinds["plane"], g.kinds["sphere"]
        out[:, planes.index] = _dot(p[:, None, :] - planes.centre_m[None], planes.vec[None])
        for k in (g.kinds["box"], g.kinds["cylinder"]):
            local = np.einsum("npj,pjk->npk", p[:, None, :] - k.centre_m[None], k.rot)
            out[:, k.index] = _rounded_box(_components(local, k is g.kinds["cylinder"]) - k.half_m)
        dist = np.linalg.norm(p[:, None, :] - spheres.centre_m[None], axis=-1)
        out[:, spheres.index] = dist - spheres.half_m[None, :, 0]
        return out

    def signed_distance(self, points_m: F64) -> F64:
        """Signed distance (N,) to the union of the primitives (exact outside every solid)."""
        return _rowmin(self.signed_distance_per_primitive(points_m))

    def distance_to_surface(self, points_m: F64) -> F64:
        """Unsigned distance (N,) from each point (N, 3) to the nearest primitive surface."""
        return _rowmin(np.abs(self.signed_distance_per_primitive(points_m)))

    # ---- ray casting -------------------------------------------------------------------------
    @overload
    def raycast(
        self, origins_m: F64, dirs: F64, max_range_m: float, *, return_index: Literal[False] = ...
    ) -> F64: ...

    @overload
    def raycast(
        self, origins_m: F64, dirs: F64, max_range_m: float, *, return_index: Literal[True]
    ) -> tuple[F64, I64]: ...

    def raycast(
        self, origins_m: F64, dirs: F64, max_range_m: float, *, return_index: bool = False
    ) -> F64 | tuple[F64, I64]:
        """Distance (N,) along each ray to the first primitive surface; inf beyond max_range_m.

        origins_m, dirs: (N, 3) in the base frame; dirs need not be unit length (the distance
        is measured in metres along the normalized direction). A ray starting inside a solid
        hits that solid's surface on the way out. With ``return_index`` also the hit
        primitive's index in the config (N,), -1 where nothing was hit.
        """
        o = np.asarray(origins_m, dtype=np.float64).reshape(-1, 3)
        d = np.asarray(dirs, dtype=np.float64).reshape(-1, 3)
        norms = np.linalg.norm(d, axis=1)
        if np.any(norms < 1e-12):
            raise ValueError("ray directions must not be zero")
        d = d / norms[:, None]
        g = self._geom
        t_in = np.full((o.shape[0], g.n), np.inf)
        t_out = np.full((o.shape[0], g.n), -np.inf)
        for kind, prims in g.kinds.items():
            if prims.index.size:
                t_in[:, prims.index], t_out[:, prims.index] = _INTERVALS[kind](o, d, prims)
        t_hit = np.where(t_in >= 0.0, t_in, np.where(t_out >= 0.0, t_out, np.inf))
        t_hit = np.where(t_in <= t_out, t_hit, np.inf)
        if g.n == 0:
            t_hit = np.full((o.shape[0], 1), np.inf)
        best = np.argmin(t_hit, axis=1)
        dist = np.take_along_axis(t_hit, best[:, None], axis=1)[:, 0]
        missed = ~(dist <= max_range_m)
        dist = np.where(missed, np.inf, dist)
        if not return_index:
            return dist
        return dist, np.where(missed, -1, best).astype(np.int64)

    # ---- capsules ----------------------------------------------------------------------------
    def segment_distance_per_primitive(self, p0_m: F64, p1_m: F64) -> F64:
        """Exact min over each segment p0..p1 (M, 3) of the signed distance to each primitive.

        Returns (M, P); accurate to about 1e-9 m.
        """
        g = self._geom
        p0 = np.asarray(p0_m, dtype=np.float64).reshape(-1, 3)
        seg = np.asarray(p1_m, dtype=np.float64).reshape(-1, 3) - p0
        out = np.empty((p0.shape[0], g.n))
        planes, spheres = g.kinds["plane"], g.kinds["sphere"]
        h0 = _dot(p0[:, None, :] - planes.centre_m[None], planes.vec[None])
        out[:, planes.index] = h0 + np.minimum(_dot(seg[:, None, :], planes.vec[None]), 0.0)
        out[:, spheres.index] = _sphere_segment(p0, seg, spheres)
        boxes, cyls = g.kinds["box"], g.kinds["cylinder"]
        if boxes.index.size or cyls.index.size:
            vb, vc = _search_boxes_cylinders(p0, seg, boxes, cyls)
            out[:, boxes.index] = vb
            out[:, cyls.index] = vc
        return out

    def capsule_clearance_per_primitive(self, p0_m: F64, p1_m: F64, radius_m: F64) -> F64:
        """Signed clearance (M, P) from each capsule's surface to each primitive."""
        r = np.asarray(radius_m, dtype=np.float64).reshape(-1, 1)
        return self.segment_distance_per_primitive(p0_m, p1_m) - r

    def capsule_clearance(self, p0_m: F64, p1_m: F64, radius_m: F64) -> F64:
        """Exact signed clearance (M,) from each capsule (axis p0..p1 (M, 3), radius (M,)) to
        the nearest primitive; negative when the capsule penetrates one."""
        return _rowmin(self.capsule_clearance_per_primitive(p0_m, p1_m, radius_m))

    # ---- ground-truth maps -------------------------------------------------------------------
    def sample_surface_points(
        self,
        spacing_m: float,
        bounds_min_m: F64 | tuple[float, float, float],
        bounds_max_m: F64 | tuple[float, float, float],
        rng: np.random.Generator,
    ) -> F64:
        """Points (N, 3) about ``spacing_m`` apart on the exposed primitive surfaces inside the
        box bounds_min..bounds_max (base frame). Surface touching or inside another primitive
        is left out. The lattice offsets are drawn from ``rng``."""
        lo = np.asarray(bounds_min_m, dtype=np.float64)
        hi = np.asarray(bounds_max_m, dtype=np.float64)
        if spacing_m <= 0 or np.any(hi <= lo):
            raise ValueError("spacing_m must be positive and bounds_max_m above bounds_min_m")
        chunks: list[F64] = []
        owners: list[I64] = []
        for i, prim in enumerate(self.cfg.primitives):
            pts = _surface_points(prim, spacing_m, lo, hi, rng)
            pts = pts[np.all((pts >= lo) & (pts <= hi), axis=1)]
            chunks.append(pts)
            owners.append(np.full(pts.shape[0], i, dtype=np.int64))
        points = np.concatenate(chunks) if chunks else np.empty((0, 3))
        owner = np.concatenate(owners) if owners else np.empty(0, dtype=np.int64)
        sd = self.signed_distance_per_primitive(points)
        sd[np.arange(points.shape[0]), owner] = np.inf
        return points[_rowmin(sd) > _EXPOSED_TOL_M]


# ---- primitive formulas --------------------------------------------------------------------------
def _components(local: F64, cylinder: bool) -> F64:
    """(..., 3) local coordinates -> the rounded-box components: a box's |x|, |y|, |z|; a
    cylinder's radial distance, |axial| and a zero (its half size is inf)."""
    if not cylinder:
        return np.abs(local)
    radial = np.hypot(local[..., 0], local[..., 1])
    return np.stack([radial, np.abs(local[..., 2]), np.zeros_like(radial)], axis=-1)


def _rounded_box(q: F64) -> F64:
    """Exact signed distance from components minus half sizes q (..., 3) (convex in the point)."""
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
    result: F64 = outside + np.minimum(np.max(q, axis=-1), 0.0)
    return result


def _sphere_segment(p0: F64, seg: F64, spheres: _Kind) -> F64:
    rel = spheres.centre_m[None] - p0[:, None, :]  # (M, S, 3)
    len2 = _dot(seg, seg)[:, None]
    t = np.clip(_dot(rel, seg[:, None, :]) / np.where(len2 > 0, len2, 1.0), 0.0, 1.0)
    closest = t[..., None] * seg[:, None, :] - rel
    result: F64 = np.linalg.norm(closest, axis=-1) - spheres.half_m[None, :, 0]
    return result


def _slab(o: F64, d: F64, half: F64) -> tuple[F64, F64]:
    """Interval of t where |o + t d| <= half, elementwise (empty as (inf, -inf))."""
    moving = np.abs(d) > 1e-15
    safe = np.where(moving, d, 1.0)
    t1, t2 = (-half - o) / safe, (half - o) / safe
    inside = np.abs(o) <= half
    lo = np.where(moving, np.minimum(t1, t2), np.where(inside, -np.inf, np.inf))
    hi = np.where(moving, np.maximum(t1, t2), np.where(inside, np.inf, -np.inf))
    return lo, hi


def _quadratic(a: F64, b: F64, c: F64) -> tuple[F64, F64]:
    """Interval of t where a t^2 + 2 b t + c <= 0 (a >= 0), empty as (inf, -inf)."""
    disc = b * b - a * c
    moving = a > 1e-15
    root = np.sqrt(np.maximum(disc, 0.0))
    safe = np.where(moving, a, 1.0)
    hit = moving & (disc >= 0.0)
    lo = np.where(hit, (-b - root) / safe, np.inf)
    hi = np.where(hit, (-b + root) / safe, -np.inf)
    still_inside = ~moving & (c <= 0.0)
    return np.where(still_inside, -np.inf, lo), np.where(still_inside, np.inf, hi)


def _plane_interval(o: F64, d: F64, k: _Kind) -> tuple[F64, F64]:
    height = _dot(o[:, None, :] - k.centre_m[None], k.vec[None])
    rate = _dot(d[:, None, :], k.vec[None])
    safe = np.where(rate != 0.0, rate, 1.0)
    t = -height / safe
    lo = np.where(rate < 0, t, np.where(rate > 0, -np.inf, np.where(height <= 0, -np.inf, np.inf)))
    hi = np.where(rate > 0, t, np.where(rate < 0, np.inf, np.where(height <= 0, np.inf, -np.inf)))
    return lo, hi


def _box_interval(o: F64, d: F64, k: _Kind) -> tuple[F64, F64]:
    ol = np.einsum("npj,pjk->npk", o[:, None, :] - k.centre_m[None], k.rot)
    dl = np.einsum("nj,pjk->npk", d, k.rot)
    lo, hi = _slab(ol, dl, k.half_m[None])
    lo_max: F64 = np.max(lo, axis=-1)
    hi_min: F64 = np.min(hi, axis=-1)
    return lo_max, hi_min


def _cylinder_interval(o: F64, d: F64, k: _Kind) -> tuple[F64, F64]:
    ol = np.einsum("npj,pjk->npk", o[:, None, :] - k.centre_m[None], k.rot)
    dl = np.einsum("nj,pjk->npk", d, k.rot)
    op, dp = ol[..., :2], dl[..., :2]
    r_lo, r_hi = _quadratic(_dot(dp, dp), _dot(op, dp), _dot(op, op) - k.half_m[None, :, 0] ** 2)
    a_lo, a_hi = _slab(ol[..., 2], dl[..., 2], k.half_m[None, :, 1])
    return np.maximum(r_lo, a_lo), np.minimum(r_hi, a_hi)


def _sphere_interval(o: F64, d: F64, k: _Kind) -> tuple[F64, F64]:
    rel = o[:, None, :] - k.centre_m[None]
    ones = np.ones(rel.shape[:2])
    return _quadratic(ones, _dot(rel, d[:, None, :]), _dot(rel, rel) - k.half_m[None, :, 0] ** 2)


_INTERVALS = {
    "plane": _plane_interval,
    "box": _box_interval,
    "cylinder": _cylinder_interval,
    "sphere": _sphere_interval,
}


def _search_boxes_cylinders(p0: F64, seg: F64, boxes: _Kind, cyls: _Kind) -> tuple[F64, F64]:
    """Minimum over s in [0, 1] of the signed distance from p0 + s seg (M, 3) to each box and
    cylinder: (M, B) and (M, C).

    Both are "rounded box" distances of three components, each the norm of an affine function
    of s: a box's |local x|, |local y|, |local z|; a cylinder's radial distance, |axial|, and
    an unused third (half size inf). In the local frame (``rot``), so one search does both.
    """
    m = p0.shape[0]
    parts = []
    for k in (boxes, cyls):
        l0 = np.einsum("mpj,pjk->kmp", p0[:, None, :] - k.centre_m[None], k.rot).reshape(3, -1)
        ld = np.einsum("mj,pjk->kmp", seg, k.rot).reshape(3, -1)
        parts.append((l0, ld, np.repeat(k.half_m.T[:, None, :], m, axis=1).reshape(3, -1)))
    (b0, bd, bh), (c0, cd, ch) = parts
    zero = np.zeros_like(c0[0])
    a = np.concatenate([b0, [c0[0], c0[2], zero]], axis=1)
    b = np.concatenate([bd, [cd[0], cd[2], zero]], axis=1)
    c = np.concatenate([np.zeros_like(b0), [c0[1], zero, zero]], axis=1)
    d = np.concatenate([np.zeros_like(bd), [cd[1], zero, zero]], axis=1)
    half = np.concatenate([bh, ch], axis=1)
    length = float(np.max(np.linalg.norm(seg, axis=1), initial=0.0))
    best = _grid_minimize(a, b, c, d, half, length)
    nb = b0.shape[1]
    return best[:nb].reshape(m, boxes.index.size), best[nb:].reshape(m, cyls.index.size)


def _grid_minimize(a: F64, b: F64, c: F64, d: F64, half: F64, length_m: float) -> F64:
    """Minimize f(s) = rounded-box distance of x_i(s) = hypot(a_i + s b_i, c_i + s d_i) with
    half sizes half_i (all (3, G)) over s in [0, 1], for G convex problems at once.

    Each round samples the bracket at ``_SEARCH_POINTS`` points and keeps the two intervals
    around the best sample (a convex function's minimum lies there), shrinking the bracket by
    (points - 1) / 2 per round until it is under ``_SEARCH_TOL_M`` along the segment.
    """
    last = _SEARCH_POINTS - 1
    rounds = 1 + max(0, math.ceil(math.log(max(length_m, _SEARCH_TOL_M) / _SEARCH_TOL_M, last / 2)))
    a, b, c, d, half = (x[:, :, None] for x in (a, b, c, d, half))
    grid = np.linspace(0.0, 1.0, _SEARCH_POINTS)[None, :]
    n = a.shape[1]
    lo, width = np.zeros((n, 1)), np.ones((n, 1))
    rows = np.arange(n)
    best = np.full(n, np.inf)
    for _ in range(rounds):
        s = lo + width * grid
        u, v = a + s * b, c + s * d
        q = np.sqrt(u * u + v * v) - half  # np.hypot is several times slower here
        qp = np.maximum(q, 0.0)
        f = np.sqrt(np.sum(qp * qp, axis=0)) + np.minimum(np.max(q, axis=0), 0.0)
        j = np.argmin(f, axis=1)
        best = f[rows, j]
        step = width[:, 0] / last
        j_lo = np.maximum(j - 1, 0)
        lo = (lo[:, 0] + step * j_lo)[:, None]
        width = (step * (np.minimum(j + 1, last) - j_lo))[:, None]
    return best


# ---- surface sampling ----------------------------------------------------------------------------
_MAX_SURFACE_POINTS = 2_000_000


def _lattice(length_m: float, spacing_m: float, rng: np.random.Generator) -> F64:
    """Evenly spaced positions in (0, length) at most ``spacing_m`` apart, randomly offset."""
    n = max(1, math.ceil(length_m / spacing_m))
    if n > _MAX_SURFACE_POINTS:
        raise ValueError("too many surface points: raise spacing_m or shrink the bounds")
    result: F64 = (np.arange(n, dtype=np.float64) + float(rng.uniform())) * (length_m / n)
    return result


def _perp_basis(axis: F64) -> tuple[F64, F64]:
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(axis, helper)
    u = u / float(np.linalg.norm(u))
    return u, np.cross(axis, u)


def _grid2(a: F64, b: F64) -> tuple[F64, F64]:
    aa, bb = np.meshgrid(a, b, indexing="ij")
    return aa.ravel(), bb.ravel()


def _surface_points(
    prim: Primitive, spacing_m: float, lo: F64, hi: F64, rng: np.random.Generator
) -> F64:
    """Lattice points on one primitive's whole surface (a plane: the part over the bounds)."""
    c = np.asarray(prim.centre_m, dtype=np.float64)
    if prim.kind == "plane":
        u, v = _perp_basis(_unit(prim.normal, "normal"))
        corners = np.array(np.meshgrid(*zip(lo, hi, strict=True))).reshape(3, -1).T - c
        cu, cv = corners @ u, corners @ v
        gu, gv = _grid2(
            cu.min() + _lattice(float(np.ptp(cu)), spacing_m, rng),
            cv.min() + _lattice(float(np.ptp(cv)), spacing_m, rng),
        )
        return c + gu[:, None] * u + gv[:, None] * v
    if prim.kind == "box":
        h = np.asarray(prim.half_extents_m, dtype=np.float64)
        faces = []
        for a in range(3):
            b, e = (a + 1) % 3, (a + 2) % 3
            gb, ge = _grid2(_lattice(2 * h[b], spacing_m, rng), _lattice(2 * h[e], spacing_m, rng))
            for sign in (-1.0, 1.0):
                local = np.empty((gb.size, 3))
                local[:, a], local[:, b], local[:, e] = sign * h[a], gb - h[b], ge - h[e]
                faces.append(local)
        return c + np.concatenate(faces) @ _yaw(prim.yaw_rad).T
    if prim.kind == "cylinder":
        axis = _unit(prim.axis, "axis")
        u, v = _perp_basis(axis)
        r, hl = prim.radius_m, prim.half_length_m
        theta, z = _grid2(
            _lattice(2 * math.pi * r, spacing_m, rng) / r, _lattice(2 * hl, spacing_m, rng) - hl
        )
        side = np.column_stack([r * np.cos(theta), r * np.sin(theta), z])
        gx, gy = _grid2(_lattice(2 * r, spacing_m, rng) - r, _lattice(2 * r, spacing_m, rng) - r)
        disc = np.hypot(gx, gy) <= r
        caps = [np.column_stack([gx[disc], gy[disc], np.full(disc.sum(), z0)]) for z0 in (-hl, hl)]
        local = np.concatenate([side, *caps])
        return c + local[:, :1] * u + local[:, 1:2] * v + local[:, 2:] * axis
    r = prim.radius_m
    n = max(1, math.ceil(4 * math.pi * r * r / spacing_m**2))
    i = np.arange(n) + 0.5
    polar = np.arccos(1.0 - 2.0 * i / n)
    azimuth = math.pi * (1.0 + math.sqrt(5.0)) * i + rng.uniform(0.0, 2 * math.pi)
    dirs = np.column_stack(
        [np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth), np.cos(polar)]
    )
    return c + r * dirs


def capsule_clearance_brute_force(
    world: SimWorld, p0_m: F64, p1_m: F64, radius_m: F64, *, samples: int = 20001
) -> F64:
    """Reference for :meth:`SimWorld.capsule_clearance`: exact point distances at ``samples``
    evenly spaced points on each axis segment. Never below the exact clearance, and above it
    by at most ``segment length / (2 (samples - 1))`` (the distance is 1-Lipschitz)."""
    p0 = np.asarray(p0_m, dtype=np.float64).reshape(-1, 3)
    p1 = np.asarray(p1_m, dtype=np.float64).reshape(-1, 3)
    r = np.asarray(radius_m, dtype=np.float64).reshape(-1)
    s = np.linspace(0.0, 1.0, samples)[:, None]
    out = np.empty(p0.shape[0])
    for i in range(p0.shape[0]):
        pts = p0[i] + s * (p1[i] - p0[i])
        out[i] = float(np.min(world.signed_distance(pts))) - r[i]
    return out

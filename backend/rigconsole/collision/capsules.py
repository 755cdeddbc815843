"""The arm's capsule model on the DH chain, exact segment distances and self-clearance.

A capsule is the set of points within ``radius_m`` of its axis segment p0..p1. Each capsule is
fixed to one DH frame (``Capsule.link``; 0 = base). :meth:`CapsuleModel.segments` places every
axis segment in the base frame for a batch of configurations; the world checks
(:mod:`rigconsole.collision.clearance`) and the self-collision check below work on those
segments.

Shapes: ``...`` is any batch shape of configurations, ``C`` the number of capsules, ``P`` the
number of self-collision pairs. All coordinates are metres in the base frame.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from rigconsole.config import ArmConfig
from rigconsole.kinematics.arm import ArmKinematics

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

# segments shorter than this (squared, m^2) are treated as points: the parameter of the
# closest point is 0 instead of a division by ~0
_DEGENERATE_M2 = 1e-24


class CapsuleModel:
    """The configured capsules of the arm, as arrays, placed by forward kinematics.

    Attributes:
        names: capsule names, in config order (the index used everywhere below).
        groups: each capsule's self-collision group.
        link: (C,) DH frame each capsule is fixed to.
        p0_link_m, p1_link_m: (C, 3) segment ends in the capsule's own frame.
        radius_m: (C,) capsule radii.
        world_mask: (C,) True for capsules checked against the world (the base is not).
        self_pairs: (P, 2) capsule index pairs checked against each other, from
            ``ArmConfig.self_collision_groups`` (every capsule of the first group against
            every capsule of the second).
    """

    def __init__(self, arm: ArmConfig, kin: ArmKinematics) -> None:
        self._kin = kin
        caps = arm.capsules
        self.names: tuple[str, ...] = tuple(c.name for c in caps)
        self.groups: tuple[str, ...] = tuple(c.group for c in caps)
        self.link: I64 = np.array([c.link for c in caps], dtype=np.int64)
        self.p0_link_m: F64 = np.array([c.p0_m for c in caps], dtype=np.float64).reshape(-1, 3)
        self.p1_link_m: F64 = np.array([c.p1_m for c in caps], dtype=np.float64).reshape(-1, 3)
        self.radius_m: F64 = np.array([c.radius_m for c in caps], dtype=np.float64)
        self.world_mask: NDArray[np.bool_] = np.array([c.world_check for c in caps], dtype=bool)
        pairs: list[tuple[int, int]] = []
        for group_a, group_b in arm.self_collision_groups:
            for i, gi in enumerate(self.groups):
                for j, gj in enumerate(self.groups):
                    pair = (min(i, j), max(i, j))
                    if gi == group_a and gj == group_b and i != j and pair not in pairs:
                        pairs.append(pair)
        self.self_pairs: I64 = np.array(pairs, dtype=np.int64).reshape(-1, 2)

    @property
    def n_capsules(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """Index of the capsule called ``name`` (ValueError if there is none)."""
        return self.names.index(name)

    def segments(self, q_rad: F64) -> tuple[F64, F64]:
        """Axis segments in the base frame: q (..., 5) -> (p0_m (..., C, 3), p1_m (..., C, 3))."""
        T_base_frame = self._kin.frames(np.asarray(q_rad, dtype=np.float64))
        T_base_cap = T_base_frame[..., self.link, :, :]  # (..., C, 4, 4)
        R = T_base_cap[..., :3, :3]
        t = T_base_cap[..., :3, 3]
        p0 = np.einsum("...ij,...j->...i", R, self.p0_link_m) + t
        p1 = np.einsum("...ij,...j->...i", R, self.p1_link_m) + t
        return np.ascontiguousarray(p0), np.ascontiguousarray(p1)

    def self_clearance(self, p0_m: F64, p1_m: F64) -> tuple[F64, I64]:
        """Minimum surface-to-surface clearance over ``self_pairs`` (negative when overlapping).

        p0_m, p1_m: (..., C, 3) from :meth:`segments`. Returns (clearance_m (...,),
        pair_index (...,)) with pair_index into ``self_pairs``; +inf and -1 without pairs.
        """
        p0 = np.asarray(p0_m, dtype=np.float64)
        p1 = np.asarray(p1_m, dtype=np.float64)
        batch = p0.shape[:-2]
        if len(self.self_pairs) == 0:
            return np.full(batch, np.inf), np.full(batch, -1, dtype=np.int64)
        i, j = self.self_pairs[:, 0], self.self_pairs[:, 1]
        dist = segment_segment_distance(p0[..., i, :], p1[..., i, :], p0[..., j, :], p1[..., j, :])
        clear = dist - self.radius_m[i] - self.radius_m[j]  # (..., P)
        k = np.argmin(clear, axis=-1)
        best = np.take_along_axis(clear, k[..., None], axis=-1)[..., 0]
        return best, k.astype(np.int64)


def point_segment_distance(p_m: F64, a_m: F64, b_m: F64) -> F64:
    """Exact distance from points to segments a..b, broadcast: (..., 3) -> (...)."""
    p, a, b = (np.asarray(x, dtype=np.float64) for x in (p_m, a_m, b_m))
    d = b - a
    dd = np.einsum("...i,...i->...", d, d)
    w = p - a
    num = np.einsum("...i,...i->...", w, d)
    zeros = np.zeros(np.broadcast_shapes(num.shape, dd.shape))
    t = np.clip(np.divide(num, dd, out=zeros, where=dd > _DEGENERATE_M2), 0.0, 1.0)
    e = w - t[..., None] * d
    out: F64 = np.sqrt(np.einsum("...i,...i->...", e, e))
    return out


def segment_segment_distance(a0_m: F64, a1_m: F64, b0_m: F64, b1_m: F64) -> F64:
    """Exact distance between segments a0..a1 and b0..b1, broadcast: (..., 3) -> (...).

    The squared distance between s(u) = a0 + u (a1 - a0) and r(v) = b0 + v (b1 - b0) is a
    convex quadratic on the unit square, so its minimum is either the unconstrained critical
    point (when that lies inside the square and is unique) or on the square's boundary, where it
    is one of the four end-point-to-segment distances. Taking the minimum of those five
    candidates is exact, including parallel and degenerate (point-like) segments.
    """
    a0, a1, b0, b1 = (np.asarray(x, dtype=np.float64) for x in (a0_m, a1_m, b0_m, b1_m))
    edges = np.minimum(
        np.minimum(point_segment_distance(a0, b0, b1), point_segment_distance(a1, b0, b1)),
        np.minimum(point_segment_distance(b0, a0, a1), point_segment_distance(b1, a0, a1)),
    )
    d1, d2, r = a1 - a0, b1 - b0, a0 - b0
    a = np.einsum("...i,...i->...", d1, d1)
    e = np.einsum("...i,...i->...", d2, d2)
    b = np.einsum("...i,...i->...", d1, d2)
    c = np.einsum("...i,...i->...", d1, r)
    f = np.einsum("...i,...i->...", d2, r)
    det = a * e - b * b
    # the critical point is unique only for non-parallel, non-degenerate segments
    ok = det > 1e-12 * np.maximum(a * e, _DEGENERATE_M2)
    safe = np.where(ok, det, 1.0)
    u = (b * f - c * e) / safe
    v = (a * f - b * c) / safe
    inside = ok & (u > 0) & (u < 1) & (v > 0) & (v < 1)
    gap = r + u[..., None] * d1 - v[..., None] * d2
    interior = np.sqrt(np.einsum("...i,...i->...", gap, gap))
    out: F64 = np.where(inside, np.minimum(interior, edges), edges)
    return out

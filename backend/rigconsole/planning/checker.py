"""Is a configuration, or a straight joint-space edge, clear? Against one world snapshot.

Edge resolution. Along a straight joint-space edge q(t) = qa + t (qb - qa), a point of a
capsule axis moves with speed at most sum_i |dq_i/dt| * r_i, where r_i bounds its distance from
joint i's axis. :func:`travel_weights` gives such bounds R_i for every capsule point (from the
DH table and the capsule ends, whatever the configuration), so no capsule point moves more
than ``travel_m(dq) = sum_i R_i |dq_i|`` along the edge. Sampling the edge at
``n = ceil(travel_m / resolution_m)`` equal steps means no capsule point moves more than
``resolution_m`` between two checked states; every state between them is within
``resolution_m / 2`` of one of them, so its world clearance is at least the checked clearance
minus ``resolution_m / 2`` (and self clearance, where both capsules move, minus
``resolution_m``). The checks therefore ask for the required clearance plus that slack, and an
edge that passes keeps the required clearance everywhere, not only at the samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from rigconsole.collision import CapsuleModel, CollisionWorld
from rigconsole.config import ArmConfig
from rigconsole.planning.kernels import segments_kernel, self_clear_kernel, self_clearance_kernel

F64 = NDArray[np.float64]
Bools = NDArray[np.bool_]


def travel_weights(arm: ArmConfig, capsules: CapsuleModel) -> F64:
    """R (5,): a bound on the distance of any capsule axis point from joint i's axis.

    Joint i turns about z of frame i-1. The origin of frame i lies |a_i| from that axis; each
    later frame origin adds at most hypot(a_j, d_j); a capsule end adds its distance from its
    own frame's origin. (Distance to the axis is convex along a segment: the ends bound it.)
    """
    a = np.array([row.a_m for row in arm.dh])
    d = np.array([row.d_m for row in arm.dh])
    reach = np.maximum(
        np.linalg.norm(capsules.p0_link_m, axis=1), np.linalg.norm(capsules.p1_link_m, axis=1)
    )
    out = np.zeros(5)
    for i in range(5):  # joint i+1 in DH numbering: axis z of frame i
        for c in range(capsules.n_capsules):
            link = int(capsules.link[c])
            if link < i + 1:
                continue  # this capsule does not move with joint i+1
            r = abs(a[i]) + sum(math.hypot(a[j], d[j]) for j in range(i + 1, link)) + reach[c]
            out[i] = max(out[i], r)
    return out


@dataclass(frozen=True)
class Margins:
    """Clearances a plan keeps (metres): to the world (points and floor) and to itself."""

    world_m: float
    self_m: float


class StateChecker:
    """Validity of configurations and edges against one :class:`CollisionWorld` snapshot."""

    def __init__(
        self,
        arm: ArmConfig,
        capsules: CapsuleModel,
        world: CollisionWorld,
        margins: Margins,
        resolution_m: float,
    ) -> None:
        self.capsules = capsules
        self.world = world
        self.margins = margins
        self.resolution_m = resolution_m
        self.q_min_rad = np.array([j.min_rad for j in arm.joints])
        self.q_max_rad = np.array([j.max_rad for j in arm.joints])
        self.weights = travel_weights(arm, capsules)
        self._a = np.array([row.a_m for row in arm.dh])
        self._alpha = np.array([row.alpha_rad for row in arm.dh])
        self._d = np.array([row.d_m for row in arm.dh])
        self._radius = capsules.radius_m
        self._mask = capsules.world_mask
        self._pairs = np.ascontiguousarray(capsules.self_pairs)
        self.states_checked = 0

    # ---- geometry ---------------------------------------------------------------------------
    def segments(self, q_rad: F64) -> tuple[F64, F64]:
        """(B, 5) -> capsule axis ends (B, C, 3) twice, compiled (same as CapsuleModel's)."""
        q = np.ascontiguousarray(np.asarray(q_rad, dtype=np.float64).reshape(-1, 5))
        n_caps = self.capsules.n_capsules
        p0 = np.empty((q.shape[0], n_caps, 3))
        p1 = np.empty((q.shape[0], n_caps, 3))
        segments_kernel(
            q,
            self._a,
            self._alpha,
            self._d,
            self.capsules.link,
            self.capsules.p0_link_m,
            self.capsules.p1_link_m,
            p0,
            p1,
        )
        return p0, p1

    def travel_m(self, dq_rad: F64) -> F64:
        """Bound on capsule-point travel for joint steps dq (..., 5) -> (...)."""
        out: F64 = np.abs(dq_rad) @ self.weights
        return out

    def self_clearance(self, q_rad: F64) -> F64:
        p0, p1 = self.segments(q_rad)
        out = np.empty(p0.shape[0])
        self_clearance_kernel(p0, p1, self._radius, self._pairs, out)
        return out

    # ---- validity ---------------------------------------------------------------------------
    def valid(self, q_rad: F64, *, slack: bool = True) -> Bools:
        """(B, 5) -> (B,) inside the limits, clear of the world and of itself.

        ``slack`` adds the between-samples allowance (see the module docstring); a lone state
        (a goal, a start) is checked without it.
        """
        q = np.asarray(q_rad, dtype=np.float64).reshape(-1, 5)
        self.states_checked += q.shape[0]
        res = self.resolution_m if slack else 0.0
        inside = np.all((q >= self.q_min_rad) & (q <= self.q_max_rad), axis=1)
        p0, p1 = self.segments(q)
        ok = self.world.clear_batch(
            p0, p1, self._radius, self.margins.world_m + res / 2, self._mask
        )
        ok &= inside
        self_ok = np.empty(q.shape[0], dtype=np.bool_)
        self_clear_kernel(p0, p1, self._radius, self._pairs, self.margins.self_m + res, self_ok)
        result: Bools = ok & self_ok
        return result

    def edge_samples(self, qa: F64, qb: F64) -> F64:
        """States along qa -> qb, no capsule point moving more than the resolution between two
        neighbours; both ends included: (n + 1, 5)."""
        n = max(1, math.ceil(float(self.travel_m(qb - qa)) / self.resolution_m))
        t = np.arange(0, n + 1)[:, None] / n
        out: F64 = qa + (qb - qa) * t
        return out

    def edge_free(self, qa: F64, qb: F64) -> bool:
        """The whole straight edge keeps the margins."""
        return bool(np.all(self.valid(self.edge_samples(qa, qb))))

    def edge_reach(self, qa: F64, qb: F64, *, chunk: int = 24) -> tuple[int, F64]:
        """How far along qa -> qb stays valid: (number of valid leading samples, samples).

        Checks in batches of ``chunk`` states from qa, stopping at the first batch that fails:
        a long "connect" edge usually fails early, and need not be checked to its end.
        """
        samples = self.edge_samples(qa, qb)
        for start in range(0, len(samples), chunk):
            ok = self.valid(samples[start : start + chunk])
            bad = np.flatnonzero(~ok)
            if len(bad):
                return start + int(bad[0]), samples
        return len(samples), samples

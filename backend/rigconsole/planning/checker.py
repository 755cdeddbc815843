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
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rigconsole.collision import CapsuleModel, CollisionWorld
from rigconsole.collision.self_fast import self_clearance_batch
from rigconsole.config import ArmConfig
from rigconsole.planning.kernels import (
    EDGE_COARSE,
    EDGE_FORWARD,
    alpha_trig_kernel,
    edge_kernel,
    segments_kernel,
    self_clear_kernel,
)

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
    """Validity of configurations and edges against one :class:`CollisionWorld` snapshot.

    Edges go through one compiled call each (``fast``, kernels.edge_kernel), which gives the
    same answers as checking every sample with :meth:`valid` (``edge_*_reference``, kept as
    the reference the tests compare against). The compiled path writes into this checker's
    scratch arrays: use one checker per thread.
    """

    def __init__(
        self,
        arm: ArmConfig,
        capsules: CapsuleModel,
        world: CollisionWorld,
        margins: Margins,
        resolution_m: float,
        *,
        fast: bool = True,
    ) -> None:
        self.fast = fast  # False: every edge through :meth:`valid` (the reference)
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
        self._qmin = np.ascontiguousarray(self.q_min_rad, dtype=np.float64)
        self._qmax = np.ascontiguousarray(self.q_max_rad, dtype=np.float64)
        self._link = np.ascontiguousarray(capsules.link, dtype=np.int64)
        self._p0l = np.ascontiguousarray(capsules.p0_link_m, dtype=np.float64)
        self._p1l = np.ascontiguousarray(capsules.p1_link_m, dtype=np.float64)
        self._radius_c = np.ascontiguousarray(self._radius, dtype=np.float64).copy()
        self._mask_c = np.ascontiguousarray(self._mask, dtype=np.bool_).copy()
        self._qbuf = np.empty((1, 5))
        self._frames = np.empty((6, 3, 4))
        self._mid = np.empty((capsules.n_capsules, 3))
        self._half = np.empty(capsules.n_capsules)
        self._ca, self._sa = np.empty(5), np.empty(5)
        alpha_trig_kernel(self._alpha, self._ca, self._sa)
        self._p0buf = np.empty((1, capsules.n_capsules, 3))
        self._p1buf = np.empty((1, capsules.n_capsules, 3))
        self._okbuf = np.empty(1, dtype=np.bool_)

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
        return self_clearance_batch(p0, p1, self._radius, self._pairs)[0]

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

    def edge_count(self, qa: F64, qb: F64) -> int:
        """n: the edge qa -> qb is checked at n + 1 equally spaced states (ends included)."""
        return max(1, math.ceil(float(self.travel_m(qb - qa)) / self.resolution_m))

    def edge_samples(self, qa: F64, qb: F64) -> F64:
        """States along qa -> qb, no capsule point moving more than the resolution between two
        neighbours; both ends included: (n + 1, 5)."""
        n = self.edge_count(qa, qb)
        t = np.arange(0, n + 1)[:, None] / n
        out: F64 = qa + (qb - qa) * t
        return out

    def kernel_args(self) -> tuple[Any, ...]:
        """Everything ``kernels.edge_kernel`` takes after (qa, qb, n, mode), for this world
        snapshot, these margins (with the between-samples slack) and this thread's scratch:
        the compiled planner (fast_kernels.py) calls the edge kernel with it directly."""
        grid = self.world.grid
        floor = self.world.floor_z_m
        return (
            self._qmin, self._qmax, self._a, self._ca, self._sa, self._d, self._link,
            self._p0l, self._p1l, self._radius_c, self._mask_c, self._pairs,
            float(self.margins.world_m + self.resolution_m / 2),
            float(self.margins.self_m + self.resolution_m),
            grid.packed_m, grid.fnodes, grid.inodes, grid.scratch(),
            -math.inf if floor is None else float(floor), self.world.scene.params,
            self._qbuf, self._frames, self._p0buf, self._p1buf, self._okbuf, self._mid,
            self._half,
        )  # fmt: skip

    def _edge(self, qa: F64, qb: F64, n: int, mode: int) -> int:
        """The compiled whole-edge check (the same test as :meth:`valid` with slack, on the
        same samples as :meth:`edge_samples`): the invalid sample it found, or n + 1."""
        bad, checked = edge_kernel(
            np.ascontiguousarray(qa, dtype=np.float64),
            np.ascontiguousarray(qb, dtype=np.float64),
            n,
            mode,
            *self.kernel_args(),
        )
        self.states_checked += int(checked)
        return int(bad)

    def edge_free(self, qa: F64, qb: F64) -> bool:
        """The whole straight edge keeps the margins (coarse-to-fine, exits at a failure)."""
        if not self.fast:
            return self.edge_free_reference(qa, qb)
        n = self.edge_count(qa, qb)
        return self._edge(qa, qb, n, EDGE_COARSE) > n

    def edge_reach(self, qa: F64, qb: F64) -> tuple[int, F64]:
        """How far along qa -> qb stays valid: (number of valid leading samples, samples).

        Checks from qa, stopping at the first invalid sample: a long "connect" edge usually
        fails early, and need not be checked to its end.
        """
        if not self.fast:
            return self.edge_reach_reference(qa, qb)
        n_ok, _ = self.edge_reach_count(qa, qb)
        return n_ok, self.edge_samples(qa, qb)

    def edge_reach_count(self, qa: F64, qb: F64) -> tuple[int, int]:
        """:meth:`edge_reach` without building the samples: (valid leading samples, n); sample
        k is ``qa + (qb - qa) * (k / n)``, the same numbers as ``edge_samples(qa, qb)[k]``."""
        if not self.fast:
            n_ok, samples = self.edge_reach_reference(qa, qb)
            return n_ok, len(samples) - 1
        n = self.edge_count(qa, qb)
        return min(self._edge(qa, qb, n, EDGE_FORWARD), n + 1), n

    # ---- the reference: every edge through valid() ------------------------------------------
    def edge_free_reference(self, qa: F64, qb: F64) -> bool:
        """:meth:`edge_free` through :meth:`valid` on every sample at once."""
        return bool(np.all(self.valid(self.edge_samples(qa, qb))))

    def edge_reach_reference(self, qa: F64, qb: F64, *, chunk: int = 24) -> tuple[int, F64]:
        """:meth:`edge_reach` through :meth:`valid`, in batches of ``chunk`` states from qa."""
        samples = self.edge_samples(qa, qb)
        for start in range(0, len(samples), chunk):
            ok = self.valid(samples[start : start + chunk])
            bad = np.flatnonzero(~ok)
            if len(bad):
                return start + int(bad[0]), samples
        return len(samples), samples

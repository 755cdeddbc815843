"""RRT-Connect in joint space with whole-edge checks, then shortcutting.

Kuffner & LaValle's RRT-Connect: two trees, one from the start and one from the goal; each
round one tree extends a step towards a random configuration and the other tries to connect to
the new node. "Connect" checks the whole straight edge in one compiled call (checker.py: every
sample from the near end, stopping at the first invalid one) and keeps the valid prefix,
instead of one state per call.

Distances are the capsule-travel bound ``travel_m`` (metres a capsule point can move), so the
step size and the edge resolution are in the same unit. The first thing tried is the straight
edge start -> goal, which solves most open scenes at once.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from rigconsole.planning.checker import StateChecker

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


@dataclass
class RrtStats:
    iterations: int = 0
    nodes: int = 0
    states_checked: int = 0
    direct: bool = False  # the straight edge start -> goal was clear
    time_s: float = 0.0
    timed_out: bool = False
    node_limit: bool = False
    planner: str = "reference"  # "compiled": fast.py's search (what the plan service runs)


@dataclass
class _Tree:
    nodes: F64
    parent: I64
    n: int = 1

    @classmethod
    def rooted(cls, roots: list[F64], capacity: int) -> _Tree:
        """A forest: every root (parent -1) grows the same tree (e.g. every IK branch)."""
        nodes = np.empty((capacity + len(roots), 5))
        nodes[: len(roots)] = roots
        parent = np.full(capacity + len(roots), -1, dtype=np.int64)
        return cls(nodes, parent, len(roots))

    def nearest(self, q: F64, weights: F64) -> int:
        return int(np.argmin(np.abs(self.nodes[: self.n] - q) @ weights))

    def add(self, q: F64, parent: int) -> int:
        if self.n >= len(self.nodes):
            return -1
        self.nodes[self.n], self.parent[self.n] = q, parent
        self.n += 1
        return self.n - 1

    def path_to_root(self, i: int) -> list[F64]:
        out = []
        while i >= 0:
            out.append(self.nodes[i].copy())
            i = int(self.parent[i])
        return out


@dataclass
class RrtResult:
    path: list[F64] | None
    stats: RrtStats = field(default_factory=RrtStats)


def rrt_connect(
    checker: StateChecker,
    q_start: F64,
    goals: list[F64],
    *,
    step_m: float,
    time_budget_s: float,
    max_nodes: int,
    rng: np.random.Generator,
    start_chain: list[F64] | None = None,
    goal_chains: list[list[F64]] | None = None,
    try_direct: bool = True,
) -> RrtResult:
    """A path from start to one of ``goals`` (nearest first) whose every edge is clear, or None.

    The goal tree is rooted at every goal at once, so any IK branch may be the one reached.
    ``start_chain`` / ``goal_chains[i]``: checked chains of configurations leading out of the
    start / goal i (the tool's retreat, planner.py), grown into the trees before sampling.
    """
    t0 = time.perf_counter()
    stats = RrtStats()
    checked0 = checker.states_checked
    w = checker.weights
    for q_goal in goals if try_direct else []:
        if checker.edge_free(q_start, q_goal):
            stats.direct, stats.time_s = True, time.perf_counter() - t0
            stats.states_checked = checker.states_checked - checked0
            return RrtResult([q_start.copy(), q_goal.copy()], stats)
    trees = (_Tree.rooted([q_start], max_nodes), _Tree.rooted(goals, max_nodes))
    _seed(trees[0], [start_chain or []])
    _seed(trees[1], goal_chains or [])
    a, b = 0, 1
    path = None
    while True:
        stats.iterations += 1
        if time.perf_counter() - t0 > time_budget_s:
            stats.timed_out = True
            break
        q_rand = rng.uniform(checker.q_min_rad, checker.q_max_rad)
        new = _extend(trees[a], q_rand, checker, w, step_m, connect=False)
        if new == -2:
            stats.node_limit = True
            break
        if new >= 0:
            reached = _extend(trees[b], trees[a].nodes[new], checker, w, step_m, connect=True)
            if reached == -2:
                stats.node_limit = True
                break
            if reached >= 0 and np.array_equal(trees[b].nodes[reached], trees[a].nodes[new]):
                half_a = trees[a].path_to_root(new)[::-1]
                half_b = trees[b].path_to_root(reached)[1:]
                path = half_a + half_b if a == 0 else (half_b[::-1] + half_a[::-1])
                break
        a, b = b, a
    stats.nodes = trees[0].n + trees[1].n
    stats.time_s = time.perf_counter() - t0
    stats.states_checked = checker.states_checked - checked0
    return RrtResult(path, stats)


def _seed(tree: _Tree, chains: list[list[F64]]) -> None:
    """Grow chain i (checked edges) out of root i."""
    for root, chain in enumerate(chains):
        parent = root
        for q in chain:
            parent = tree.add(q, parent)


def _extend(
    tree: _Tree, q_to: F64, checker: StateChecker, w: F64, step_m: float, *, connect: bool
) -> int:
    """Grow ``tree`` towards q_to: one step (extend) or as far as is clear (connect).

    Returns the index of the last node added (q_to itself when reached), -1 if nothing was
    added, -2 when the tree is full.
    """
    near = tree.nearest(q_to, w)
    q_near = tree.nodes[near]
    dist = float(checker.travel_m(q_to - q_near))
    if dist < 1e-12:
        return near
    target = q_to if (connect or dist <= step_m) else q_near + (q_to - q_near) * (step_m / dist)
    n_ok, n = checker.edge_reach_count(q_near, target)
    if n_ok <= 1:  # sample 0 is q_near itself
        return -1
    if n_ok == n + 1:
        return _add(tree, target, near, checker, step_m, connect, q_near)
    # keep the valid prefix (connect), in steps no longer than step_m: the last valid sample
    # (exactly checker.edge_samples(q_near, target)[n_ok - 1])
    last = q_near + (target - q_near) * ((n_ok - 1) / n)
    return _add(tree, last, near, checker, step_m, connect, q_near)


def _add(
    tree: _Tree,
    q: F64,
    parent: int,
    checker: StateChecker,
    step_m: float,
    chain: bool,
    q_from: F64,
) -> int:
    """Add q under parent; a long connect edge is added as a chain of step_m pieces."""
    dist = float(checker.travel_m(q - q_from))
    pieces = max(1, math.ceil(dist / step_m)) if chain else 1
    idx = parent
    for k in range(1, pieces + 1):
        idx = tree.add(q_from + (q - q_from) * (k / pieces), idx)
        if idx < 0:
            return -2
    return idx


# ---- smoothing ---------------------------------------------------------------------------------
def path_length(path: list[F64] | F64) -> float:
    """Joint-space length (Euclidean, radians) of a polyline (K, 5)."""
    p = np.asarray(path, dtype=np.float64)
    return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1))) if len(p) > 1 else 0.0


def shortcut(
    checker: StateChecker, path: list[F64], *, rounds: int, rng: np.random.Generator
) -> list[F64]:
    """Greedy vertex shortcutting, then random shortcuts between points on the path's edges.

    Every replacement edge is checked whole, so the result stays clear.
    """
    pts = [p.copy() for p in path]
    # greedy: from each kept waypoint, jump to the farthest waypoint it sees directly
    out, i = [pts[0]], 0
    while i < len(pts) - 1:
        j = len(pts) - 1
        while j > i + 1 and not checker.edge_free(pts[i], pts[j]):
            j -= 1
        out.append(pts[j])
        i = j
    pts = out
    for _ in range(rounds):
        if len(pts) < 3:
            break
        pts = _random_shortcut(checker, pts, rng)
    return pts


def _random_shortcut(checker: StateChecker, pts: list[F64], rng: np.random.Generator) -> list[F64]:
    seg_len = checker.travel_m(np.diff(np.asarray(pts), axis=0))
    total = float(np.sum(seg_len))
    if total <= 0:
        return pts
    s1, s2 = np.sort(rng.uniform(0.0, total, 2))
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    i1 = int(np.searchsorted(cum, s1, side="right") - 1)
    i2 = int(np.searchsorted(cum, s2, side="right") - 1)
    if i1 >= i2 or i2 >= len(pts) - 1:
        return pts
    qa = pts[i1] + (pts[i1 + 1] - pts[i1]) * ((s1 - cum[i1]) / max(seg_len[i1], 1e-12))
    qb = pts[i2] + (pts[i2 + 1] - pts[i2]) * ((s2 - cum[i2]) / max(seg_len[i2], 1e-12))
    old = float(checker.travel_m(qa - pts[i1 + 1]) + checker.travel_m(pts[i2] - qb))
    old += float(np.sum(seg_len[i1 + 1 : i2]))
    if float(checker.travel_m(qb - qa)) >= old - 1e-9 or not checker.edge_free(qa, qb):
        return pts
    return [*pts[: i1 + 1], qa, qb, *pts[i2 + 1 :]]

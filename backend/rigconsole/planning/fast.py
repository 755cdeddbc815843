"""The compiled planner's Python side: buffers, the time budget, the path out of the trees,
and re-planning from a previous path. Drop-in for rrt.py's ``rrt_connect`` / ``shortcut``
(same arguments, same results' meaning), which stay as the reference the tests compare with.

The search runs in chunks of ``_CHUNK`` iterations so the time budget is checked between
them; the iterations themselves do not depend on the clock, so a seed gives the same plan
whenever it finishes within the budget.
"""

from __future__ import annotations

import time

import numpy as np
from numpy.typing import NDArray

from rigconsole.planning.checker import StateChecker
from rigconsole.planning.fast_kernels import (
    CONNECTED,
    FULL,
    RUNNING,
    ST_CHECKED,
    ST_ITER,
    ST_NODE_A,
    ST_NODE_B,
    VERIFIED,
    join_kernel,
    path_free_kernel,
    rrt_chunk,
    shortcut_kernel,
)
from rigconsole.planning.rrt import RrtResult, RrtStats
from rigconsole.planning.timing import time_path

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
_CHUNK = 64  # iterations between two looks at the clock (~0.1-1 ms)
GOAL_BIAS = 0.0  # measured: see README "Planner speed"; 0 keeps plain RRT-Connect
LAZY_STRIDE = 8  # search edges checked at every 8th state, path edges densely (lazy)


def _seed(rng: np.random.Generator) -> NDArray[np.uint64]:
    return np.array([int(rng.integers(0, 2**63))], dtype=np.uint64)


def _state() -> I64:
    return np.zeros(5, dtype=np.int64)


def _trees(
    q_start: F64, goals: list[F64], start_chain: list[F64], goal_chains: list[list[F64]],
    max_nodes: int,
) -> tuple[F64, I64, I64]:  # fmt: skip
    """Tree 0: the start and its chain; tree 1: every goal a root, chain i grown from root i."""
    cap = max_nodes + len(goals) + len(start_chain) + sum(len(c) for c in goal_chains) + 1
    nodes = np.zeros((2, cap, 5))
    parent = np.full((2, cap), -1, dtype=np.int64)
    nodes[0, 0] = q_start
    for i, q in enumerate(start_chain):
        nodes[0, i + 1], parent[0, i + 1] = q, i
    n1 = len(goals)
    nodes[1, :n1] = goals
    for root, chain in enumerate(goal_chains):
        prev = root
        for q in chain:
            nodes[1, n1], parent[1, n1] = q, prev
            prev, n1 = n1, n1 + 1
    return nodes, parent, np.array([1 + len(start_chain), n1], dtype=np.int64)


def _to_root(nodes: F64, parent: I64, i: int) -> list[F64]:
    out = []
    while i >= 0:
        out.append(nodes[i].copy())
        i = int(parent[i])
    return out


def rrt_connect_fast(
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
    goal_bias: float = GOAL_BIAS,
    lazy_stride: int = LAZY_STRIDE,
) -> RrtResult:
    """rrt.rrt_connect with the whole loop compiled (fast_kernels.rrt_chunk)."""
    t0 = time.perf_counter()
    stats = RrtStats(planner="compiled")
    checked0 = checker.states_checked
    for q_goal in goals if try_direct else []:
        if checker.edge_free(q_start, q_goal):
            stats.direct, stats.time_s = True, time.perf_counter() - t0
            stats.states_checked = checker.states_checked - checked0
            return RrtResult([q_start.copy(), q_goal.copy()], stats)
    chains = list(goal_chains or [])
    nodes, parent, count = _trees(q_start, goals, start_chain or [], chains, max_nodes)
    flags = np.full(parent.shape, VERIFIED, dtype=np.int64)  # the seeds' edges are checked
    seed, st = _seed(rng), _state()
    qa, qb, qr = np.empty(5), np.empty(5), np.empty(5)
    g = checker.kernel_args()
    res = checker.resolution_m
    w = np.ascontiguousarray(checker.weights)
    while True:
        status = rrt_chunk(nodes, parent, count, flags, len(goals), checker.q_min_rad,
                           checker.q_max_rad, w, float(step_m), res, int(lazy_stride),
                           float(goal_bias), _CHUNK, seed, st, qa, qb, qr, g)  # fmt: skip
        if status != RUNNING:
            break
        if time.perf_counter() - t0 > time_budget_s:
            stats.timed_out = True
            break
    path = None
    if status == CONNECTED:
        half_a = _to_root(nodes[0], parent[0], int(st[ST_NODE_A]))[::-1]
        half_b = _to_root(nodes[1], parent[1], int(st[ST_NODE_B]))[1:]
        path = half_a + half_b
    stats.node_limit = status == FULL
    stats.iterations = int(st[ST_ITER])
    stats.nodes = int(count[0] + count[1])
    checker.states_checked += int(st[ST_CHECKED])
    stats.states_checked = checker.states_checked - checked0
    stats.time_s = time.perf_counter() - t0
    return RrtResult(path, stats)


def shortcut_fast(
    checker: StateChecker, path: list[F64] | F64, *, rounds: int, rng: np.random.Generator
) -> list[F64]:
    """rrt.shortcut compiled (fast_kernels.shortcut_kernel)."""
    k = len(path)
    buf = np.zeros((k + rounds + 2, 5))
    buf[:k] = np.asarray(path, dtype=np.float64)
    tmp, cum = np.zeros_like(buf), np.zeros(len(buf))
    st = _state()
    m = shortcut_kernel(buf, k, int(rounds), np.ascontiguousarray(checker.weights),
                        checker.resolution_m, _seed(rng), st, tmp, cum, np.empty(5),
                        np.empty(5), checker.kernel_args())  # fmt: skip
    checker.states_checked += int(st[ST_CHECKED])
    return [q.copy() for q in buf[:m]]


def reuse_path(checker: StateChecker, q_start: F64, previous: F64) -> list[F64] | None:
    """Re-planning: a path from q_start along a previous plan's path (to the same goal), or
    None. q_start joins the previous path at its last waypoint that q_start reaches with a
    clear edge (from the goal end backwards: the shortest join), then every edge of the path
    from there on is checked again in this world (the map may have changed)."""
    prev = np.ascontiguousarray(previous, dtype=np.float64)
    w, res, st = np.ascontiguousarray(checker.weights), checker.resolution_m, _state()
    g = checker.kernel_args()
    q = np.ascontiguousarray(q_start, dtype=np.float64)
    try:
        i = int(join_kernel(q, prev, len(prev), w, res, st, g)) if len(prev) else -1
        tail = np.ascontiguousarray(prev[max(i, 0) :])
        ok = i >= 0 and bool(path_free_kernel(tail, len(tail), w, res, st, g))
    finally:
        checker.states_checked += int(st[ST_CHECKED])
    if not ok:
        return None
    return [q.copy(), *(p.copy() for p in tail)]


def warm_compiled(checker: StateChecker) -> None:
    """Compile (or load) the compiled planner's kernels (search, shortcuts, re-planning) and
    the timing's, on a tiny query: the first plan an operator asks for is not the slow one."""
    rng = np.random.default_rng(0)
    q0, q1 = np.zeros(5), np.full(5, 0.01)
    rrt_connect_fast(checker, q0, [q1], step_m=0.4, time_budget_s=1.0, max_nodes=100, rng=rng,
                     try_direct=False)  # fmt: skip
    shortcut_fast(checker, [q0, 0.5 * q1, q1], rounds=2, rng=rng)
    reuse_path(checker, q0, np.array([0.5 * q1, q1]))
    time_path([q0, q1], v_max_rad_s=np.ones(5), a_max_rad_s2=np.ones(5), jerk_time_s=0.05,
              dt_s=0.01)  # fmt: skip

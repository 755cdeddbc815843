"""The compiled planner (numba): RRT-Connect's whole loop and the shortcutting, calling the
whole-edge check (kernels.edge_kernel) directly, with a seeded generator of its own.

Every buffer is the caller's (fast.py allocates them once per plan): the kernels are compiled
without numba's reference counting, like the collision kernels, and allocate nothing. The
search is the same algorithm as rrt.py's reference (which the tests hold it to on solvability
and safety), with two changes measured to pay: a connect edge that reaches its target ends
exactly on it (so the trees meet whenever the edge is clear), and an optional goal bias.

- the generator: splitmix64 on one uint64 (``rng[0]``), so a plan is a function of its seed;
- nearest neighbour: brute force over the tree's contiguous (capacity, 5) rows in the capsule
  travel metric (the trees hold a few hundred nodes: a scan is ~1 us; see README);
- ``g``: ``StateChecker.kernel_args()``, everything the edge kernel takes after the edge.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from rigconsole.planning.kernels import EDGE_COARSE, EDGE_FORWARD, edge_kernel

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
U64 = NDArray[np.uint64]

_NO_NRT: dict[str, Any] = {"cache": True, "nogil": True, "error_model": "numpy", "_nrt": False}
_kernel: Any = numba.njit(**_NO_NRT)
_inline: Any = numba.njit(**_NO_NRT, inline="always")

# st (int64 state of a search, kept between chunks): see rrt_chunk
ST_ITER, ST_ACTIVE, ST_NODE_A, ST_NODE_B, ST_CHECKED = range(5)
RUNNING, CONNECTED, FULL = 0, 1, 2
VERIFIED, DEAD = 1, 2  # flags of a tree node: its edge from the parent is densely checked; cut
_GOLDEN = 0x9E3779B97F4A7C15


def _uniform_py(rng: U64) -> float:
    """splitmix64: the next double in [0, 1) from the state rng[0]."""
    z = rng[0] + np.uint64(_GOLDEN)
    rng[0] = z
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    return float(z >> np.uint64(11)) * (1.0 / 9007199254740992.0)


def _edge_py(qa: F64, qb: F64, n: int, mode: int, g: Any) -> tuple[int, int]:
    bad, checked = edge_kernel(qa, qb, n, mode, g[0], g[1], g[2], g[3], g[4], g[5], g[6], g[7],
                               g[8], g[9], g[10], g[11], g[12], g[13], g[14], g[15], g[16],
                               g[17], g[18], g[19], g[20], g[21], g[22], g[23], g[24], g[25],
                               g[26])  # fmt: skip
    return bad, checked


def _travel_py(qa: F64, qb: F64, w: F64) -> float:
    s = 0.0
    for j in range(5):
        s += abs(qb[j] - qa[j]) * w[j]
    return s


def _count_py(qa: F64, qb: F64, w: F64, res_m: float) -> int:
    """checker.edge_count: n, the edge is checked at n + 1 states."""
    n: int = max(1, math.ceil(_travel(qa, qb, w) / res_m))
    return n


def _nearest_py(nodes: F64, n: int, q: F64, w: F64, flags: I64) -> int:
    """The live node nearest q (brute force over the contiguous rows)."""
    best, k = math.inf, 0
    for i in range(n):
        if flags[i] & DEAD:
            continue
        s = 0.0
        for j in range(5):
            s += abs(nodes[i, j] - q[j]) * w[j]
        if s < best:
            best, k = s, i
    return k


def _extend_py(
    nodes: F64, parent: I64, count: I64, flags: I64, t: int, q_to: F64, connect: bool, w: F64,
    step_m: float, res_m: float, stride: int, qa: F64, qb: F64, st: I64, g: Any,
) -> tuple[int, bool]:  # fmt: skip
    """Grow tree t towards q_to: one step (extend) or as far as is clear (connect).

    ``stride`` > 1 (lazy): the edge is checked at every stride-th state only and its nodes
    are left unverified (:func:`_verify` checks them densely once they are on a path).
    Returns (index of the last node added, -1 if none, -2 when the tree is full; whether that
    node is q_to itself)."""
    tree = nodes[t]
    near = _nearest(tree, count[t], q_to, w, flags[t])
    for j in range(5):
        qa[j] = tree[near, j]
    dist = _travel(qa, q_to, w)
    if dist < 1e-12:
        return near, True
    f = 1.0 if (connect or dist <= step_m) else step_m / dist
    for j in range(5):
        qb[j] = q_to[j] if f == 1.0 else qa[j] + (q_to[j] - qa[j]) * f
    n = _count(qa, qb, w, res_m * stride)
    bad, checked = _edge(qa, qb, n, EDGE_FORWARD, g)
    st[ST_CHECKED] += checked
    n_ok = min(bad, n + 1)
    if n_ok <= 1:  # sample 0 is the near node itself
        return -1, False
    whole = n_ok == n + 1
    if not whole:  # the last valid sample, exactly as edge_samples computes it
        for j in range(5):
            qb[j] = qa[j] + (qb[j] - qa[j]) * ((n_ok - 1) / n)
    pieces = max(1, math.ceil(_travel(qa, qb, w) / step_m)) if connect else 1
    idx = near
    for k in range(1, pieces + 1):
        if count[t] >= tree.shape[0]:
            return -2, False
        i = count[t]
        for j in range(5):
            tree[i, j] = qb[j] if k == pieces else qa[j] + (qb[j] - qa[j]) * (k / pieces)
        parent[t, i] = idx
        flags[t, i] = VERIFIED if stride == 1 else 0
        count[t] += 1
        idx = i
    return idx, whole and f == 1.0


def _kill_py(parent: I64, flags: I64, n: int, i: int) -> None:
    """Cut node i and everything grown from it (a child's index is above its parent's)."""
    flags[i] |= DEAD
    for k in range(i + 1, n):
        if parent[k] >= 0 and flags[parent[k]] & DEAD:
            flags[k] |= DEAD


def _verify_py(
    nodes: F64, parent: I64, flags: I64, n: int, i: int, w: F64, res_m: float, st: I64,
    g: Any,
) -> bool:  # fmt: skip
    """Check densely every unverified edge from node i to its root; cut the first that fails."""
    while parent[i] >= 0:
        p = parent[i]
        if not flags[i] & VERIFIED:
            if not _edge_free(nodes[p], nodes[i], w, res_m, st, g):
                _kill(parent, flags, n, i)
                return False
            flags[i] |= VERIFIED
        i = p
    return True


def _rrt_chunk_py(
    nodes: F64, parent: I64, count: I64, flags: I64, n_goals: int, qmin: F64, qmax: F64,
    w: F64, step_m: float, res_m: float, stride: int, goal_bias: float, max_iter: int,
    rng: U64, st: I64, qa: F64, qb: F64, qr: F64, g: Any,
) -> int:  # fmt: skip
    """Up to max_iter more RRT-Connect rounds on trees 0 (start) and 1 (goals: roots
    0..n_goals-1). Returns RUNNING, CONNECTED (st[ST_NODE_A] in tree 0 meets st[ST_NODE_B]
    in tree 1) or FULL. Resumable: the search's state is in the arrays."""
    for _ in range(max_iter):
        st[ST_ITER] += 1
        a = st[ST_ACTIVE]
        if a == 0 and goal_bias > 0.0 and _uniform(rng) < goal_bias:
            root = min(int(_uniform(rng) * n_goals), n_goals - 1)
            for j in range(5):
                qr[j] = nodes[1, root, j]
        else:
            for j in range(5):
                qr[j] = qmin[j] + (qmax[j] - qmin[j]) * _uniform(rng)
        new, _ = _extend(nodes, parent, count, flags, a, qr, False, w, step_m, res_m, stride,
                         qa, qb, st, g)  # fmt: skip
        if new == -2:
            return FULL
        if new >= 0:
            for j in range(5):
                qr[j] = nodes[a, new, j]
            reached, met = _extend(nodes, parent, count, flags, 1 - a, qr, True, w, step_m,
                                   res_m, stride, qa, qb, st, g)  # fmt: skip
            if reached == -2:
                return FULL
            if reached >= 0 and met:
                i0, i1 = (new, reached) if a == 0 else (reached, new)
                ok0 = _verify(nodes[0], parent[0], flags[0], count[0], i0, w, res_m, st, g)
                if ok0 and _verify(nodes[1], parent[1], flags[1], count[1], i1, w, res_m, st, g):
                    st[ST_NODE_A], st[ST_NODE_B] = i0, i1
                    return CONNECTED
        st[ST_ACTIVE] = 1 - a
    return RUNNING


def _edge_free_py(qa: F64, qb: F64, w: F64, res_m: float, st: I64, g: Any) -> bool:
    n = _count(qa, qb, w, res_m)
    bad, checked = _edge(qa, qb, n, EDGE_COARSE, g)
    st[ST_CHECKED] += checked
    return bool(bad > n)


def _greedy_py(path: F64, k: int, out: F64, w: F64, res_m: float, st: I64, g: Any) -> int:
    """From each kept waypoint, jump to the farthest waypoint it sees directly: out[:m]."""
    for j in range(5):
        out[0, j] = path[0, j]
    m, i = 1, 0
    while i < k - 1:
        j = k - 1
        while j > i + 1 and not _edge_free(path[i], path[j], w, res_m, st, g):
            j -= 1
        for c in range(5):
            out[m, c] = path[j, c]
        m += 1
        i = j
    return m


def _point_on_py(path: F64, cum: F64, s: float, i: int, seg: float, out: F64) -> None:
    f = (s - cum[i]) / max(seg, 1e-12)
    for j in range(5):
        out[j] = path[i, j] + (path[i + 1, j] - path[i, j]) * f


def _shortcut_py(
    path: F64, k: int, rounds: int, w: F64, res_m: float, rng: U64, st: I64, tmp: F64,
    cum: F64, qa: F64, qb: F64, g: Any,
) -> int:  # fmt: skip
    """rrt.shortcut compiled: greedy vertex shortcutting, then ``rounds`` random shortcuts
    between points on the path's edges, each replacement edge checked whole. ``path`` (cap, 5)
    holds k waypoints and receives the result (returns its length); cap >= k + rounds + 1."""
    m: int = _greedy(path, k, tmp, w, res_m, st, g)
    for i in range(m):
        for j in range(5):
            path[i, j] = tmp[i, j]
    for _ in range(rounds):
        if m < 3:
            break
        cum[0] = 0.0
        for i in range(m - 1):
            cum[i + 1] = cum[i] + _travel(path[i], path[i + 1], w)
        total = cum[m - 1]
        if total <= 0.0:
            break
        s1, s2 = total * _uniform(rng), total * _uniform(rng)
        s1, s2 = min(s1, s2), max(s1, s2)
        i1, i2 = 0, 0
        while i1 < m - 1 and cum[i1 + 1] <= s1:
            i1 += 1
        while i2 < m - 1 and cum[i2 + 1] <= s2:
            i2 += 1
        if i1 >= i2 or i2 >= m - 1:
            continue
        _point_on(path, cum, s1, i1, cum[i1 + 1] - cum[i1], qa)
        _point_on(path, cum, s2, i2, cum[i2 + 1] - cum[i2], qb)
        old = _travel(qa, path[i1 + 1], w) + _travel(path[i2], qb, w) + cum[i2] - cum[i1 + 1]
        if _travel(qa, qb, w) >= old - 1e-9 or not _edge_free(qa, qb, w, res_m, st, g):
            continue
        # path[:i1+1], qa, qb, path[i2+1:m]
        tail = m - (i2 + 1)
        for i in range(tail):
            for j in range(5):
                tmp[i, j] = path[i2 + 1 + i, j]
        for j in range(5):
            path[i1 + 1, j], path[i1 + 2, j] = qa[j], qb[j]
        for i in range(tail):
            for j in range(5):
                path[i1 + 3 + i, j] = tmp[i, j]
        m = i1 + 3 + tail
    return m


def _path_free_py(path: F64, k: int, w: F64, res_m: float, st: I64, g: Any) -> bool:
    """Every edge of path[:k] keeps the margins (re-planning: the old path in a new world)."""
    ok = True
    i = 0
    while ok and i < k - 1:  # (numba compiles no generator into all())
        ok = _edge_free(path[i], path[i + 1], w, res_m, st, g)
        i += 1
    return ok


def _join_py(q: F64, path: F64, k: int, w: F64, res_m: float, st: I64, g: Any) -> int:
    """The last waypoint of path[:k] that q reaches with a clear edge (from the goal end
    backwards), or -1."""
    for i in range(k - 1, -1, -1):
        if _edge_free(q, path[i], w, res_m, st, g):
            return i
    return -1


_uniform = _inline(_uniform_py)
_edge = _inline(_edge_py)
_travel = _inline(_travel_py)
_count = _inline(_count_py)
_nearest = _inline(_nearest_py)
_extend = _inline(_extend_py)
_edge_free = _inline(_edge_free_py)
_greedy = _inline(_greedy_py)
_kill = _inline(_kill_py)
_verify = _inline(_verify_py)
_point_on = _inline(_point_on_py)
rrt_chunk = _kernel(_rrt_chunk_py)
shortcut_kernel = _kernel(_shortcut_py)
path_free_kernel = _kernel(_path_free_py)
join_kernel = _kernel(_join_py)
uniform_kernel = _kernel(_uniform_py)

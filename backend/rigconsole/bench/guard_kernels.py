"""Benchmark of the collision guard's kernels on synthetic scans of 1e3 .. 1e6 points.

Each size gets a wall + pipe + clutter cloud inside the arm's reach. The arm's segments are
computed first for ~1,000 random configurations within the joint limits (forward kinematics is
not timed); then every query is timed one call at a time through the public API the guard uses
(:meth:`CollisionWorld.clearance`), the old method (:func:`clearance_brute`) on fewer
configurations, and the planner's yes/no batch (:meth:`CollisionWorld.clear_batch`). The
compiled query is also timed alone, to show what the Python API adds.

Run: ``python -c "from rigconsole.bench.guard_kernels import run_kernels; import json;
[print(json.dumps(r)) for r in run_kernels()]"``
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator, Sequence

import numpy as np
from numpy.typing import NDArray

from rigconsole.collision import CapsuleModel, CollisionWorld, warmup
from rigconsole.collision.kernels import _clearance
from rigconsole.config import ArmConfig, load_config
from rigconsole.kinematics import ArmKinematics

F64 = NDArray[np.float64]

HORIZON_M = 0.10
BATCH_MARGIN_M = 0.02
N_CONFIGS = 1000
# the old method takes ~2 s per query at 1e6 points: fewer repetitions as the cloud grows
_OLD_REPS = {1_000: 200, 10_000: 50, 100_000: 10, 1_000_000: 3}


def scene_cloud(n_points: int, rng: np.random.Generator) -> F64:
    """(n, 3) points: a wall 0.6 m in front (50 %), a vertical pipe (20 %), boxes (30 %)."""
    n_wall, n_pipe = n_points // 2, n_points // 5
    n_box = n_points - n_wall - n_pipe
    wall = np.column_stack(
        [
            0.6 + rng.normal(0.0, 0.002, n_wall),
            rng.uniform(-0.6, 0.6, n_wall),
            rng.uniform(0.0, 0.9, n_wall),
        ]
    )
    phi = rng.uniform(0, 2 * math.pi, n_pipe)
    pipe = np.column_stack(
        [0.30 + 0.05 * np.cos(phi), -0.35 + 0.05 * np.sin(phi), rng.uniform(0.0, 0.9, n_pipe)]
    )
    return np.concatenate([wall, pipe, _boxes(n_box, rng)])


def _boxes(n_points: int, rng: np.random.Generator, n_boxes: int = 5) -> F64:
    """Points on the surfaces of random boxes standing on the floor within reach."""
    centre = np.column_stack(
        [rng.uniform(0.2, 0.5, n_boxes), rng.uniform(-0.4, 0.4, n_boxes), np.zeros(n_boxes)]
    )
    half = rng.uniform(0.03, 0.08, (n_boxes, 3))
    centre[:, 2] = half[:, 2]
    which = rng.integers(0, n_boxes, n_points)
    local = rng.uniform(-1.0, 1.0, (n_points, 3))
    face_axis = rng.integers(0, 3, n_points)
    local[np.arange(n_points), face_axis] = rng.choice([-1.0, 1.0], n_points)
    pts: F64 = centre[which] + local * half[which]
    return pts


def _percentile_us(samples_ns: Sequence[int], q: float) -> float:
    return float(np.percentile(np.asarray(samples_ns, dtype=np.float64), q)) / 1e3


def _time_queries(
    world: CollisionWorld, p0: F64, p1: F64, model: CapsuleModel, horizon_m: float
) -> list[int]:
    radius, mask = model.radius_m, model.world_mask
    times: list[int] = []
    for i in range(len(p0)):
        t0 = time.perf_counter_ns()
        world.clearance(p0[i], p1[i], radius, mask, horizon_m=horizon_m)
        times.append(time.perf_counter_ns() - t0)
    return times


def _time_compiled(world: CollisionWorld, p0: F64, p1: F64, model: CapsuleModel) -> list[int]:
    """The compiled query alone (0.1 m horizon), arguments prepared: what the API adds is
    argument checks and building the ClearanceResult."""
    grid = world.grid
    out, scratch = np.empty(model.n_capsules + 3), grid.scratch()
    args = (grid.packed_m, grid.fnodes, grid.inodes)
    radius, mask = model.radius_m, model.world_mask
    times: list[int] = []
    for i in range(len(p0)):
        t0 = time.perf_counter_ns()
        _clearance(*args, p0[i], p1[i], radius, mask, out, scratch, HORIZON_M, -math.inf)
        times.append(time.perf_counter_ns() - t0)
    return times


def _one_size(n_points: int, arm: ArmConfig, seed: int) -> dict[str, float | int]:
    rng = np.random.default_rng(seed)
    kin = ArmKinematics(arm)
    model = CapsuleModel(arm, kin)
    cloud = scene_cloud(n_points, rng)
    builds = [CollisionWorld.build(cloud, horizon_m=HORIZON_M) for _ in range(3)]
    world = builds[-1]
    q = rng.uniform(kin.q_min_rad, kin.q_max_rad, (N_CONFIGS, kin.n))
    p0, p1 = model.segments(q)  # forward kinematics, not timed
    radius, mask = model.radius_m, model.world_mask
    bounded = _time_queries(world, p0, p1, model, HORIZON_M)
    unbounded = _time_queries(world, p0, p1, model, math.inf)
    compiled = _time_compiled(world, p0, p1, model)
    reps = _OLD_REPS.get(n_points, max(3, min(200, 10_000_000 // max(n_points, 1) // 5)))
    old: list[int] = []
    max_err_m = 0.0
    for i in range(reps):
        t0 = time.perf_counter_ns()
        ref = world.clearance_brute(p0[i], p1[i], radius, mask)
        old.append(time.perf_counter_ns() - t0)
        fast = world.clearance(p0[i], p1[i], radius, mask, horizon_m=math.inf)
        max_err_m = max(max_err_m, abs(fast.clearance_m - ref.clearance_m))
    batch_ns = []
    for _ in range(7):
        t0 = time.perf_counter_ns()
        clear = world.clear_batch(p0, p1, radius, BATCH_MARGIN_M, mask)
        batch_ns.append(time.perf_counter_ns() - t0)
    within = [
        world.clearance(p0[i], p1[i], radius, mask).capsule_index >= 0 for i in range(len(p0))
    ]
    median_us = _percentile_us(bounded, 50)
    unbounded_median_us = _percentile_us(unbounded, 50)
    old_median_us = _percentile_us(old, 50)
    return {
        "n_points": n_points,
        "build_ms": round(float(np.median([w.build_s for w in builds])) * 1e3, 3),
        "median_us": round(median_us, 2),
        "p99_us": round(_percentile_us(bounded, 99), 2),
        "unbounded_median_us": round(unbounded_median_us, 2),
        "unbounded_p99_us": round(_percentile_us(unbounded, 99), 2),
        "old_median_us": round(old_median_us, 1),
        "old_reps": reps,
        "ratio_vs_old": round(old_median_us / median_us, 1),
        "ratio_unbounded_vs_old": round(old_median_us / unbounded_median_us, 1),
        "compiled_median_us": round(_percentile_us(compiled, 50), 2),
        "ratio_compiled_vs_old": round(old_median_us / _percentile_us(compiled, 50), 1),
        "batch1000_ms": round(float(np.median(batch_ns)) / 1e6, 3),
        "batch_clear_fraction": round(float(np.mean(clear)), 3),
        "within_horizon_fraction": round(float(np.mean(within)), 3),
        "max_err_vs_old_m": max_err_m,
        "fine_per_cell": world.grid.fine_per_cell,
    }


def run_kernels(
    sizes: Sequence[float] = (1e3, 1e4, 1e5, 1e6), seed: int = 0, arm: ArmConfig | None = None
) -> Iterator[dict[str, float | int]]:
    """Yield one JSON-able dict per cloud size (figures in ms and us; ratios old / fast)."""
    warmup()
    arm_config = arm if arm is not None else load_config().arm
    for i, size in enumerate(sizes):
        yield _one_size(int(size), arm_config, seed + i)

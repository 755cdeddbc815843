"""Shared fixtures. Test helpers live in tests/support (never imported by the product)."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))


def pytest_sessionstart(session: object) -> None:
    """Compile (or load from numba's on-disk cache) the guard's, the planner's and the map's
    kernels once, before any test: on a fresh clone the cache is cold (about a minute of
    compiling), and no test's own timeout should pay for that."""
    import numpy as np

    from rigconsole.clock import ManualClock
    from rigconsole.collision import CapsuleModel, WorldHolder, WorldSettings
    from rigconsole.collision import world as collision_world
    from rigconsole.collision.gaps import sampling_gap_m
    from rigconsole.config import load_config
    from rigconsole.control.guard import CollisionGuard
    from rigconsole.control.servo import ServoParams, ServoState
    from rigconsole.kinematics.arm import ArmKinematics
    from rigconsole.services.planner import warm_planner

    cfg = load_config()
    capsules = CapsuleModel(cfg.arm, ArmKinematics(cfg.arm))
    collision_world.warmup()
    g = cfg.guard
    holder = WorldHolder(WorldSettings(floor_z_m=g.floor_z_m, horizon_m=g.horizon_m))
    guard = CollisionGuard(g, capsules, holder, ManualClock())
    rest = ServoState(np.array(cfg.arm.named_poses["home"], dtype=np.float64), np.zeros(5))
    guard(rest, rest, np.zeros(5), ServoParams.from_config(cfg.arm, cfg.servo))
    warm_planner(cfg, capsules, holder.current())
    sampling_gap_m(np.random.default_rng(0).uniform(0, 1, (64, 3)), g.map_max_gap_m)
    from rigconsole.bench.plan_check import min_clearance_kernel  # the plans' brute force

    ends = np.zeros((1, capsules.n_capsules, 3))
    min_clearance_kernel(np.zeros((1, 3)), ends, ends + 0.1, capsules.radius_m,
                         capsules.world_mask, 0.0, 0.15)  # fmt: skip
    from rigconsole.mapping import ray_kernels

    ray_kernels.warmup()

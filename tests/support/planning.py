"""Planning scenes for tests and the benchmark's smaller cousins: worlds, maps, limits."""

from __future__ import annotations

import numpy as np

from rigconsole.collision import CapsuleModel, CollisionWorld
from rigconsole.config import load_config
from rigconsole.kinematics import ArmKinematics, IKError
from rigconsole.planning.checker import StateChecker
from rigconsole.planning.planner import Limits, margins_for
from rigconsole.planning.scenes import goal_region, scene_points

CFG = load_config()
KIN = ArmKinematics(CFG.arm)
CAPS = CapsuleModel(CFG.arm, KIN)
LIMITS = Limits(
    np.array([j.max_speed_rad_s for j in CFG.arm.joints]),
    np.array([j.max_accel_rad_s2 for j in CFG.arm.joints]),
    0.01,
)


def world_for(scene: str, spacing_m: float = 0.01, seed: int = 0) -> CollisionWorld:
    pts = scene_points(scene, spacing_m, np.random.default_rng(seed))
    return CollisionWorld.build(pts, floor_z_m=CFG.guard.floor_z_m, horizon_m=CFG.guard.horizon_m)


def checker_for(world: CollisionWorld) -> StateChecker:
    margins = margins_for(CFG.guard, CFG.planning)
    return StateChecker(CFG.arm, CAPS, world, margins, CFG.planning.edge_resolution_m)


def random_valid(checker: StateChecker, rng: np.random.Generator, n: int) -> np.ndarray:
    out: list[np.ndarray] = []
    while len(out) < n:
        q = rng.uniform(checker.q_min_rad, checker.q_max_rad, (64, 5))
        out.extend(q[checker.valid(q)])
    return np.array(out[:n])


def goal_set(scene: str, checker: StateChecker, rng: np.random.Generator) -> list[np.ndarray]:
    """The benchmark's goals: every valid IK branch of a TCP pose in the scene's goal region
    (through the window, into the shelf), or one random valid configuration."""
    region = goal_region(scene)
    if region is None:
        return [random_valid(checker, rng, 1)[0]]
    while True:
        p = rng.uniform(region.lo_m, region.hi_m)
        try:
            branches = KIN.ik_all(p, rng.uniform(*region.pitch_rad), rng.uniform(*region.roll_rad))
        except IKError:
            continue
        ok = [b for b in branches if bool(checker.valid(b[None])[0])]
        if ok:
            return ok

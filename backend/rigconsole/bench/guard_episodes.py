"""Guard episodes: the simulated arm driven by random jog sequences in both control modes at
all speed settings, with the guard on a ground-truth-sampled map, while the world's exact
geometry counts every tick in contact. Used by the test suite and ``rigconsole bench guard``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from rigconsole.clock import ManualClock
from rigconsole.collision import CapsuleModel, CollisionWorld, WorldHolder
from rigconsole.config import ConsoleConfig, load_config
from rigconsole.control.commands import Mode
from rigconsole.control.guard import CollisionGuard, GuardStatus
from rigconsole.control.loop import ServoLoop
from rigconsole.hardware.protocols import F64
from rigconsole.kinematics import ArmKinematics
from rigconsole.sim.arm import SimArm
from rigconsole.sim.world import SimWorld

MAP_SPACING_M = 0.01
MAP_BOUNDS_M = ((-0.8, -0.8, 0.0), (0.9, 0.8, 1.0))


@dataclass
class EpisodeStats:
    episodes: int = 0
    ticks: int = 0
    contacts: int = 0  # ticks with the arm inside the world's true geometry
    self_contacts: int = 0  # ticks with two guarded capsules overlapping
    min_true_clearance_m: float = math.inf
    min_true_self_clearance_m: float = math.inf
    guard_stops: int = 0
    wall_s: float = 0.0
    worst_episode: int = -1

    def as_dict(self) -> dict[str, float | int]:
        return {k: (round(v, 6) if isinstance(v, float) else v) for k, v in self.__dict__.items()}


@dataclass
class EpisodeEnv:
    cfg: ConsoleConfig
    clock: ManualClock
    world: SimWorld
    map_points_m: F64
    arm: SimArm
    loop: ServoLoop
    guard: CollisionGuard
    capsules: CapsuleModel
    kin: ArmKinematics
    stops: list[str] = field(default_factory=list)


def make_env(cfg: ConsoleConfig | None = None, seed: int = 0) -> EpisodeEnv:
    cfg = cfg or load_config()
    rng = np.random.default_rng(seed)
    clock = ManualClock()
    world = SimWorld(cfg.sim.world)
    pts = world.sample_surface_points(MAP_SPACING_M, *MAP_BOUNDS_M, rng)
    # the floor is the guard's exact plane; the map keeps what stands on it
    pts = pts[pts[:, 2] > 0.005]
    g = cfg.guard
    holder = WorldHolder(
        world=CollisionWorld.build(pts, floor_z_m=g.floor_z_m, horizon_m=g.horizon_m)
    )
    kin = ArmKinematics(cfg.arm)
    capsules = CapsuleModel(cfg.arm, kin)
    arm = SimArm(cfg.arm, clock)
    arm.initialize()
    arm.home()
    guard = CollisionGuard(g, capsules, holder, clock)
    loop = ServoLoop(cfg.arm, cfg.servo, arm, kin, clock, guard=guard)
    env = EpisodeEnv(cfg, clock, world, pts, arm, loop, guard, capsules, kin)
    guard.add_listener(
        lambda kind, msg, data: env.stops.append(kind) if kind == "guard_stop" else None
    )
    return env


def true_clearances(env: EpisodeEnv, q_rad: F64) -> tuple[float, float]:
    """(world, self) exact clearance of the arm's capsules at q."""
    p0, p1 = env.capsules.segments(q_rad)
    m = env.capsules.world_mask
    world = float(np.min(env.world.capsule_clearance(p0[m], p1[m], env.capsules.radius_m[m])))
    self_c, _ = env.capsules.self_clearance(p0, p1)
    return world, float(self_c)


def random_start(env: EpisodeEnv, rng: np.random.Generator) -> F64:
    """A configuration comfortably clear of the world and of itself."""
    g = env.cfg.guard
    for _ in range(10_000):
        q = rng.uniform(env.kin.q_min_rad, env.kin.q_max_rad)
        world, self_c = true_clearances(env, q)
        if world > g.base_margin_m + 0.02 and self_c > g.self_margin_m + 0.02:
            return q
    raise RuntimeError("no free start configuration found")


def run_episode(env: EpisodeEnv, rng: np.random.Generator, ticks: int, stats: EpisodeStats) -> None:
    env.arm.place(random_start(env, rng))
    env.loop.resync()
    t = 0
    while t < ticks:
        hold = int(rng.integers(5, 60))
        release = rng.random() < 0.3
        mode = Mode.XYZ if rng.random() < 0.5 else Mode.JOINT
        v = rng.uniform(-1, 1, 5) * (rng.random(5) < 0.7)
        env.loop.set_speed_level(int(rng.integers(0, len(env.cfg.servo.speed_levels))))
        for _ in range(min(hold, ticks - t)):
            if not release:
                env.loop.command_velocity(mode, tuple(float(x) for x in v), source="teleop")  # type: ignore[arg-type]
            env.clock.advance(env.loop.params.dt_s)
            env.loop.tick()
            world, self_c = true_clearances(env, env.arm.read_joints())
            stats.contacts += world < 0
            stats.self_contacts += self_c < 0
            if world < stats.min_true_clearance_m:
                stats.min_true_clearance_m, stats.worst_episode = world, stats.episodes
            stats.min_true_self_clearance_m = min(stats.min_true_self_clearance_m, self_c)
            t += 1
    stats.ticks += ticks
    stats.episodes += 1


def run_episodes(
    n: int, *, ticks: int = 150, seed: int = 0, env: EpisodeEnv | None = None
) -> EpisodeStats:
    env = env or make_env(seed=seed)
    rng = np.random.default_rng(seed)
    stats = EpisodeStats()
    t0 = time.perf_counter()
    env.stops.clear()
    for _ in range(n):
        run_episode(env, rng, ticks, stats)
    stats.guard_stops = len(env.stops)
    stats.wall_s = time.perf_counter() - t0
    return stats


__all__ = ["EpisodeStats", "GuardStatus", "make_env", "run_episodes"]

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
from rigconsole.collision import CapsuleModel, CollisionWorld, WorldHolder, WorldSettings
from rigconsole.config import ConsoleConfig, load_config
from rigconsole.control.commands import Mode
from rigconsole.control.guard import CollisionGuard, GuardStatus
from rigconsole.control.loop import ServoLoop
from rigconsole.hardware.protocols import F64
from rigconsole.kinematics import ArmKinematics
from rigconsole.mapping.uncertainty import map_inflation_m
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
    map_inflation_m: F64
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
    inflation = map_inflation_m(pts, g)  # the product's per-point uncertainty
    # the holder's settings keep the floor in every world a map swap builds (use_map)
    holder = WorldHolder(
        WorldSettings(floor_z_m=g.floor_z_m, horizon_m=g.horizon_m),
        world=CollisionWorld.build(
            pts, floor_z_m=g.floor_z_m, horizon_m=g.horizon_m, inflation_m=inflation
        ),
    )
    kin = ArmKinematics(cfg.arm)
    capsules = CapsuleModel(cfg.arm, kin)
    arm = SimArm(cfg.arm, clock)
    arm.initialize()
    arm.home()
    guard = CollisionGuard(g, capsules, holder, clock)
    loop = ServoLoop(cfg.arm, cfg.servo, arm, kin, clock, guard=guard)
    env = EpisodeEnv(cfg, clock, world, pts, arm, loop, guard, capsules, kin, inflation)
    guard.add_listener(
        lambda kind, msg, data: env.stops.append(kind) if kind == "guard_stop" else None
    )
    return env


def true_clearances(env: EpisodeEnv, q_rad: F64) -> tuple[F64, F64]:
    """Exact (world, self) clearance of the arm's capsules for configurations q (T, 5) -> (T,)."""
    q = np.atleast_2d(q_rad)
    p0, p1 = env.capsules.segments(q)
    m = env.capsules.world_mask
    n_caps = int(np.count_nonzero(m))
    radius = np.tile(env.capsules.radius_m[m], len(q))
    world = env.world.capsule_clearance(
        p0[:, m].reshape(-1, 3), p1[:, m].reshape(-1, 3), radius
    ).reshape(len(q), n_caps)
    self_c, _ = env.capsules.self_clearance(p0, p1)
    return np.min(world, axis=1), np.asarray(self_c)


def near_starts(env: EpisodeEnv, rng: np.random.Generator, n: int) -> F64:
    """n configurations a little outside the margin (0.5 to 6 cm beyond it in the world's true
    geometry), clear of themselves (n, 5). Candidates are screened on the map (fast), then
    confirmed against the true geometry."""
    g = env.cfg.guard
    world_map = env.guard.world.current()
    lo, hi = g.base_margin_m + 0.005, g.base_margin_m + 0.06
    found: list[F64] = []
    count = 0
    for _ in range(400):
        qs = rng.uniform(env.kin.q_min_rad, env.kin.q_max_rad, size=(512, 5))
        p0, p1 = env.capsules.segments(qs)
        mask, radius = env.capsules.world_mask, env.capsules.radius_m
        on_map = np.array(
            [
                world_map.clearance(a, b, radius, mask).clearance_m
                for a, b in zip(p0, p1, strict=True)
            ]
        )
        pick = qs[(on_map > lo - 0.005) & (on_map < hi + 0.005)]
        if len(pick) == 0:
            continue
        world, self_c = true_clearances(env, pick)
        ok = (world > lo) & (world < hi) & (self_c > g.self_margin_m + 0.01)
        found.append(pick[ok])
        count += int(np.count_nonzero(ok))
        if count >= n:
            return np.concatenate(found)[:n]
    raise RuntimeError("not enough start configurations near an obstacle")


def _towards_obstacle(env: EpisodeEnv, q: F64) -> tuple[float, ...]:
    """An xyz-mode command driving the TCP straight at the closest obstacle."""
    p0, p1 = env.capsules.segments(q)
    res = env.guard.world.current().clearance(
        p0, p1, env.capsules.radius_m, env.capsules.world_mask, horizon_m=math.inf
    )
    if res.point_m is None:
        return (0.0, 0.0, -1.0, 0.0, 0.0)
    d = np.asarray(res.point_m) - env.kin.tcp_m(q)
    d = d / max(float(np.max(np.abs(d))), 1e-9)
    return (float(d[0]), float(d[1]), float(d[2]), 0.0, 0.0)


def run_episode(
    env: EpisodeEnv, rng: np.random.Generator, ticks: int, stats: EpisodeStats, q0: F64
) -> None:
    """Start near an obstacle at q0; most segments drive straight at it, the rest are random
    jogs in either mode at a random speed setting, some released (the watchdog stops)."""
    env.arm.place(q0)
    env.loop.request_resync()
    measured = np.empty((ticks, 5))
    t = 0
    while t < ticks:
        hold = int(rng.integers(5, 40))
        pick = rng.random()
        release = pick < 0.15
        mode = Mode.XYZ if pick < 0.65 or rng.random() < 0.5 else Mode.JOINT
        if pick < 0.65:
            v = _towards_obstacle(env, env.arm.read_joints())
        else:
            v = tuple(float(x) for x in rng.uniform(-1, 1, 5) * (rng.random(5) < 0.7))
        env.loop.set_speed_level(int(rng.integers(0, len(env.cfg.servo.speed_levels))))
        for _ in range(min(hold, ticks - t)):
            if not release:
                env.loop.command_velocity(mode, v, source="teleop")  # type: ignore[arg-type]
            env.clock.advance(env.loop.params.dt_s)
            env.loop.tick()
            measured[t] = env.arm.read_joints()
            t += 1
    world, self_c = _truth_near(env, measured)
    stats.contacts += int(np.count_nonzero(world < 0))
    stats.self_contacts += int(np.count_nonzero(self_c < 0))
    if float(world.min()) < stats.min_true_clearance_m:
        stats.min_true_clearance_m, stats.worst_episode = float(world.min()), stats.episodes
    stats.min_true_self_clearance_m = min(stats.min_true_self_clearance_m, float(self_c.min()))
    stats.ticks += ticks
    stats.episodes += 1


# The map samples the true surfaces every MAP_SPACING_M, so no surface point is farther than
# MAP_SPACING_M / sqrt(2) from a map point: where the arm's clearance to the map exceeds
# TRUTH_BELOW_M, its true clearance exceeds TRUTH_BELOW_M - 0.0071 m > 0 and the costly exact
# check can be skipped. Every tick closer than that gets the exact check.
TRUTH_BELOW_M = 0.05


def _truth_near(env: EpisodeEnv, measured: F64) -> tuple[F64, F64]:
    p0, p1 = env.capsules.segments(measured)
    world_map = env.guard.world.current()
    mask, radius = env.capsules.world_mask, env.capsules.radius_m
    on_map = np.array(
        [world_map.clearance(a, b, radius, mask).clearance_m for a, b in zip(p0, p1, strict=True)]
    )
    world = np.full(len(measured), np.inf)
    near = on_map < TRUTH_BELOW_M
    self_c, _ = env.capsules.self_clearance(p0, p1)
    if np.any(near):
        world[near], _ = true_clearances(env, measured[near])
    return world, np.asarray(self_c)


def run_episodes(
    n: int, *, ticks: int = 150, seed: int = 0, env: EpisodeEnv | None = None
) -> EpisodeStats:
    env = env or make_env(seed=seed)
    rng = np.random.default_rng(seed)
    stats = EpisodeStats()
    t0 = time.perf_counter()
    env.stops.clear()
    for q0 in near_starts(env, rng, n):
        run_episode(env, rng, ticks, stats, q0)
    stats.guard_stops = len(env.stops)
    stats.wall_s = time.perf_counter() - t0
    return stats


__all__ = ["EpisodeStats", "GuardStatus", "make_env", "run_episodes"]

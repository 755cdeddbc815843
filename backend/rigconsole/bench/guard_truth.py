"""True-geometry guard episodes: what the guard cannot see, judged by the simulator's exact
world (sim/world.py), never by the guard's own map.

- ``unmapped``: no map, the operator never acknowledges; random jogs near the true obstacles.
  Counts contacts and every moving tick that was not a retreat from the known geometry.
- ``override``: override held the whole episode, driving at the obstacles, on the dense map
  and on thinned ones.
- ``sparse``: maps thinned to 25 % and 10 % of their points, at random and by skipping whole
  rows, normal guard.
- ``planner``: plans on a thinned map, executed through the guarded servo loop: the smallest
  true clearance along every executed path against the base margin.

Every map goes through the product's own uncertainty (mapping/uncertainty.py).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from rigconsole.bench.guard_episodes import (
    EpisodeEnv,
    _towards_obstacle,
    make_env,
    near_starts,
    true_clearances,
)
from rigconsole.control.commands import Mode
from rigconsole.control.guard import GuardStatus
from rigconsole.hardware.protocols import F64
from rigconsole.mapping.uncertainty import map_inflation_m
from rigconsole.planning.errors import PlanConflict, PlanRefused
from rigconsole.planning.planner import Limits, plan_motion

ROW_M = 0.01  # the ground-truth map's lattice: its rows are horizontal, 1 cm apart


@dataclass
class TruthStats:
    unmapped_episodes: int = 0
    unmapped_contacts: int = 0
    unmapped_moving_ticks: int = 0  # ticks the arm moved with no map (retreats only)
    # moving ticks closer to the known geometry than where the arm last stood still
    unmapped_not_retreat_ticks: int = 0
    override_episodes: int = 0
    override_contacts: int = 0
    min_true_clearance_override_m: float = math.inf
    sparse_episodes: int = 0
    sparse_contacts: int = 0
    min_true_clearance_sparse_m: float = math.inf
    planner_paths: int = 0
    planner_refused: int = 0
    planner_below_base_margin: int = 0
    min_true_clearance_planner_m: float = math.inf
    wall_s: float = 0.0

    @property
    def episodes(self) -> int:
        return self.unmapped_episodes + self.override_episodes + self.sparse_episodes

    def as_dict(self) -> dict[str, float | int]:
        out = {k: (round(v, 6) if isinstance(v, float) else v) for k, v in self.__dict__.items()}
        out["truth_episodes"] = self.episodes
        return out


def thinned(points_m: F64, fraction: float, how: str, rng: np.random.Generator) -> F64:
    """Keep ``fraction`` of the points: at random, or whole rows (every k-th 1 cm row)."""
    if how == "random":
        kept: F64 = points_m[rng.random(len(points_m)) < fraction]
        return kept
    every = round(1 / fraction)
    row = np.floor(points_m[:, 2] / ROW_M + 1e-6).astype(np.int64)
    rows: F64 = points_m[row % every == int(rng.integers(every))]
    return rows


def use_map(env: EpisodeEnv, points_m: F64) -> None:
    """The guard's world becomes this map, with the product's per-point uncertainty."""
    dense = points_m is env.map_points_m
    infl = env.map_inflation_m if dense else map_inflation_m(points_m, env.cfg.guard)
    env.guard.world.rebuild(points_m, inflation_m=infl)
    env.guard.reset()


def _episode(
    env: EpisodeEnv, rng: np.random.Generator, q0: F64, ticks: int, *, override: bool
) -> tuple[F64, F64, list[GuardStatus]]:
    """One episode from q0: drive at the closest obstacle of the true world, or random jogs;
    returns the measured joints and setpoints per tick (ticks, 5) and the statuses."""
    env.arm.place(q0)
    env.loop.request_resync()
    env.guard.reset()
    measured, setpoints, seen = np.empty((ticks, 5)), np.empty((ticks, 5)), []
    t = 0
    while t < ticks:
        hold = int(rng.integers(5, 30))
        pick = rng.random()
        mode = Mode.XYZ if pick < 0.6 else Mode.JOINT
        if pick < 0.6:
            v = _towards_obstacle(env, env.arm.read_joints())
        else:
            v = tuple(float(x) for x in rng.uniform(-1, 1, 5) * (rng.random(5) < 0.7))
        env.loop.set_speed_level(int(rng.integers(0, len(env.cfg.servo.speed_levels))))
        for _ in range(min(hold, ticks - t)):
            if override:
                env.guard.set_override(True, by="bench")  # held for the whole episode
            env.loop.command_velocity(mode, v, source="teleop")  # type: ignore[arg-type]
            env.clock.advance(env.loop.params.dt_s)
            env.loop.tick()
            measured[t] = env.arm.read_joints()
            setpoints[t] = env.loop.snapshot().setpoint_q_rad
            report = env.guard.report()
            seen.append(report.status if report else GuardStatus.CLEAR)
            t += 1
    if override:
        env.guard.set_override(False, by="bench")
    return measured, setpoints, seen


def _known_clearance(env: EpisodeEnv, q_rad: F64) -> F64:
    """The arm's clearance to the known geometry at each configuration (T,): the floor, and
    itself on the guard's one scale (self clearance + base margin - self margin)."""
    p0, p1 = env.capsules.segments(np.atleast_2d(q_rad))
    m = env.capsules.world_mask
    g = env.cfg.guard
    low = np.minimum(p0[:, m, 2], p1[:, m, 2]) - env.capsules.radius_m[m] - (g.floor_z_m or 0.0)
    self_c, _ = env.capsules.self_clearance(p0, p1)
    shifted = np.asarray(self_c) + g.base_margin_m - g.self_margin_m
    out: F64 = np.minimum(np.min(low, axis=1), shifted)
    return out


def run_unmapped(
    env: EpisodeEnv, starts: F64, ticks: int, rng: np.random.Generator, s: TruthStats
) -> None:
    use_map(env, np.zeros((0, 3)))
    for q0 in starts:
        measured, setpoints, _ = _episode(env, rng, q0, ticks, override=False)
        world, _ = true_clearances(env, measured)
        s.unmapped_contacts += int(np.count_nonzero(world < 0))
        prev = np.vstack([q0[None], setpoints[:-1]])
        moving = np.any(np.abs(setpoints - prev) > 1e-12, axis=1)
        s.unmapped_moving_ticks += int(np.count_nonzero(moving))
        if np.any(moving):  # a retreat keeps more than the clearance it started from at rest
            known, ref = _known_clearance(env, setpoints), float(_known_clearance(env, q0)[0])
            for k in range(len(known)):
                if not moving[k]:
                    ref = float(known[k])
                elif known[k] < ref - 1e-9:
                    s.unmapped_not_retreat_ticks += 1
        s.unmapped_episodes += 1


def run_override(env: EpisodeEnv, maps: list[F64], starts: F64, ticks: int,
                 rng: np.random.Generator, s: TruthStats) -> None:  # fmt: skip
    for k, q0 in enumerate(starts):
        if k % max(1, len(starts) // len(maps)) == 0:
            use_map(env, maps[(k // max(1, len(starts) // len(maps))) % len(maps)])
        measured, _, _ = _episode(env, rng, q0, ticks, override=True)
        world, _ = true_clearances(env, measured)
        s.override_contacts += int(np.count_nonzero(world < 0))
        s.min_true_clearance_override_m = min(s.min_true_clearance_override_m, float(world.min()))
        s.override_episodes += 1


def run_sparse(env: EpisodeEnv, maps: list[F64], starts: F64, ticks: int,
               rng: np.random.Generator, s: TruthStats) -> None:  # fmt: skip
    per = max(1, len(starts) // len(maps))
    for k, q0 in enumerate(starts):
        if k % per == 0:
            use_map(env, maps[(k // per) % len(maps)])
        measured, _, _ = _episode(env, rng, q0, ticks, override=False)
        world, _ = true_clearances(env, measured)
        s.sparse_contacts += int(np.count_nonzero(world < 0))
        s.min_true_clearance_sparse_m = min(s.min_true_clearance_sparse_m, float(world.min()))
        s.sparse_episodes += 1


def run_planner(
    env: EpisodeEnv, map_m: F64, n: int, rng: np.random.Generator, s: TruthStats
) -> None:
    """Plans between random configurations on a thinned map, executed under the guard."""
    use_map(env, map_m)
    cfg, p = env.cfg, env.loop.params
    limits = Limits(p.v_max_rad_s * 0.5, p.a_max_rad_s2 * 0.95, p.dt_s)
    world = env.guard.world.current()
    qs = rng.uniform(env.kin.q_min_rad, env.kin.q_max_rad, size=(40 * n, 5))
    truth, self_c = true_clearances(env, qs)
    ok = qs[(truth > cfg.guard.base_margin_m + 0.08) & (self_c > cfg.guard.self_margin_m + 0.03)]
    for i in range(min(n, len(ok) // 2)):
        q_start, q_goal = ok[2 * i], ok[2 * i + 1]
        try:
            planned = plan_motion(cfg.arm, cfg.guard, cfg.planning, env.capsules, world, q_start,
                                  [q_goal], limits, rng=rng, kin=env.kin)  # fmt: skip
        except (PlanRefused, PlanConflict):
            s.planner_refused += 1
            continue
        env.arm.place(q_start)
        env.loop.request_resync()
        env.guard.reset()
        env.loop.command_trajectory(planned.timed.q_rad)
        measured = []
        for _ in range(len(planned.timed.q_rad) + 50):
            env.clock.advance(p.dt_s)
            env.loop.tick()
            measured.append(env.arm.read_joints())
            if env.loop.current_command() is None:
                break
        true_c, _ = true_clearances(env, np.array(measured))
        low = float(true_c.min())
        s.planner_paths += 1
        s.min_true_clearance_planner_m = min(s.min_true_clearance_planner_m, low)
        s.planner_below_base_margin += int(low < cfg.guard.base_margin_m)


def run_truth(episodes: int, *, ticks: int = 24, plans: int = 10, seed: int = 0,
              env: EpisodeEnv | None = None) -> TruthStats:  # fmt: skip
    """``episodes`` split over unmapped / override / sparse (1 : 1 : 2), then ``plans`` plans."""
    env = env or make_env(seed=seed)
    rng = np.random.default_rng(seed)
    stats = TruthStats()
    t0 = time.perf_counter()
    dense = env.map_points_m
    starts = near_starts(env, rng, episodes)  # screened on the dense map, confirmed by truth
    thin = [thinned(dense, f, how, rng) for f in (0.25, 0.1) for how in ("random", "rows")]
    q = max(1, episodes // 4)
    run_unmapped(env, starts[:q], ticks, rng, stats)
    run_override(env, [dense, *thin], starts[q : 2 * q], ticks, rng, stats)
    run_sparse(env, thin, starts[2 * q :], ticks, rng, stats)
    if plans:
        run_planner(env, thin[1], plans, rng, stats)
    use_map(env, dense)
    stats.wall_s = time.perf_counter() - t0
    return stats

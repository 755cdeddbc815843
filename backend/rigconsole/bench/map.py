"""``rigconsole bench map``: the live map against a moved obstacle, in the simulator's world
(sim/world.py, sim/range_sensor.py's beam model, bench/map_scans.py).

A main scan from the scan pose; the pipe moves 10 cm (+y); a local rescan of its old place.
Reported: the fraction of the pipe's stale points removed (main-scan points within 1.5 cm of
the old pipe and more than 2 cm from anything in the moved world), the fraction of still-true
points kept (within 1 cm of the moved world), guard stops in a fixed jog sequence towards the
pipe's old place with the map before and after the rescan (every stop there is false: the
sequence keeps far from the true geometry, which is checked), the live map's update time per
scan (wall and CPU; the machine is shared, so read them as ranges) and its memory, and the
guard's per-tick cost with and without the distance-to-unknown field (same run, same ticks).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from typing import Any

import numpy as np

from rigconsole.bench.guard_episodes import EpisodeEnv, make_env, true_clearances
from rigconsole.bench.map_scans import Scanner, local_pattern, main_pattern, moved_world
from rigconsole.collision import UnknownSpace
from rigconsole.collision.gaps import sampling_gap_m
from rigconsole.config import WorldConfig, load_config
from rigconsole.control.commands import Mode
from rigconsole.hardware.protocols import F64
from rigconsole.mapping.livemap import LiveMap, ScanInput
from rigconsole.sim.world import SimWorld

SHIFT_M = (0.0, 0.10, 0.0)
JOG_TICKS = 120


def _timed_add(live: LiveMap, scan: ScanInput) -> tuple[float, float]:
    w0, c0 = time.perf_counter(), time.process_time()
    live.add_scan(scan)
    return (time.perf_counter() - w0) * 1e3, (time.process_time() - c0) * 1e3


def _copy_of(live: LiveMap, cfg: Any) -> LiveMap:
    """A live map in the same state (to time one more update of it)."""
    out = LiveMap(cfg.mapping, cfg.guard.beam_half_angle_rad)
    out.grid = live.grid.copy()
    out.scan_ids = list(live.scan_ids)
    for name in ("points_m", "terms_m", "point_scan", "contra", "support", "removed_by"):
        setattr(out, name, getattr(live, name).copy())
    return out


def _use(env: EpisodeEnv, live: LiveMap, *, with_unknown: bool = True) -> None:
    pts, terms = live.kept_points()
    infl = sampling_gap_m(pts, env.cfg.guard.map_max_gap_m) + terms
    spec = live.grid.spec
    unknown = UnknownSpace.of(live.grid.unknown_mask(), spec.lo_m, spec.voxel_m)
    env.guard.world.rebuild(pts, inflation_m=infl, unknown=unknown if with_unknown else None)
    env.guard.reset()


def _jog_starts(env: EpisodeEnv, pipe_xyz: F64, rng: np.random.Generator, n: int) -> F64:
    """Configurations with the TCP 12-16 cm from the old pipe's axis, on its -y side (away
    from where it went), far from the moved world's true geometry."""
    kin = env.kin
    found: list[F64] = []
    for _ in range(200):
        qs = rng.uniform(kin.q_min_rad, kin.q_max_rad, (2000, 5))
        tcp = np.array([kin.tcp_m(q) for q in qs])
        rel = tcp - pipe_xyz
        radial = np.hypot(rel[:, 0], rel[:, 1])
        ok = (radial > 0.12) & (radial < 0.16) & (rel[:, 1] < -0.08) & (tcp[:, 2] > 0.15)
        ok &= np.abs(rel[:, 2]) < 0.3
        if np.any(ok):
            world, self_c = true_clearances(env, qs[ok])
            g = env.cfg.guard
            good = (world > g.base_margin_m + g.slow_down_m + 0.03) & (self_c > 0.03)
            found.extend(qs[ok][good])
        if len(found) >= n:
            break
    return np.array(found[:n])


def _jog_sequence(env: EpisodeEnv, starts: F64, pipe_xyz: F64) -> dict[str, float]:
    """From each start, an xyz jog towards the old pipe's axis at the TCP's height for
    JOG_TICKS ticks (speed level 2). Counts guard stops, the smallest true clearance, and
    the loop's per-tick time."""
    stops, worst, tick_s = 0, math.inf, []
    for q0 in starts:
        env.arm.place(q0)
        env.loop.request_resync()
        env.guard.reset()
        env.loop.set_speed_level(2)
        target = np.array([pipe_xyz[0], pipe_xyz[1], env.kin.tcp_m(q0)[2]])
        before = len(env.stops)
        for _ in range(JOG_TICKS):
            d = target - env.kin.tcp_m(env.arm.read_joints())
            d = d / max(float(np.max(np.abs(d))), 1e-9)
            env.loop.command_velocity(Mode.XYZ, (float(d[0]), float(d[1]), float(d[2]), 0.0, 0.0),
                                      source="teleop")  # fmt: skip
            env.clock.advance(env.loop.params.dt_s)
            t0 = time.thread_time()  # this thread's CPU time: the machine is shared
            env.loop.tick()
            tick_s.append(time.thread_time() - t0)
        stops += len(env.stops) - before
        world, _ = true_clearances(env, env.arm.read_joints()[None])
        worst = min(worst, float(world[0]))
    return {"stops": stops, "min_true_clearance_m": worst,
            "tick_us_median": float(np.median(tick_s)) * 1e6}  # fmt: skip


def run(*, quick: bool = False) -> Iterator[dict[str, Any]]:
    cfg = load_config()
    q = np.array(cfg.arm.named_poses["scan"])
    rng = np.random.default_rng(0)
    before_world = SimWorld(cfg.sim.world)
    after_cfg = moved_world(cfg.sim.world, "pipe", SHIFT_M)
    after_world = SimWorld(after_cfg)
    pipe = next(p for p in cfg.sim.world.primitives if p.name == "pipe")
    first = Scanner(cfg, before_world, q, rng)
    s1 = first.scan_input(1, first.readings(*main_pattern(cfg.scan.main)))
    second = Scanner(cfg, after_world, q, rng)
    params = cfg.scan.local.model_copy(
        update={"half_width_pan_rad": 0.25, "half_width_tilt_rad": 0.7, "step_rad": 0.0175}
    )
    pan, _ = second.aim(np.array(pipe.centre_m))
    p, t = local_pattern((pan, -0.2), params)
    keep = (t >= -0.81) & (t <= 0.52)
    s2 = second.scan_input(2, second.readings(p[keep], t[keep], repetitions=5))
    warm = LiveMap(cfg.mapping, cfg.guard.beam_half_angle_rad)  # compile the kernels first
    warm.add_scan(s1)
    warm.add_scan(ScanInput(2, s2.points_m[:10], s2.sensor_terms_m[:10], s2.rays))
    runs = []
    for _ in range(1 if quick else 3):  # the least of a few: the machine is shared
        live = LiveMap(cfg.mapping, cfg.guard.beam_half_angle_rad)
        runs.append(_timed_add(live, s1))
    main_ms, main_cpu = min(r[0] for r in runs), min(r[1] for r in runs)
    yield {"case": "main_scan", "rays": len(s1.rays or ()), "points": len(s1.points_m),
           "update_ms": round(main_ms, 1), "update_cpu_ms": round(main_cpu, 1),
           "voxels": live.grid.counts()}  # fmt: skip
    env = make_env(cfg, seed=3)
    env.world = after_world  # the truth the arm meets is the moved world
    starts = _jog_starts(env, np.array(pipe.centre_m), rng, 4 if quick else 12)
    _use(env, live)
    jog_before = _jog_sequence(env, starts, np.array(pipe.centre_m))
    again = [_timed_add(_copy_of(live, cfg), s2) for _ in range(0 if quick else 2)]
    local_ms, local_cpu = _timed_add(live, s2)
    local_ms = min([local_ms, *(r[0] for r in again)])
    local_cpu = min([local_cpu, *(r[1] for r in again)])
    pts = s1.points_m
    kept = live.kept[: len(pts)]
    pipe_only = SimWorld(WorldConfig(primitives=[pipe]))
    stale = (pipe_only.distance_to_surface(pts) < 0.015) & (
        after_world.distance_to_surface(pts) > 0.02
    )
    true = after_world.distance_to_surface(pts) < 0.01
    stale_removed = float(np.mean(~kept[stale])) if np.any(stale) else math.nan
    true_kept = float(np.mean(kept[true])) if np.any(true) else math.nan
    yield {"case": "local_rescan", "rays": len(s2.rays or ()), "update_ms": round(local_ms, 1),
           "update_cpu_ms": round(local_cpu, 1), "stale_points": int(np.count_nonzero(stale)),
           "true_points": int(np.count_nonzero(true)), "voxels": live.grid.counts()}  # fmt: skip
    # the same jogs with and without the distance-to-unknown field, alternated so that drift
    # in the machine's load falls on both alike; the field's cost is the difference
    with_field: list[float] = []
    without: list[float] = []
    for _ in range(1 if quick else 3):
        _use(env, live)
        jog_after = _jog_sequence(env, starts, np.array(pipe.centre_m))
        with_field.append(jog_after["tick_us_median"])
        _use(env, live, with_unknown=False)
        jog_points_only = _jog_sequence(env, starts, np.array(pipe.centre_m))
        without.append(jog_points_only["tick_us_median"])
    tick_with, tick_without = float(np.median(with_field)), float(np.median(without))
    yield {"case": "jogs", "starts": len(starts), "before": jog_before, "after": jog_after,
           "after_without_unknown_field": jog_points_only,
           "tick_us_medians_with": with_field, "tick_us_medians_without": without}  # fmt: skip
    _use(env, live)
    field = env.guard.world.current().unknown
    lookup_us = math.nan
    if field is not None:
        p0, p1 = env.capsules.segments(q)
        reps = []
        for _ in range(2000):
            t0 = time.perf_counter()
            field.capsule_distance_m(p0, p1, env.capsules.radius_m, env.capsules.world_mask)
            reps.append(time.perf_counter() - t0)
        lookup_us = float(np.median(reps)) * 1e6
    yield {
        "bench": "map",
        "stale_removed_frac": round(stale_removed, 4),
        "true_kept_frac": round(true_kept, 4),
        "false_stops_before": jog_before["stops"],
        "false_stops_after": jog_after["stops"],
        "update_ms_per_scan": round(main_ms, 1),
        "update_cpu_ms_per_scan": round(main_cpu, 1),
        "update_ms_local_rescan": round(local_ms, 1),
        "memory_bytes": live.nbytes,
        "min_true_clearance_m": round(
            min(jog_before["min_true_clearance_m"], jog_after["min_true_clearance_m"]), 4
        ),
        "loop_tick_cpu_us_median_with_unknown": round(tick_with, 1),
        "loop_tick_cpu_us_median_points_only": round(tick_without, 1),
        "unknown_field_tick_cost_us": round(tick_with - tick_without, 1),
        "unknown_field_tick_ratio": round(tick_with / tick_without, 3) if tick_without else None,
        "unknown_lookup_us_median": round(lookup_us, 2),
    }

"""One planning query, start to finish: check the start and the goal candidates, RRT-Connect to
each candidate in order of distance until one succeeds, shortcut, time-parameterize, and report.

Pure and synchronous (no threads, no I/O): the plan service runs it on its worker thread, the
benchmark calls it directly.
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rigconsole.collision import CapsuleModel, CollisionWorld
from rigconsole.config import ArmConfig, GuardConfig, PlanningConfig
from rigconsole.kinematics.arm import ArmKinematics, IKError
from rigconsole.planning.checker import Margins, StateChecker
from rigconsole.planning.errors import PlanConflict, PlanRefused
from rigconsole.planning.fast import reuse_path, rrt_connect_fast, shortcut_fast
from rigconsole.planning.rrt import RrtResult, RrtStats, path_length, rrt_connect, shortcut
from rigconsole.planning.timing import Timed, time_path

F64 = NDArray[np.float64]
_RELAX_SPARE_M = 0.0005  # a relaxed margin stays this far below the start's own clearance


@dataclass(frozen=True)
class Limits:
    """Timing limits for the trajectory (per joint) and the servo period."""

    v_max_rad_s: F64
    a_max_rad_s2: F64
    dt_s: float


@dataclass
class Planned:
    q_start_rad: F64
    q_goal_rad: F64
    raw_waypoints_rad: F64
    waypoints_rad: F64
    timed: Timed
    margins: Margins
    raw_length_rad: float
    length_rad: float
    planning_time_s: float
    stats: RrtStats
    tried: list[dict[str, Any]] = field(default_factory=list)
    states_checked: int = 0  # every state this plan checked (goals, search, shortcuts)

    @property
    def duration_s(self) -> float:
        return self.timed.duration_s


def margins_for(guard: GuardConfig, planning: PlanningConfig) -> Margins:
    extra = planning.extra_clearance_m
    return Margins(world_m=guard.base_margin_m + extra, self_m=guard.self_margin_m + extra)


def closest_report(checker: StateChecker, q_rad: F64) -> dict[str, Any]:
    """Where a configuration is tight: the closest capsule and what it is close to."""
    caps = checker.capsules
    p0, p1 = checker.segments(q_rad)
    res = checker.world.clearance(p0[0], p1[0], caps.radius_m, caps.world_mask)
    self_c = float(checker.self_clearance(q_rad)[0])
    world_c = res.clearance_m
    out: dict[str, Any] = {"world_clearance_m": world_c, "self_clearance_m": self_c}
    world_short = world_c - checker.margins.world_m
    self_short = self_c - checker.margins.self_m
    if self_short < world_short:
        _, pair = caps.self_clearance(p0[0], p1[0])
        a, b = caps.self_pairs[int(pair)]
        out.update(
            link=caps.names[a],
            obstacle="self",
            other_link=caps.names[b],
            clearance_m=self_c,
            required_m=checker.margins.self_m,
        )
    else:
        link = caps.names[res.capsule_index] if res.capsule_index >= 0 else None
        out.update(
            link=link,
            obstacle=res.obstacle,
            clearance_m=world_c,
            required_m=checker.margins.world_m,
        )
    return out


def _relaxed(checker: StateChecker, q_start: F64, guard: GuardConfig) -> Margins:
    """Margins the start satisfies: the planned ones, or lower (never below the guard's)."""
    if bool(checker.valid(q_start[None])[0]):
        return checker.margins
    rep = closest_report(checker, q_start)
    res = checker.resolution_m
    world = min(checker.margins.world_m, rep["world_clearance_m"] - res / 2 - _RELAX_SPARE_M)
    self_m = min(checker.margins.self_m, rep["self_clearance_m"] - res - _RELAX_SPARE_M)
    within = checker.q_min_rad <= q_start
    if world < guard.base_margin_m or self_m < guard.self_margin_m or not np.all(within):
        what = "itself" if rep["obstacle"] == "self" else "an obstacle"
        raise PlanConflict(
            "start_in_collision",
            f"the arm starts too close to {what}: {rep['link']} at "
            f"{rep['clearance_m'] * 1000:.0f} mm; drive it clear first",
            details=_jsonable(rep),
        )
    return Margins(world_m=world, self_m=self_m)


def _jsonable(d: dict[str, Any]) -> dict[str, Any]:
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}


def plan_motion(
    arm: ArmConfig,
    guard: GuardConfig,
    cfg: PlanningConfig,
    capsules: CapsuleModel,
    world: CollisionWorld,
    q_start_rad: F64,
    goals_rad: list[F64],
    limits: Limits,
    *,
    rng: np.random.Generator,
    goal_label: str = "goal",
    kin: ArmKinematics | None = None,
    safe_without_map: bool = False,
    compiled: bool = True,
    previous_rad: F64 | None = None,
) -> Planned:
    """Plan from q_start to the nearest reachable of ``goals_rad`` (IK branches, in any order).

    Raises PlanRefused (goal in collision, no path in the budget) or PlanConflict (the start).
    With ``kin``, the trees start from the tool's retreat out of the goal (and the start):
    the way out of a shelf or a window is along the tool axis, which random sampling finds
    slowly. ``compiled``: the compiled search and shortcutting (fast.py; False: the Python
    reference, rrt.py). ``previous_rad``: a previous plan's waypoints to one of these goals;
    when it is still clear and the start joins it, the plan follows it (re-planning).
    """
    t0 = time.perf_counter()
    q_start = np.asarray(q_start_rad, dtype=np.float64)
    checker = StateChecker(arm, capsules, world, margins_for(guard, cfg), cfg.edge_resolution_m)
    checker.margins = _relaxed(checker, q_start, guard)
    if world.n_points == 0:  # nothing is known beyond the floor and the static scene
        return _unmapped_line(checker, guard, cfg, q_start, goals_rad, limits, goal_label,
                              safe_without_map, t0, rng)  # fmt: skip
    valid, n_goals = _valid_goals(checker, q_start, goals_rad, goal_label)
    reused = _reuse(checker, q_start, valid, previous_rad) if compiled else None
    if reused is not None:  # already shortcut, joined at its farthest visible waypoint
        stats = RrtStats(states_checked=checker.states_checked, planner="compiled",
                         time_s=time.perf_counter() - t0)  # fmt: skip
        tried = [{"goal_configurations": len(valid), "reused": True, **stats.__dict__}]
        return _finish(checker, cfg, q_start, reused[-1], reused, limits, stats, tried, t0, rng,
                       shortcut_rounds=0)  # fmt: skip
    result = _search(checker, cfg, q_start, valid, kin, rng, t0, compiled)
    tried = [{"goal_configurations": len(valid), **result.stats.__dict__}]
    if result.path is not None:
        return _finish(checker, cfg, q_start, result.path[-1], result.path, limits, result.stats,
                       tried, t0, rng, compiled=compiled)  # fmt: skip
    budget = cfg.time_budget_s
    raise PlanRefused(
        "no_path",
        f"no collision-free path to the {goal_label} within {budget:.1f} s: RRT-Connect to "
        f"{len(valid)} goal configuration(s), {result.stats.iterations} iterations, "
        f"{result.stats.nodes} tree nodes, {result.stats.states_checked} states checked",
        details={"tried": tried, "time_budget_s": budget,
                 "skipped_in_collision": n_goals - len(valid)},
    )  # fmt: skip


def _valid_goals(
    checker: StateChecker, q_start: F64, goals_rad: list[F64], goal_label: str
) -> tuple[list[F64], int]:
    """The goal candidates that keep the margins, nearest first; refuses if there is none."""
    goals = sorted((np.asarray(g, dtype=np.float64) for g in goals_rad),
                   key=lambda g: float(checker.travel_m(g - q_start)))  # fmt: skip
    valid = [g for g in goals if bool(checker.valid(g[None])[0])]
    if valid:
        return valid, len(goals)
    rep = _jsonable(closest_report(checker, goals[0]))
    other = f" ({rep['other_link']})" if rep.get("other_link") else ""
    raise PlanRefused(
        "goal_in_collision",
        f"the {goal_label} is in collision: {rep['link']} would be "
        f"{rep['clearance_m'] * 1000:.0f} mm from {rep['obstacle']}{other}, needs "
        f"{rep['required_m'] * 1000:.0f} mm",
        details={**rep, "candidates": len(goals)},
    )


def _reuse(
    checker: StateChecker, q_start: F64, valid: list[F64], previous_rad: F64 | None
) -> list[F64] | None:
    """The previous path from q_start, if it still ends at one of the valid goals."""
    if previous_rad is None or len(previous_rad) < 2:
        return None
    end = np.asarray(previous_rad[-1], dtype=np.float64)
    if not any(np.array_equal(end, g) for g in valid):
        return None
    return reuse_path(checker, q_start, np.asarray(previous_rad, dtype=np.float64))


def _search(
    checker: StateChecker, cfg: PlanningConfig, q_start: F64, valid: list[F64],
    kin: ArmKinematics | None, rng: np.random.Generator, t0: float, compiled: bool = True,
) -> RrtResult:  # fmt: skip
    """The straight edge first; then RRT-Connect seeded with the retreat chains."""
    search = rrt_connect_fast if compiled else rrt_connect
    direct = search(checker, q_start, valid, step_m=cfg.step_m, time_budget_s=0.0,
                         max_nodes=1, rng=rng)  # fmt: skip
    if direct.path is not None:
        return direct
    chains = [retreat_chain(checker, kin, g) for g in valid] if kin is not None else None
    start_chain = retreat_chain(checker, kin, q_start) if kin is not None else None
    left = max(cfg.time_budget_s - (time.perf_counter() - t0), 1e-3)
    return search(checker, q_start, valid, step_m=cfg.step_m, time_budget_s=left,
                       max_nodes=cfg.max_nodes, rng=rng, start_chain=start_chain,
                       goal_chains=chains, try_direct=False)  # fmt: skip


def _unmapped_line(
    checker: StateChecker,
    guard: GuardConfig,
    cfg: PlanningConfig,
    q_start: F64,
    goals_rad: list[F64],
    limits: Limits,
    goal_label: str,
    safe_without_map: bool,
    t0: float,
    rng: np.random.Generator,
) -> Planned:
    """No map: only a safe pose (``guard.safe_without_map_poses``), along its joint-space line,
    checked against the known geometry; the guard follows it at its capped speed."""
    if not safe_without_map or not goals_rad:
        raise PlanConflict(
            "no_map",
            f"no scanned map: the planner cannot know what lies on the way to the {goal_label}. "
            f"Scan first (the poses {', '.join(guard.safe_without_map_poses)} are reachable "
            "without a map), or jog with the unmapped acknowledgement held",
            details={"safe_without_map_poses": list(guard.safe_without_map_poses)},
        )
    goal = np.asarray(goals_rad[0], dtype=np.float64)
    if not checker.edge_free(q_start, goal):
        raise PlanRefused(
            "no_path",
            f"the straight line to the {goal_label} comes too close to the known geometry "
            "(no map: only that line is allowed)",
            details={"tried": [{"unmapped_line": True}]},
        )
    # timed at the caller's limits: the guard caps the speed at no_map_speed_fraction as it
    # follows the line (and a slowed trajectory stays on its path, control/servo.py)
    stats = RrtStats()
    tried = [{"unmapped_line": True}]
    return _finish(checker, cfg, q_start, goal, [q_start, goal], limits, stats, tried, t0, rng,
                   shortcut_rounds=0)  # fmt: skip


def _finish(
    checker: StateChecker,
    cfg: PlanningConfig,
    q_start: F64,
    goal: F64,
    path: list[F64],
    limits: Limits,
    stats: RrtStats,
    tried: list[dict[str, Any]],
    t0: float,
    rng: np.random.Generator,
    shortcut_rounds: int | None = None,
    compiled: bool = True,
) -> Planned:
    rounds = cfg.shortcut_rounds if shortcut_rounds is None else shortcut_rounds
    smooth_fn = shortcut_fast if compiled else shortcut
    smooth = smooth_fn(checker, path, rounds=rounds, rng=rng) if rounds else list(path)
    timed = time_path(
        smooth,
        v_max_rad_s=limits.v_max_rad_s,
        a_max_rad_s2=limits.a_max_rad_s2,
        jerk_time_s=cfg.jerk_time_s,
        dt_s=limits.dt_s,
    )
    elapsed = time.perf_counter() - t0
    return Planned(
        q_start,
        goal,
        np.asarray(path),
        np.asarray(smooth),
        timed,
        checker.margins,
        path_length(path),
        path_length(smooth),
        elapsed,
        stats,
        tried,
        checker.states_checked,
    )


def retreat_chain(
    checker: StateChecker,
    kin: ArmKinematics,
    q_rad: F64,
    *,
    step_m: float = 0.03,
    max_m: float = 0.24,
) -> list[F64]:
    """Configurations that pull the tool straight back along its axis from q (same pitch and
    roll, the IK branch nearest the previous one), as far as every edge stays clear."""
    T = kin.frames(q_rad)[-1]
    pose = kin.tool_pose(q_rad)
    out: list[F64] = []
    prev = np.asarray(q_rad, dtype=np.float64)
    for d in np.arange(step_m, max_m + 1e-9, step_m):
        p = T[:3, 3] - d * T[:3, 2]
        try:
            branches = kin.ik_all(p, pose.pitch_rad, float(q_rad[4]))
        except IKError:
            break
        q = min(branches, key=lambda b: float(checker.travel_m(b - prev)))
        if not checker.edge_free(prev, q):
            break
        out.append(q)
        prev = q
    return out


def dense_states(checker: StateChecker, waypoints_rad: F64) -> F64:
    """Every checked state along a polyline (the edge samples, ends included): (M, 5)."""
    wps = np.asarray(waypoints_rad, dtype=np.float64)
    parts = [checker.edge_samples(a, b) for a, b in itertools.pairwise(wps)]
    return np.concatenate(parts) if parts else wps.copy()


def path_clearance(checker: StateChecker, waypoints_rad: F64) -> dict[str, Any]:
    """Smallest world and self clearance over the dense states of a path (exact per state,
    within the world's horizon; between states it can be at most resolution / 2 lower)."""
    caps = checker.capsules
    states = dense_states(checker, waypoints_rad)
    p0, p1 = checker.segments(states)
    best, link = math.inf, None
    for i in range(len(states)):
        res = checker.world.clearance(p0[i], p1[i], caps.radius_m, caps.world_mask)
        if res.clearance_m < best:
            best = res.clearance_m
            link = caps.names[res.capsule_index] if res.capsule_index >= 0 else None
    self_c = float(np.min(checker.self_clearance(states)))
    horizon = checker.world.horizon_m
    return {
        "min_clearance_m": None if best >= horizon else float(best),
        "min_clearance_link": link,
        "beyond_horizon_m": horizon if best >= horizon else None,
        "min_self_clearance_m": self_c,
        "states_checked": len(states),
        "resolution_m": checker.resolution_m,
    }

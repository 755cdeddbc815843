"""``rigconsole bench plan``: the planner on three scenes against OMPL's RRTConnect.

Per scene (planning/scenes.py: the default wall and pipe, a wall with a window to reach
through, a shelf with the goal between two boards), about 1e5 map points, ``pairs`` random
start/goal pairs, both collision-free (the goals of the last two scenes are TCP poses through
the window / into the shelf, every IK branch a candidate). Each pair is solved by

- ours: ``plan_motion`` (the compiled RRT-Connect with lazy edges, retreat seeds, compiled
  shortcutting, ruckig timing); the time is the whole plan;
- ours again, re-planning: from a start 0.02-0.05 rad from the first one (a valid one) to the
  same goals, given the first plan's path (``previous_rad``), as the operator page re-plans;
- OMPL 2.0 RRTConnect through its Python bindings, its validity checker the very same state
  check (``StateChecker.valid``: same margins, same compiled kernels) called per state, the
  motion resolution chosen so no capsule point moves more than ours between checked states.

A pair counts as solvable when either planner solved it in the budget ("connected": there is a
path). Every returned plan's final, time-parameterised path is checked densely (every
edge-resolution step between its samples) by brute force (plan_check.py: every point near the
capsules). Ratios are OMPL / ours on the
pairs both solved, medians, measured in this run.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rigconsole.bench.plan_check import path_min_clearance
from rigconsole.collision import CapsuleModel, CollisionWorld
from rigconsole.config import ConsoleConfig, load_config
from rigconsole.kinematics import ArmKinematics, IKError
from rigconsole.planning.checker import StateChecker
from rigconsole.planning.errors import PlanRefused
from rigconsole.planning.planner import Limits, Planned, margins_for, plan_motion
from rigconsole.planning.scenes import SCENES, goal_region, scene_points

F64 = NDArray[np.float64]
_NEAR_RAD = (0.02, 0.05)  # a re-plan's start is this far (max over joints) from the first


def _valid_random(checker: StateChecker, rng: np.random.Generator) -> F64:
    while True:
        q = rng.uniform(checker.q_min_rad, checker.q_max_rad, (64, 5))
        ok = q[checker.valid(q)]
        if len(ok):
            return np.asarray(ok[0])


def _goal_set(
    scene: str, checker: StateChecker, kin: ArmKinematics, rng: np.random.Generator
) -> list[F64]:
    region = goal_region(scene)
    if region is None:
        return [_valid_random(checker, rng)]
    while True:
        p = rng.uniform(region.lo_m, region.hi_m)
        try:
            branches = kin.ik_all(p, rng.uniform(*region.pitch_rad), rng.uniform(*region.roll_rad))
        except IKError:
            continue
        ok = [b for b in branches if bool(checker.valid(b[None])[0])]
        if ok:
            return ok


class _Ompl:
    """OMPL RRTConnect with a per-state Python validity checker (the same state check)."""

    def __init__(self, checker: StateChecker) -> None:
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou

        ou.setLogLevel(ou.LOG_ERROR)
        self.ob, self.og, self.checker = ob, og, checker
        self.space = ob.RealVectorStateSpace(5)
        bounds = ob.RealVectorBounds(5)
        for i in range(5):
            bounds.setLow(i, float(checker.q_min_rad[i]))
            bounds.setHigh(i, float(checker.q_max_rad[i]))
        self.space.setBounds(bounds)
        # L2 step delta moves a capsule point at most |R|_2 delta: match our edge resolution
        step = checker.resolution_m / float(np.linalg.norm(checker.weights))
        self.fraction = step / self.space.getMaximumExtent()

    def _valid(self, state: Any) -> bool:
        q = np.array([state[0], state[1], state[2], state[3], state[4]])
        return bool(self.checker.valid(q[None])[0])  # a Python bool (numpy.bool_: bad_cast)

    def solve(self, q_start: F64, goals: list[F64], budget_s: float) -> tuple[bool, float]:
        ob, og = self.ob, self.og
        ss = og.SimpleSetup(self.space)
        ss.setStateValidityChecker(self._valid)
        si = ss.getSpaceInformation()
        si.setStateValidityCheckingResolution(self.fraction)
        start = self.space.allocState()
        for i in range(5):
            start[i] = float(q_start[i])
        goal_states = ob.GoalStates(si)
        for g in goals:
            s = self.space.allocState()
            for i in range(5):
                s[i] = float(g[i])
            goal_states.addState(s)
        ss.addStartState(start)
        ss.setGoal(goal_states)
        ss.setPlanner(og.RRTConnect(si))
        ss.setup()
        t0 = time.perf_counter()
        solved = ss.solve(budget_s)
        elapsed = time.perf_counter() - t0
        return bool(solved) and ss.haveExactSolutionPath(), elapsed


def _stats_ms(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"median_ms": None, "p95_ms": None, "max_ms": None}
    a = np.asarray(values) * 1000
    return {"median_ms": float(np.median(a)), "p95_ms": float(np.percentile(a, 95)),
            "max_ms": float(np.max(a))}  # fmt: skip


def _timed_plan(
    cfg: ConsoleConfig, pcfg: Any, caps: CapsuleModel, world: CollisionWorld, q_start: F64,
    goals: list[F64], limits: Limits, rng: np.random.Generator, kin: ArmKinematics,
    previous_rad: F64 | None = None,
) -> tuple[Planned | None, float]:  # fmt: skip
    t0 = time.perf_counter()
    try:
        plan = plan_motion(cfg.arm, cfg.guard, pcfg, caps, world, q_start, goals, limits,
                           rng=rng, kin=kin, previous_rad=previous_rad)  # fmt: skip
    except PlanRefused:
        plan = None
    return plan, time.perf_counter() - t0


def _replan(
    cfg: ConsoleConfig, pcfg: Any, caps: CapsuleModel, world: CollisionWorld,
    checker: StateChecker, plan: Planned, goals: list[F64], limits: Limits,
    rng: np.random.Generator, kin: ArmKinematics,
) -> tuple[Planned | None, float]:  # fmt: skip
    """The same goals from a valid start near the first plan's, given its path."""
    for _ in range(50):
        dq = rng.uniform(-1, 1, 5)
        q_near = plan.q_start_rad + dq / np.max(np.abs(dq)) * rng.uniform(*_NEAR_RAD)
        if bool(checker.valid(q_near[None])[0]):  # with slack: the margins are not relaxed
            return _timed_plan(cfg, pcfg, caps, world, q_near, goals, limits, rng, kin,
                               previous_rad=plan.waypoints_rad)  # fmt: skip
    return None, math.nan


def _scene(cfg: ConsoleConfig, scene: str, pairs: int, spacing_m: float, budget_s: float,
           seed: int, use_ompl: bool) -> dict[str, Any]:  # fmt: skip
    rng = np.random.default_rng(seed)
    kin = ArmKinematics(cfg.arm)
    caps = CapsuleModel(cfg.arm, kin)
    pts = scene_points(scene, spacing_m, rng)
    world = CollisionWorld.build(pts, floor_z_m=cfg.guard.floor_z_m, horizon_m=cfg.guard.horizon_m)
    margins = margins_for(cfg.guard, cfg.planning)
    checker = StateChecker(cfg.arm, caps, world, margins, cfg.planning.edge_resolution_m)
    pcfg = cfg.planning.model_copy(update={"time_budget_s": budget_s})
    v_max = np.array([j.max_speed_rad_s for j in cfg.arm.joints])
    a_max = np.array([j.max_accel_rad_s2 for j in cfg.arm.joints])
    limits = Limits(v_max, a_max, 1 / cfg.servo.rate_hz)
    ompl = _Ompl(checker) if use_ompl else None
    ours_t, ompl_t, both_ours, both_ompl, raw_len, len_after = [], [], [], [], [], []
    states, replan_t = [], []
    solved = ompl_solved = solvable = direct = 0
    min_clear = math.inf
    for _ in range(pairs):
        q_start = _valid_random(checker, rng)
        goals = _goal_set(scene, checker, kin, rng)
        plan, t_ours = _timed_plan(cfg, pcfg, caps, world, q_start, goals, limits, rng, kin)
        ok_ompl, t_ompl = ompl.solve(q_start, goals, budget_s) if ompl else (False, math.nan)
        solvable += int(plan is not None or ok_ompl)
        ompl_solved += int(ok_ompl)
        if plan is not None:
            solved += 1
            direct += int(plan.stats.direct)
            ours_t.append(t_ours)
            raw_len.append(plan.raw_length_rad)
            len_after.append(plan.length_rad)
            states.append(plan.states_checked)
            min_clear = min(min_clear, path_min_clearance(checker, pts, plan.timed.q_rad,
                                                          cfg.guard.floor_z_m))  # fmt: skip
            again, t_again = _replan(cfg, pcfg, caps, world, checker, plan, goals, limits, rng,
                                     kin)  # fmt: skip
            if again is not None:
                replan_t.append(t_again)
                min_clear = min(min_clear, path_min_clearance(checker, pts, again.timed.q_rad,
                                                              cfg.guard.floor_z_m))  # fmt: skip
        if ok_ompl:
            ompl_t.append(t_ompl)
        if plan is not None and ok_ompl:
            both_ours.append(t_ours)
            both_ompl.append(t_ompl)
    ratio = float(np.median(both_ompl) / np.median(both_ours)) if both_ours else None
    return {
        "scene": scene, "map_points": len(pts), "pairs": pairs, "solvable": solvable,
        "solved": solved, "direct": direct, "success_rate": solved / max(1, solvable),
        "ompl_solved": ompl_solved, **_stats_ms(ours_t),
        "ompl": _stats_ms(ompl_t), "ratio_vs_ompl": ratio,
        "path_length_raw_rad_median": float(np.median(raw_len)) if raw_len else None,
        "path_length_smoothed_rad_median": float(np.median(len_after)) if len_after else None,
        "min_path_clearance_m": min_clear if math.isfinite(min_clear) else None,
        "margin_m": margins.world_m,
        "states_checked_median": float(np.median(states)) if states else None,
        "replan_ms_median": float(np.median(replan_t) * 1000) if replan_t else None,
        "replans": len(replan_t),
        "time_budget_s": budget_s, "_ours_s": ours_t, "_both": (both_ours, both_ompl),
        "_states": states, "_replan_s": replan_t,
    }  # fmt: skip


def run(*, quick: bool = False) -> Iterator[dict[str, Any]]:
    cfg = load_config()
    pairs, spacing, budget = (12, 0.01, 1.0) if quick else (100, 0.005, 2.0)
    try:
        import ompl  # noqa: F401

        use_ompl = True
    except ImportError:
        use_ompl = False
    # compile (or load) every kernel outside the timed part
    _scene(cfg, "wall_pipe", 2, 0.02, 0.2, 99, use_ompl)
    all_ours: list[float] = []
    all_states: list[int] = []
    all_replan: list[float] = []
    all_both: tuple[list[float], list[float]] = ([], [])
    rows = []
    for k, scene in enumerate(SCENES):
        row = _scene(cfg, scene, pairs, spacing, budget, k, use_ompl)
        all_ours += row.pop("_ours_s")
        all_states += row.pop("_states")
        all_replan += row.pop("_replan_s")
        both = row.pop("_both")
        all_both[0].extend(both[0])
        all_both[1].extend(both[1])
        rows.append(row)
        yield {"bench": "plan", **row}
    solved = sum(r["solved"] for r in rows)
    solvable = sum(r["solvable"] for r in rows)
    yield {
        "bench": "plan", "quick": quick, "pairs": solvable,
        "scenes": {r["scene"]: {"median_ms": r["median_ms"], "p95_ms": r["p95_ms"],
                                "success": r["success_rate"]} for r in rows},
        "success_rate": solved / max(1, solvable), **_stats_ms(all_ours),
        "states_checked_median": float(np.median(all_states)) if all_states else None,
        "replan_ms_median": float(np.median(all_replan) * 1000) if all_replan else None,
        "ompl": "RRTConnect, Python per-state validity checker" if use_ompl else "not installed",
        "ratio_vs_ompl": (float(np.median(all_both[1]) / np.median(all_both[0]))
                          if all_both[0] else None),
        "ratio_vs_ompl_per_scene": {r["scene"]: r["ratio_vs_ompl"] for r in rows},
        "min_path_clearance_m": min((r["min_path_clearance_m"] for r in rows
                                     if r["min_path_clearance_m"] is not None), default=None),
        "margin_m": rows[0]["margin_m"], "base_margin_m": cfg.guard.base_margin_m,
        "edge_resolution_m": cfg.planning.edge_resolution_m,
    }  # fmt: skip

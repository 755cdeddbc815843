"""The compiled planner (planning/fast.py, fast_kernels.py) against the Python reference
(rrt.py): the same pairs solved, every returned path safe under a dense brute-force check of
its final, time-parameterised path, one plan per seed, re-planning along a previous path."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from rigconsole.bench.plan_check import path_min_clearance
from rigconsole.collision import CollisionWorld, clearance_brute
from rigconsole.planning.checker import StateChecker
from rigconsole.planning.fast import reuse_path, rrt_connect_fast, shortcut_fast
from rigconsole.planning.planner import Planned, dense_states, plan_motion
from rigconsole.planning.rrt import path_length
from rigconsole.planning.timing import profile_positions, segment_profile
from support.planning import CAPS, CFG, KIN, LIMITS, checker_for, goal_set, random_valid, world_for

PCFG = CFG.planning.model_copy(update={"time_budget_s": 10.0})  # no timing in the answers
REQUIRED_M = CFG.guard.base_margin_m + CFG.planning.extra_clearance_m
_WALL_GAP = world_for("wall_gap", spacing_m=0.01)


@pytest.fixture(scope="module", params=["wall_gap", "shelf"])
def scene(request: pytest.FixtureRequest) -> tuple[str, CollisionWorld]:
    return str(request.param), world_for(str(request.param), spacing_m=0.01)


def _plan(world: CollisionWorld, q: np.ndarray, goals: list[np.ndarray], seed: int,
          **kw: object) -> Planned:  # fmt: skip
    return plan_motion(
        CFG.arm,
        CFG.guard,
        PCFG,
        CAPS,
        world,
        q,
        goals,
        LIMITS,
        rng=np.random.default_rng(seed),
        kin=KIN,
        **kw,
    )  # type: ignore[arg-type]


def _assert_safe(checker: StateChecker, world: CollisionWorld, plan: Planned) -> None:
    """The timed path, every edge-resolution step between its samples, by brute force."""
    assert plan.margins.world_m >= REQUIRED_M - 1e-12  # not relaxed: the starts are clear
    clear = path_min_clearance(checker, world.points_m, plan.timed.q_rad, CFG.guard.floor_z_m)
    assert clear >= plan.margins.world_m - 1e-9
    p0, p1 = CAPS.segments(dense_states(checker, plan.timed.q_rad))
    self_c, _ = CAPS.self_clearance(p0, p1)
    assert np.min(self_c) >= CFG.guard.self_margin_m


def test_compiled_and_reference_planners_solve_the_same_pairs_safely(
    scene: tuple[str, CollisionWorld],
) -> None:
    name, world = scene
    checker = checker_for(world)
    rng = np.random.default_rng(20)
    searched = 0
    for k in range(3):
        q, goals = random_valid(checker, rng, 1)[0], goal_set(name, checker, rng)
        fast = _plan(world, q, goals, k)
        ref = _plan(world, q, goals, k, compiled=False)
        assert fast.tried[0]["planner"] == "compiled" and ref.tried[0]["planner"] == "reference"
        searched += not fast.stats.direct
        for plan in (fast, ref):
            assert np.array_equal(plan.waypoints_rad[0], q)
            assert any(np.array_equal(plan.waypoints_rad[-1], g) for g in goals)
            _assert_safe(checker, world, plan)
    assert searched >= 2  # these scenes need the tree search, not the straight edge


def test_the_lazy_search_returns_only_densely_checked_edges(
    scene: tuple[str, CollisionWorld],
) -> None:
    """Search edges are checked at every 8th state; the returned path's edges, every state
    through the reference check (valid() on each sample)."""
    name, world = scene
    checker = checker_for(world)
    rng = np.random.default_rng(21)
    for k in range(3):
        q, goals = random_valid(checker, rng, 1)[0], goal_set(name, checker, rng)
        res = rrt_connect_fast(checker, q, goals, step_m=PCFG.step_m, time_budget_s=10.0,
                               max_nodes=PCFG.max_nodes, rng=np.random.default_rng(k),
                               try_direct=False)  # fmt: skip
        assert res.path is not None
        assert all(checker.edge_free_reference(a, b) for a, b in itertools.pairwise(res.path))
        short = shortcut_fast(checker, res.path, rounds=60, rng=np.random.default_rng(k))
        assert all(checker.edge_free_reference(a, b) for a, b in itertools.pairwise(short))
        assert np.array_equal(short[0], res.path[0]) and np.array_equal(short[-1], res.path[-1])
        assert path_length(short) <= path_length(res.path) + 1e-9


def test_a_seed_gives_one_plan() -> None:
    world = world_for("shelf", spacing_m=0.01)
    checker = checker_for(world)
    rng = np.random.default_rng(22)
    q, goals = random_valid(checker, rng, 1)[0], goal_set("shelf", checker, rng)
    a, b, c = _plan(world, q, goals, 3), _plan(world, q, goals, 3), _plan(world, q, goals, 4)
    assert not a.stats.direct
    np.testing.assert_array_equal(a.waypoints_rad, b.waypoints_rad)
    np.testing.assert_array_equal(a.timed.q_rad, b.timed.q_rad)
    assert a.stats.iterations == b.stats.iterations and a.states_checked == b.states_checked
    assert not np.array_equal(a.raw_waypoints_rad, c.raw_waypoints_rad)  # the seed matters


def test_a_replan_from_a_nearby_start_follows_the_previous_path() -> None:
    world = world_for("wall_gap", spacing_m=0.01)
    checker = checker_for(world)
    rng = np.random.default_rng(23)
    q, goals = random_valid(checker, rng, 1)[0], goal_set("wall_gap", checker, rng)
    first = _plan(world, q, goals, 0)
    near = q + np.array([0.03, -0.02, 0.02, 0.03, -0.03])
    assert checker.valid(near[None])[0]
    again = _plan(world, near, goals, 1, previous_rad=first.waypoints_rad)
    assert again.tried[0].get("reused") is True
    assert np.array_equal(again.waypoints_rad[0], near)
    assert np.array_equal(again.q_goal_rad, first.q_goal_rad)
    assert again.states_checked < first.states_checked
    _assert_safe(checker, world, again)


def test_a_replan_after_the_map_blocks_the_previous_path_searches_again() -> None:
    world = _WALL_GAP
    checker = checker_for(world)
    rng = np.random.default_rng(23)
    q, goals = random_valid(checker, rng, 1)[0], goal_set("wall_gap", checker, rng)
    first = _plan(world, q, goals, 0)
    blocked, new_checker = _blocked(first, q, goals)
    assert reuse_path(new_checker, q, first.waypoints_rad) is None
    again = _plan(blocked, q, goals, 1, previous_rad=first.waypoints_rad)
    assert not again.tried[0].get("reused")
    _assert_safe(new_checker, blocked, again)


def _blocked(
    plan: Planned, q: np.ndarray, goals: list[np.ndarray]
) -> tuple[CollisionWorld, StateChecker]:
    """The plan's world plus points along the wrist (or forearm) somewhere on the plan's
    path, where the start and the goals stay clear."""
    pts0 = _WALL_GAP.points_m
    for name, f in itertools.product(("wrist", "forearm_a"), np.linspace(0.2, 0.8, 7)):
        mid = plan.timed.q_rad[int(f * (len(plan.timed.q_rad) - 1))]
        p0, p1 = CAPS.segments(mid)
        c = CAPS.index(name)
        block = p0[c] + np.linspace(0, 1, 20)[:, None] * (p1[c] - p0[c])
        world = CollisionWorld.build(np.vstack([pts0, block]), floor_z_m=CFG.guard.floor_z_m,
                                     horizon_m=CFG.guard.horizon_m)  # fmt: skip
        checker = checker_for(world)
        if checker.valid(np.array([q, *goals])).all():
            return world, checker
    raise AssertionError("no place to block the path")


def test_profile_sampling_matches_ruckig_at_time() -> None:
    rng = np.random.default_rng(24)
    for _ in range(40):
        q0 = rng.uniform(-2, 2, 5)
        q1 = q0 + rng.normal(0, rng.uniform(0.001, 2), 5)
        a_max = rng.uniform(0.5, 5, 5)
        traj = segment_profile(q0, q1, rng.uniform(0.2, 2, 5), a_max, a_max / 0.05)
        t = np.linspace(0, traj.duration, 101)
        for k in range(5):
            ref = [traj.at_time(float(x))[0][k] for x in t]
            np.testing.assert_allclose(profile_positions(traj, k, t), ref, atol=1e-12)


def test_the_compiled_brute_force_matches_the_numpy_reference() -> None:
    world = world_for("shelf", spacing_m=0.01)
    checker = checker_for(world)
    qs = random_valid(checker, np.random.default_rng(25), 3)
    for qa in qs:
        qb = qa + 0.02  # a short edge: a few states for the numpy reference
        got = path_min_clearance(checker, world.points_m, np.array([qa, qb]), 0.0)
        states = dense_states(checker, np.array([qa, qb]))
        p0, p1 = CAPS.segments(states)
        ref = min(clearance_brute(world.points_m, p0[i], p1[i], CAPS.radius_m,
                                  mask=CAPS.world_mask, floor_z_m=0.0).clearance_m
                  for i in range(len(states)))  # fmt: skip
        # the crop reports points beyond its pad as pad - radius: equal below that
        pad_floor = 0.15 - float(np.max(CAPS.radius_m[CAPS.world_mask]))
        assert got == pytest.approx(min(ref, pad_floor), abs=1e-12)

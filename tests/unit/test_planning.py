"""The planner: its kernels against the numpy reference, the edge-resolution bound, planned
paths under dense brute-force checking, time parameterization, and every refusal."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from rigconsole.collision import CollisionWorld, clearance_brute
from rigconsole.planning.checker import travel_weights
from rigconsole.planning.errors import PlanConflict, PlanRefused
from rigconsole.planning.goals import Goal, goal_candidates
from rigconsole.planning.planner import dense_states, plan_motion
from rigconsole.planning.timing import time_path
from support.planning import CAPS, CFG, KIN, LIMITS, checker_for, random_valid, world_for

BASE = CFG.guard.base_margin_m
PCFG = CFG.planning


@pytest.fixture(scope="module")
def gap_world() -> CollisionWorld:
    return world_for("wall_gap", spacing_m=0.01)


def test_compiled_segments_and_self_clearance_match_the_numpy_reference() -> None:
    checker = checker_for(CollisionWorld.empty())
    q = np.random.default_rng(0).uniform(checker.q_min_rad, checker.q_max_rad, (200, 5))
    p0, p1 = checker.segments(q)
    r0, r1 = CAPS.segments(q)
    assert np.allclose(p0, r0, atol=1e-12) and np.allclose(p1, r1, atol=1e-12)
    ref, _ = CAPS.self_clearance(r0, r1)
    assert np.allclose(checker.self_clearance(q), ref, atol=1e-9)


def test_travel_bound_covers_every_capsule_point_along_an_edge() -> None:
    """No capsule end moves farther than travel_m(dq) along a straight joint-space edge."""
    checker = checker_for(CollisionWorld.empty())
    rng = np.random.default_rng(1)
    qa = rng.uniform(checker.q_min_rad, checker.q_max_rad, (300, 5))
    qb = qa + rng.normal(0, 0.3, (300, 5))
    bound = checker.travel_m(qb - qa)
    t = np.linspace(0, 1, 65)
    for a, b, lim in zip(qa, qb, bound, strict=True):
        p0, p1 = CAPS.segments(a + (b - a) * t[:, None])
        ends = np.concatenate([p0, p1], axis=1)  # (65, 2C, 3)
        path = np.sum(np.linalg.norm(np.diff(ends, axis=0), axis=2), axis=0)
        assert np.all(path <= lim * (1 + 1e-9))
    assert np.all(travel_weights(CFG.arm, CAPS) > 0)


def test_planned_paths_keep_the_margin_under_dense_brute_force_checks(
    gap_world: CollisionWorld,
) -> None:
    checker = checker_for(gap_world)
    rng = np.random.default_rng(2)
    qs = random_valid(checker, rng, 4)
    pts = gap_world.points_m
    searched = 0
    for q_start, q_goal in zip(qs[::2], qs[1::2], strict=True):
        plan = plan_motion(CFG.arm, CFG.guard, PCFG, CAPS, gap_world, q_start, [q_goal],
                           LIMITS, rng=rng, kin=KIN)  # fmt: skip
        searched += not plan.stats.direct
        assert np.allclose(plan.waypoints_rad[0], q_start)
        assert np.allclose(plan.waypoints_rad[-1], q_goal)
        # every state the planner checked, against every map point that could matter: a
        # point outside the capsule ends' box grown by PAD is farther than PAD - radius
        states = dense_states(checker, plan.waypoints_rad)
        p0, p1 = CAPS.segments(states)
        pad, floor = 0.15, CFG.guard.floor_z_m
        for i in range(len(states)):
            ends = np.concatenate([p0[i], p1[i]])
            box = np.all((pts > ends.min(axis=0) - pad) & (pts < ends.max(axis=0) + pad), axis=1)
            c = clearance_brute(pts[box], p0[i], p1[i], CAPS.radius_m, mask=CAPS.world_mask,
                                floor_z_m=floor)  # fmt: skip
            lower = min(c.clearance_m, pad - float(np.max(CAPS.radius_m[CAPS.world_mask])))
            assert lower >= BASE + PCFG.extra_clearance_m - 1e-9
        self_c, _ = CAPS.self_clearance(p0, p1)
        assert np.min(self_c) >= CFG.guard.self_margin_m
        assert plan.length_rad <= plan.raw_length_rad + 1e-9  # shortcutting never lengthens
    assert searched >= 1  # at least one pair needed the tree search, not the straight edge


def test_time_parameterization_respects_the_limits_and_stays_on_the_edges() -> None:
    w1 = [0.8, -1.0, 0.9, -0.8, 1.0]
    wps = np.array([[0, -1.5, 1.2, -0.5, 0], w1, w1, [-0.3, -1.2, 1.0, -0.2, 0.0]])
    v, a = LIMITS.v_max_rad_s * 0.5, LIMITS.a_max_rad_s2
    timed = time_path(wps, v_max_rad_s=v, a_max_rad_s2=a, jerk_time_s=0.05, dt_s=0.01)
    q, t = timed.q_rad, timed.t_s
    assert np.allclose(q[0], wps[0]) and np.allclose(q[-1], wps[-1])
    dt = np.diff(t)
    vel = np.diff(q, axis=0) / dt[:, None]
    assert np.all(np.abs(vel) <= v * (1 + 1e-6) + 1e-9)
    acc = np.diff(vel, axis=0) / (0.5 * (dt[1:] + dt[:-1]))[:, None]
    assert np.all(np.abs(acc) <= a * 1.05 + 1e-6)
    # every sample lies on one of the straight edges
    edges = [(w0, w1) for w0, w1 in itertools.pairwise(wps) if np.any(w1 != w0)]
    for sample in q:
        assert min(_off_segment(sample, w0, w1) for w0, w1 in edges) < 1e-9
    assert timed.duration_s == pytest.approx(t[-1])


def _off_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    d = b - a
    s = np.clip(np.dot(p - a, d) / np.dot(d, d), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + s * d)))


def test_a_joint_goal_outside_the_limits_is_refused_naming_the_joint() -> None:
    with pytest.raises(PlanRefused) as err:
        goal_candidates(Goal(q_rad=(0.0, 1.5, 0.0, 0.0, 0.0)), KIN, lambda _: None, [])
    assert err.value.reason == "outside_limits" and "shoulder" in str(err.value)
    assert err.value.details["joint"] == "shoulder"


def test_a_tcp_goal_out_of_reach_is_refused_with_the_reach() -> None:
    with pytest.raises(PlanRefused) as err:
        goal_candidates(Goal(tcp_m=(1.2, 0.0, 0.3)), KIN, lambda _: None, [])
    assert err.value.reason == "out_of_reach" and "reach" in str(err.value)


def test_a_tcp_goal_tries_every_ik_branch() -> None:
    goal = Goal(tcp_m=(0.35, 0.05, 0.30), pitch_rad=-1.2, roll_rad=0.3)
    cands = goal_candidates(goal, KIN, lambda _: None, [])
    assert len(cands) >= 2
    for q in cands:
        pose = KIN.tool_pose(q)
        assert np.allclose(pose.position_m, goal.tcp_m, atol=1e-9)
        assert math.isclose(pose.pitch_rad, goal.pitch_rad, abs_tol=1e-9)


def test_an_unknown_pose_is_refused_listing_the_known_ones() -> None:
    with pytest.raises(PlanRefused) as err:
        goal_candidates(Goal(pose="moon"), KIN, lambda _: None, ["home", "scan"])
    assert err.value.reason == "unknown_pose" and "home, scan" in str(err.value)


def test_a_goal_in_collision_is_refused_naming_the_closest_link(gap_world: CollisionWorld) -> None:
    # the wrist in the wall beside the window
    goal = KIN.ik_all((0.44, 0.35, 0.3), 0.0, 0.0)
    start = np.array(CFG.arm.named_poses["home"])
    with pytest.raises(PlanRefused) as err:
        plan_motion(CFG.arm, CFG.guard, PCFG, CAPS, gap_world, start, goal, LIMITS,
                    rng=np.random.default_rng(0))  # fmt: skip
    assert err.value.reason == "goal_in_collision"
    link = err.value.details["link"]
    assert link in CAPS.names and link in str(err.value)


def test_no_path_within_the_budget_says_what_was_tried(gap_world: CollisionWorld) -> None:
    checker = checker_for(gap_world)
    goal = [g for g in KIN.ik_all((0.56, 0.0, 0.33), 0.3, 0.0) if checker.valid(g[None])[0]]
    start = next(
        q
        for q in random_valid(checker, np.random.default_rng(3), 20)
        if not any(checker.edge_free(q, g) for g in goal)
    )  # needs a real search
    tiny = PCFG.model_copy(update={"time_budget_s": 1e-4})
    with pytest.raises(PlanRefused) as err:
        plan_motion(CFG.arm, CFG.guard, tiny, CAPS, gap_world, start, goal, LIMITS,
                    rng=np.random.default_rng(0))  # fmt: skip
    assert err.value.reason == "no_path"
    assert "iterations" in str(err.value) and err.value.details["tried"][0]["timed_out"]


def test_a_start_inside_the_margin_is_a_conflict_not_a_plan() -> None:
    start = np.array(CFG.arm.named_poses["scan"])
    p0, p1 = CAPS.segments(start)
    tip = 0.5 * (p0[CAPS.index("finger_a")] + p1[CAPS.index("finger_a")])
    world = CollisionWorld.build(tip[None] + np.array([[0.0, 0.0, -0.02]]), floor_z_m=0.0)
    with pytest.raises(PlanConflict) as err:
        plan_motion(CFG.arm, CFG.guard, PCFG, CAPS, world, start,
                    [np.array(CFG.arm.named_poses["home"])], LIMITS,
                    rng=np.random.default_rng(0))  # fmt: skip
    assert err.value.reason == "start_in_collision"


def test_a_start_just_outside_the_planning_margin_plans_with_a_relaxed_margin() -> None:
    start = np.array(CFG.arm.named_poses["scan"])
    p0, p1 = CAPS.segments(start)
    c = CAPS.index("gripper_body")
    low = p0[c] if p0[c, 2] < p1[c, 2] else p1[c]
    # a point below the gripper: clearance between the guard's margin and the planner's
    gap = BASE + 0.006
    world = CollisionWorld.build((low - [0, 0, CAPS.radius_m[c] + gap])[None], floor_z_m=0.0)
    plan = plan_motion(CFG.arm, CFG.guard, PCFG, CAPS, world, start,
                       [np.array(CFG.arm.named_poses["home"])], LIMITS,
                       rng=np.random.default_rng(0))  # fmt: skip
    assert BASE <= plan.margins.world_m < BASE + PCFG.extra_clearance_m

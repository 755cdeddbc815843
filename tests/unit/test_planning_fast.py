"""The compiled whole-edge check against the reference (every sample through
``StateChecker.valid``): same answers on many seeded random edges, in open and tight scenes."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from rigconsole.collision import CollisionWorld
from rigconsole.planning import planner
from rigconsole.planning.checker import StateChecker
from rigconsole.planning.planner import plan_motion
from support.planning import CAPS, CFG, KIN, LIMITS, checker_for, random_valid, world_for


@pytest.fixture(scope="module", params=["wall_gap", "shelf"])
def checker(request: pytest.FixtureRequest) -> StateChecker:
    return checker_for(world_for(str(request.param), spacing_m=0.01))


def _edges(checker: StateChecker, seed: int, n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Long edges between valid states, short ones around them, edges leaving the limits, and
    edges between random (often invalid) states."""
    rng = np.random.default_rng(seed)
    qs = random_valid(checker, rng, 2 * n)
    out = list(zip(qs[:n], qs[n:], strict=True))
    out += [
        (q, q + rng.normal(0, s, 5))
        for q, s in zip(qs[:n], np.geomspace(1e-4, 0.6, n), strict=True)
    ]
    out += [
        (q, rng.uniform(checker.q_min_rad - 0.3, checker.q_max_rad + 0.3)) for q in qs[n : n + 20]
    ]
    lo, hi = checker.q_min_rad, checker.q_max_rad
    out += [(rng.uniform(lo, hi), rng.uniform(lo, hi)) for _ in range(40)]  # either end may clash
    out += [(q, q) for q in qs[:3]]
    return out


def test_edge_free_agrees_with_the_reference_on_random_edges(checker: StateChecker) -> None:
    edges = _edges(checker, 10, 150)
    got = [checker.edge_free(a, b) for a, b in edges]
    ref = [checker.edge_free_reference(a, b) for a, b in edges]
    assert got == ref
    assert 0 < sum(got) < len(got)  # both outcomes exercised


def test_edge_reach_finds_the_same_valid_prefix_as_the_reference(checker: StateChecker) -> None:
    edges = _edges(checker, 11, 150)
    partial = 0
    for a, b in edges:
        n_ok, samples = checker.edge_reach(a, b)
        n_ref, ref = checker.edge_reach_reference(a, b)
        assert n_ok == n_ref
        np.testing.assert_array_equal(samples, ref)
        partial += 1 < n_ok < len(samples)
    assert partial > 0


def test_the_fast_check_uses_the_slack_margins_and_counts_states() -> None:
    """A state exactly as valid() judges it with slack; states_checked counts what was checked."""
    checker = checker_for(world_for("wall_gap", spacing_m=0.01))
    rng = np.random.default_rng(12)
    q = rng.uniform(checker.q_min_rad, checker.q_max_rad, (400, 5))
    ok = checker.valid(q)
    for qi, oki in zip(q, ok, strict=True):
        assert checker.edge_free(qi, qi) == bool(oki)
    before = checker.states_checked
    qa, qb = q[0], q[0] + 0.01
    n = checker.edge_count(qa, qb)
    if checker.edge_free(qa, qb):
        assert checker.states_checked - before == n + 1


def test_the_reference_mode_plans_the_same_path(monkeypatch: pytest.MonkeyPatch) -> None:
    """fast=False routes every edge through valid(): the same searches, the same answer (the
    Python reference search, rrt.py, which takes the checker as given)."""
    world = world_for("wall_gap", spacing_m=0.01)
    qs = random_valid(checker_for(world), np.random.default_rng(13), 2)
    plans = []
    for fast in (True, False):
        monkeypatch.setattr(planner, "StateChecker", functools.partial(StateChecker, fast=fast))
        plans.append(plan_motion(CFG.arm, CFG.guard, CFG.planning, CAPS, world, qs[0], [qs[1]],
                                 LIMITS, rng=np.random.default_rng(5), kin=KIN,
                                 compiled=False))  # fmt: skip
    np.testing.assert_array_equal(plans[0].waypoints_rad, plans[1].waypoints_rad)
    assert plans[0].stats.iterations == plans[1].stats.iterations
    assert plans[0].stats.states_checked <= plans[1].stats.states_checked


def test_an_empty_world_and_the_floor_agree_with_the_reference() -> None:
    checker = checker_for(CollisionWorld.empty(floor_z_m=CFG.guard.floor_z_m))
    edges = _edges(checker, 14, 60)
    assert [checker.edge_free(a, b) for a, b in edges] == [
        checker.edge_free_reference(a, b) for a, b in edges
    ]
    assert [checker.edge_reach(a, b)[0] for a, b in edges] == [
        checker.edge_reach_reference(a, b)[0] for a, b in edges
    ]

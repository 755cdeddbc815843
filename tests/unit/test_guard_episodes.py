"""Safety in simulation: random jog sequences near obstacles never bring the arm into contact."""

from __future__ import annotations

import pytest

from rigconsole.bench.guard_episodes import EpisodeEnv, make_env, run_episodes
from rigconsole.bench.guard_truth import run_truth

EPISODES = 500


@pytest.fixture(scope="module")
def env() -> EpisodeEnv:
    return make_env(seed=3)  # the map's uncertainty takes a while on a loaded machine: once


@pytest.mark.timeout(1200)
def test_random_jogging_near_obstacles_never_touches_the_world(env: EpisodeEnv) -> None:
    stats = run_episodes(EPISODES, ticks=24, seed=3, env=env)
    assert stats.episodes == EPISODES
    assert stats.contacts == 0, stats.as_dict()
    assert stats.self_contacts == 0, stats.as_dict()
    # the episodes really went close: the guard, not luck, kept them out
    # (the map's own uncertainty, about 1.4 cm at this 1 cm spacing, is kept on top)
    assert stats.min_true_clearance_m < env.cfg.guard.base_margin_m + 0.02
    assert stats.min_true_clearance_m >= env.cfg.guard.base_margin_m - 0.0075


TRUTH_EPISODES = 200


@pytest.mark.timeout(900)
def test_what_the_guard_cannot_see_never_brings_the_arm_into_true_contact(env: EpisodeEnv) -> None:
    """No map (never acknowledged), override held throughout, maps thinned to 25 % and 10 %
    (random and whole rows), and plans on a thinned map: judged by the true geometry."""
    s = run_truth(TRUTH_EPISODES, ticks=24, plans=4, seed=5, env=env)
    assert s.episodes == TRUTH_EPISODES, s.as_dict()
    assert s.unmapped_contacts == 0, s.as_dict()
    # (unmapped_not_retreat_ticks is reported, not yet held to 0: see the note)
    assert s.override_contacts == 0 and s.min_true_clearance_override_m >= 0.0, s.as_dict()
    assert s.sparse_contacts == 0, s.as_dict()
    assert s.planner_paths >= 1 and s.planner_below_base_margin == 0, s.as_dict()
    assert s.min_true_clearance_planner_m >= env.cfg.guard.base_margin_m, s.as_dict()

"""Safety in simulation: random jog sequences near obstacles never bring the arm into contact."""

from __future__ import annotations

from rigconsole.bench.guard_episodes import make_env, run_episodes

EPISODES = 500


def test_random_jogging_near_obstacles_never_touches_the_world() -> None:
    env = make_env(seed=3)
    stats = run_episodes(EPISODES, ticks=24, seed=3, env=env)
    assert stats.episodes == EPISODES
    assert stats.contacts == 0, stats.as_dict()
    assert stats.self_contacts == 0, stats.as_dict()
    # the episodes really went close: the guard, not luck, kept them out
    assert stats.min_true_clearance_m < env.cfg.guard.base_margin_m + 0.01
    assert stats.min_true_clearance_m >= env.cfg.guard.base_margin_m - 0.0075

"""``rigconsole bench guard``: clearance kernels at 1e3..1e6 points against the old method,
map build times, the planner's batch query, and guard episodes in the simulator."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

from rigconsole.bench.guard_episodes import make_env, run_episodes
from rigconsole.bench.guard_kernels import run_kernels
from rigconsole.bench.guard_truth import run_truth


def run(*, quick: bool = False) -> Iterator[dict[str, Any]]:
    sizes = (1e3, 1e4, 1e5) if quick else (1e3, 1e4, 1e5, 1e6)
    by_size: dict[int, dict[str, Any]] = {}
    for row in run_kernels(sizes=sizes):
        by_size[int(row.get("points", row.get("n_points", 0)))] = row
        yield row
    episodes = 200 if quick else 10_000
    env = make_env(seed=11)
    stats = run_episodes(episodes, ticks=40, seed=11, env=env)
    yield {"case": "episodes", **stats.as_dict()}
    truth = run_truth(100 if quick else 2_000, ticks=40, plans=10 if quick else 60, seed=12,
                      env=env)  # fmt: skip
    yield {"case": "truth_episodes", **truth.as_dict()}
    big = by_size.get(1_000_000, by_size.get(100_000, {}))
    mid = by_size.get(100_000, {})
    yield {
        "bench": "guard",
        "median_us_1e5": mid.get("median_us"),
        "median_us_1e6": by_size.get(1_000_000, {}).get("median_us"),
        "ratio_vs_old_1e5": mid.get("ratio_vs_old"),
        "build_ms_1e6": by_size.get(1_000_000, {}).get("build_ms"),
        "batch1000_ms": big.get("batch1000_ms"),
        "episodes": stats.episodes,
        "contacts": stats.contacts,
        "self_contacts": stats.self_contacts,
        "min_true_clearance_m": stats.min_true_clearance_m,
        "base_margin_m": env.cfg.guard.base_margin_m,
        "guard_tick_ms": round(stats.wall_s / max(stats.ticks, 1) * 1000, 3),
        # what the guard cannot see, judged by the simulator's true geometry (guard_truth.py)
        "truth_episodes": truth.episodes,
        "unmapped_contacts": truth.unmapped_contacts,
        "unmapped_not_retreat_ticks": truth.unmapped_not_retreat_ticks,
        "override_contacts": truth.override_contacts,
        "min_true_clearance_override_m": truth.min_true_clearance_override_m,
        "sparse_contacts": truth.sparse_contacts,
        "min_true_clearance_sparse_m": truth.min_true_clearance_sparse_m,
        "planner_paths": truth.planner_paths,
        "planner_below_base_margin": truth.planner_below_base_margin,
        "min_true_clearance_planner_m": truth.min_true_clearance_planner_m,
    }

"""``rigconsole bench guard``: clearance kernels at 1e3..1e6 points against the old method,
map build times, the planner's batch query, and guard episodes in the simulator."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

from rigconsole.bench.guard_episodes import make_env, run_episodes
from rigconsole.bench.guard_kernels import run_kernels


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
    }

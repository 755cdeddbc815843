"""The load and soak benches' arithmetic: tick-gap estimate, counter deltas, soak summary,
and the /proc process-tree reader on this very process."""

from __future__ import annotations

import os

from rigconsole.bench import proctree
from rigconsole.bench.load import _counter_delta
from rigconsole.bench.load_clients import TickSeen
from rigconsole.bench.soak import summarize


def test_tick_gap_estimate_finds_the_long_tick() -> None:
    seen = TickSeen()
    t = 0.0
    for tick in range(0, 50):
        t += 0.040 if tick == 20 else 0.010  # one 40 ms period among 10 ms ones
        if tick % 3 == 0 or tick in (19, 20):
            seen.pairs[tick] = t
    est = seen.max_period_ms(10.0)
    assert abs(est["ms"] - 40.0) < 1e-6
    assert est["adjacent_pairs"] >= 1


def test_state_lines_are_parsed_without_json() -> None:
    seen = TickSeen()
    seen.add_text(b'{"loop":{"rate_hz":100.0,"tick":123,"t_s":45.5,"period_ms_p99":10.2}}')
    assert seen.pairs == {123: 45.5}


def test_counter_delta_sums_timeout_fields() -> None:
    first = {"ptu": {"timeouts": 1, "replies": 9}, "range": {"timeouts": 0}}
    last = {"ptu": {"timeouts": 3, "replies": 99}, "range": {"timeouts": 2}}
    assert _counter_delta(first, last) == 4
    assert _counter_delta(None, None) is None


def _row(t_min: float, rss: float, fds: int = 30, threads: int = 20) -> dict[str, object]:
    return {"t_min": t_min, "rss_mb": rss, "fds": fds, "threads": threads, "db_bytes": 0,
            "wal_bytes": 0, "period_ms_p99": 10.0, "quiet": True}  # fmt: skip


def test_soak_summary_slope_after_warmup() -> None:
    # 100 MB during warm-up, then 1 MB per 10 minutes: 6 MB/h
    rows = [_row(0, 200), _row(2, 300)] + [_row(5 + i, 300 + i / 10) for i in range(26)]
    s = summarize(rows, 30, 5)
    assert abs(s["rss_slope_mb_per_h"] - 6.0) < 0.01
    assert s["fd_growth"] == 0 and s["thread_growth"] == 0
    assert s["targets"]["rss_slope_le_1_mb_per_h"] is False


def test_soak_summary_growth_ignores_one_straggler() -> None:
    rows = [_row(5 + i, 300, fds=30 + (i == 20), threads=20 + (i == 25)) for i in range(26)]
    s = summarize(rows, 30, 5)
    assert s["fd_growth"] == 0 and s["thread_growth"] == 0
    grown = [_row(5 + i, 300, fds=30 + i) for i in range(26)]
    assert summarize(grown, 30, 5)["fd_growth"] > 2


def test_proctree_reads_this_process() -> None:
    pid = os.getpid()
    assert pid in proctree.tree_pids(pid)
    s = proctree.sample(pid)
    assert s.pids >= 1 and s.threads >= 1 and s.fds >= 3 and s.rss_bytes > 1e6
    assert proctree.cpu_s(pid) > 0
    assert proctree.start_ticks(pid) == proctree.start_ticks(pid)

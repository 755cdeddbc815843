"""Event log retention by age and by size, with an injected wall clock; recent entries page
through ``after_id`` exactly as before."""

from __future__ import annotations

import time
from pathlib import Path

from rigconsole.storage.db import Database, EventLog
from rigconsole.storage.retention import EventRetention, prune_events

DAY = 86400.0
NOW = 1_800_000_000.0


def _log(tmp: Path, ages_days: list[float]) -> EventLog:
    events = EventLog(Database(tmp / "events.db"))
    for i, age in enumerate(ages_days):
        events._insert(NOW - age * DAY, "test", "system", f"event {i}", {"i": i})
    return events


def test_events_older_than_the_age_limit_are_pruned_and_recent_ones_kept(tmp_path: Path) -> None:
    events = _log(tmp_path, [100, 95, 91, 30, 1, 0])
    before = [e.id for e in events.page(limit=1000)]
    pruned = prune_events(events.db, now_unix_s=NOW, max_age_s=90 * DAY, max_rows=1000)
    assert pruned.by_age == 3 and pruned.by_size == 0
    after = events.page(limit=1000)
    assert [e.id for e in after] == before[3:]
    assert [e.message for e in after] == ["event 3", "event 4", "event 5"]
    events.close()


def test_beyond_the_row_limit_the_oldest_go_and_paging_is_unaffected(tmp_path: Path) -> None:
    events = _log(tmp_path, [0.0] * 50)
    ids = [e.id for e in events.page(limit=1000)]
    pruned = prune_events(events.db, now_unix_s=NOW, max_age_s=90 * DAY, max_rows=20)
    assert pruned.by_size == 30 and events.count() == 20
    page = events.page(after_id=ids[35], limit=5)
    assert [e.id for e in page] == ids[36:41]
    assert events.page(after_id=0, limit=1)[0].id == ids[30]
    new_id = events.record("after", "a new event")
    assert new_id > ids[-1]  # ids are never reused
    events.close()


def test_retention_runs_at_start_and_then_periodically(tmp_path: Path) -> None:
    clock = [NOW]
    events = _log(tmp_path, [0.0, 0.0])
    retention = EventRetention(
        events, max_age_s=10 * DAY, max_rows=1000, period_s=0.05, wall_clock=lambda: clock[0]
    )
    retention.start()
    assert events.count() == 2  # nothing old yet
    clock[0] = NOW + 11 * DAY  # both events are now 11 days old
    deadline = time.monotonic() + 5.0
    while events.count() and time.monotonic() < deadline:
        time.sleep(0.02)
    retention.stop()
    assert events.count() == 0
    events.close()

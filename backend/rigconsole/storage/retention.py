"""Event log retention: events older than ``events_max_age_s`` go, and beyond the newest
``events_max_rows`` the oldest go (config ``[storage]``). Applied once at start-up and then
every ``events_prune_period_s`` on its own thread, never on the event loop or the control loop.

Only the oldest rows are deleted, and ids are never reused (AUTOINCREMENT), so paging
``GET /api/events?after_id=`` through recent entries is unaffected.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from rigconsole.storage.db import Database, EventLog

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Pruned:
    by_age: int
    by_size: int


def prune_events(db: Database, *, now_unix_s: float, max_age_s: float, max_rows: int) -> Pruned:
    """Delete events older than ``max_age_s`` and all but the newest ``max_rows``."""
    cutoff = now_unix_s - max_age_s
    by_age = db.execute("DELETE FROM events WHERE t_unix_s < ?", (cutoff,)).rowcount
    rows = db.query("SELECT id FROM events ORDER BY id DESC LIMIT 1 OFFSET ?", (max_rows,))
    by_size = 0
    if rows:
        by_size = db.execute("DELETE FROM events WHERE id <= ?", (int(rows[0][0]),)).rowcount
    return Pruned(max(0, by_age), max(0, by_size))


class EventRetention:
    """Prunes the event log at start and then periodically on a daemon thread.

    ``wall_clock`` gives Unix seconds (injected for tests)."""

    def __init__(
        self,
        events: EventLog,
        *,
        max_age_s: float,
        max_rows: int,
        period_s: float,
        wall_clock: Callable[[], float] = time.time,
    ) -> None:
        self.events = events
        self.max_age_s = max_age_s
        self.max_rows = max_rows
        self.period_s = period_s
        self.wall_clock = wall_clock
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def prune_now(self) -> Pruned:
        self.events.flush()  # nothing queued is lost or counted twice
        pruned = prune_events(
            self.events.db,
            now_unix_s=self.wall_clock(),
            max_age_s=self.max_age_s,
            max_rows=self.max_rows,
        )
        if pruned.by_age or pruned.by_size:
            log.info("event log: %d old and %d surplus events pruned", *pruned.__dict__.values())
        return pruned

    def start(self) -> None:
        """Prune now (on the caller's thread: start-up), then every period on a thread."""
        self.prune_now()
        self._thread = threading.Thread(target=self._run, name="event-retention", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            try:
                self.prune_now()
            except Exception:  # a locked or closing database: try again next period
                log.exception("event log pruning failed")

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

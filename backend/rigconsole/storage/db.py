"""The SQLite event log (WAL mode). Thread-safe: one connection guarded by a lock.

Every event has wall time, kind, the role that caused it (or "system"), a message and JSON data.
"""

from __future__ import annotations

import json
import logging
import queue
import sqlite3
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

SCHEMA = """
CREATE TABLE IF NOT EXISTS events (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    t_unix_s REAL NOT NULL,
    kind TEXT NOT NULL,
    role TEXT NOT NULL,
    message TEXT NOT NULL,
    data TEXT NOT NULL DEFAULT '{}'
);
CREATE INDEX IF NOT EXISTS events_kind ON events(kind);
"""


@dataclass(frozen=True)
class Event:
    id: int
    t_unix_s: float
    kind: str
    role: str
    message: str
    data: dict[str, Any]


class Database:
    def __init__(self, path: str | Path) -> None:
        self.path = str(path)
        if self.path != ":memory:":
            Path(self.path).parent.mkdir(parents=True, exist_ok=True)
        self._conn = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
        self._lock = threading.Lock()
        with self._lock:
            self._conn.execute("PRAGMA journal_mode=WAL")
            self._conn.execute("PRAGMA synchronous=NORMAL")
            self._conn.executescript(SCHEMA)

    def execute(self, sql: str, params: tuple[Any, ...] = ()) -> sqlite3.Cursor:
        with self._lock:
            return self._conn.execute(sql, params)

    def query(self, sql: str, params: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
        with self._lock:
            return self._conn.execute(sql, params).fetchall()

    def journal_mode(self) -> str:
        return str(self.query("PRAGMA journal_mode")[0][0])

    def close(self) -> None:
        with self._lock:
            self._conn.close()


class EventLog:
    """``record`` writes at once; ``post`` queues for a writer thread, so the control loop never
    waits for the disk. Readers flush the queue first, so nothing posted is missed."""

    def __init__(self, db: Database) -> None:
        self.db = db
        self._queue: queue.Queue[tuple[float, str, str, str, dict[str, Any]] | None] = queue.Queue(
            maxsize=10_000
        )
        self.dropped = 0  # events lost because the queue was full (never expected)
        # called with (t_unix_s, kind, role, message, data) for every event, on the caller's
        # thread: a listener must only hand it on (the flight recorder queues it)
        self.listeners: list[Callable[[float, str, str, str, dict[str, Any]], None]] = []
        self._writer = threading.Thread(target=self._write_loop, name="event-writer", daemon=True)
        self._writer.start()

    def post(
        self, kind: str, message: str, *, role: str = "system", data: dict[str, Any] | None = None
    ) -> None:
        t = time.time()
        self._tell(t, kind, role, message, data or {})
        try:
            self._queue.put_nowait((t, kind, role, message, data or {}))
        except queue.Full:  # never block the caller
            self.dropped += 1

    def _tell(self, t: float, kind: str, role: str, message: str, data: dict[str, Any]) -> None:
        for listener in self.listeners:
            try:
                listener(t, kind, role, message, data)
            except Exception:  # a listener must never fail the event
                log.exception("event listener failed")

    def _write_loop(self) -> None:
        while True:
            item = self._queue.get()
            try:
                if item is None:
                    return
                t, kind, role, message, data = item
                self._insert(t, kind, role, message, data)
            finally:
                self._queue.task_done()

    def flush(self) -> None:
        self._queue.join()

    def close(self) -> None:
        self.flush()
        self._queue.put(None)
        self._writer.join(timeout=2.0)

    def _insert(self, t: float, kind: str, role: str, message: str, data: dict[str, Any]) -> int:
        cur = self.db.execute(
            "INSERT INTO events (t_unix_s, kind, role, message, data) VALUES (?, ?, ?, ?, ?)",
            (t, kind, role, message, json.dumps(data, default=str)),
        )
        return int(cur.lastrowid or 0)

    def record(
        self, kind: str, message: str, *, role: str = "system", data: dict[str, Any] | None = None
    ) -> int:
        self.flush()
        t = time.time()
        self._tell(t, kind, role, message, data or {})
        return self._insert(t, kind, role, message, data or {})

    def page(self, *, after_id: int = 0, limit: int = 100, kind: str | None = None) -> list[Event]:
        self.flush()
        sql = "SELECT id, t_unix_s, kind, role, message, data FROM events WHERE id > ?"
        params: list[Any] = [after_id]
        if kind:
            sql += " AND kind = ?"
            params.append(kind)
        sql += " ORDER BY id LIMIT ?"
        params.append(limit)
        rows = self.db.query(sql, tuple(params))
        return [Event(r[0], r[1], r[2], r[3], r[4], json.loads(r[5])) for r in rows]

    def count(self, kind: str | None = None) -> int:
        self.flush()
        if kind:
            return int(self.db.query("SELECT COUNT(*) FROM events WHERE kind = ?", (kind,))[0][0])
        return int(self.db.query("SELECT COUNT(*) FROM events")[0][0])

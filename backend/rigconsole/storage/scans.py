"""Scans in the console's SQLite database (the same WAL database as the event log).

Every scan keeps its kind, parameters, start and end (wall time), duration on the devices'
clock, status (running, complete, incomplete, cancelled, failed), its coverage of the pattern,
the arm pose it was taken at, reading and point counts, its raw readings (float64 (N, 6)) and
the points themselves (base frame, metres, float32 (N, 3) little-endian). The
active map selection is one row: NULL means "the latest complete scan" (the default).
A scan left "running" by a process that died is marked failed when the store opens, and
listed in :attr:`ScanStore.interrupted` (the scan service logs an event for each).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from rigconsole.storage.db import Database

F64 = NDArray[np.float64]

SCHEMA = (
    """CREATE TABLE IF NOT EXISTS scans (
        id INTEGER PRIMARY KEY AUTOINCREMENT,
        kind TEXT NOT NULL,
        status TEXT NOT NULL,
        parameters TEXT NOT NULL DEFAULT '{}',
        started_unix_s REAL NOT NULL,
        ended_unix_s REAL,
        duration_s REAL,
        q_rad TEXT,
        reading_count INTEGER NOT NULL DEFAULT 0,
        point_count INTEGER NOT NULL DEFAULT 0,
        progress REAL NOT NULL DEFAULT 0,
        message TEXT NOT NULL DEFAULT '',
        role TEXT NOT NULL DEFAULT 'system',
        points BLOB,
        coverage TEXT,
        readings BLOB
    )""",
    """CREATE TABLE IF NOT EXISTS active_map (
        id INTEGER PRIMARY KEY CHECK (id = 1),
        scan_ids TEXT
    )""",
)
_COLUMNS = (
    "id, kind, status, parameters, started_unix_s, ended_unix_s, duration_s, q_rad, "
    "reading_count, point_count, message, role, progress, coverage"
)
READING_COLUMNS = 6  # t_s, pan_rad, tilt_rad, volts left, volts right, pass id (float32 each)


@dataclass(frozen=True)
class ScanRecord:
    id: int
    kind: str
    status: str
    parameters: dict[str, Any]
    started_unix_s: float
    ended_unix_s: float | None
    duration_s: float | None
    q_rad: list[float] | None
    reading_count: int
    point_count: int
    message: str
    role: str
    progress: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        out = dict(self.__dict__)
        out.pop("extra")
        out.update(self.extra)
        out["frame"] = "base"
        return out


def _record(row: tuple[Any, ...]) -> ScanRecord:
    return ScanRecord(
        id=int(row[0]),
        kind=row[1],
        status=row[2],
        parameters=json.loads(row[3]),
        started_unix_s=float(row[4]),
        ended_unix_s=row[5],
        duration_s=row[6],
        q_rad=None if row[7] is None else json.loads(row[7]),
        reading_count=int(row[8]),
        point_count=int(row[9]),
        message=row[10],
        role=row[11],
        progress=float(row[12]),
        extra={"coverage": json.loads(row[13])} if row[13] else {},
    )


def points_to_blob(points_m: F64) -> bytes:
    return np.ascontiguousarray(np.asarray(points_m).reshape(-1, 3), dtype="<f4").tobytes()


def _readings_blob(readings: F64) -> bytes:
    rows = np.asarray(readings, dtype="<f8").reshape(-1, READING_COLUMNS)
    return np.ascontiguousarray(rows).tobytes()


def blob_to_points(blob: bytes | None) -> F64:
    if not blob:
        return np.empty((0, 3))
    return np.frombuffer(blob, dtype="<f4").reshape(-1, 3).astype(np.float64)


class ScanStore:
    def __init__(self, db: Database) -> None:
        self.db = db
        for statement in SCHEMA:
            db.execute(statement)
        columns = {row[1] for row in db.query("PRAGMA table_info(scans)")}
        if "progress" not in columns:  # a database from before progress was stored
            db.execute("ALTER TABLE scans ADD COLUMN progress REAL NOT NULL DEFAULT 0")
        for name, kind in (("coverage", "TEXT"), ("readings", "BLOB")):  # before coverage
            if name not in columns:
                db.execute(f"ALTER TABLE scans ADD COLUMN {name} {kind}")
        # scans left "running" by a process that died: failed, and remembered for an event
        rows = db.query(
            "UPDATE scans SET status = 'failed', message = 'interrupted: the console stopped "
            "while the scan ran' WHERE status = 'running' RETURNING id, kind"
        )
        self.interrupted: list[tuple[int, str]] = sorted((int(r[0]), str(r[1])) for r in rows)

    # ---- scans ---------------------------------------------------------------------------
    def create(
        self, kind: str, parameters: dict[str, Any], q_rad: list[float] | None, role: str
    ) -> int:
        cur = self.db.execute(
            "INSERT INTO scans (kind, status, parameters, started_unix_s, q_rad, role) "
            "VALUES (?, 'running', ?, ?, ?, ?)",
            (
                kind,
                json.dumps(parameters),
                time.time(),
                None if q_rad is None else json.dumps(q_rad),
                role,
            ),
        )
        return int(cur.lastrowid or 0)

    def finish(
        self,
        scan_id: int,
        *,
        status: str,
        points_m: F64,
        reading_count: int,
        duration_s: float | None,
        message: str = "",
        progress: float = 1.0,
        coverage: dict[str, Any] | None = None,
        readings: F64 | None = None,
    ) -> None:
        """``readings`` (N, 6): the raw readings (READING_COLUMNS), kept so a scan can be
        resumed and its map rebuilt; ``coverage``: mapping/coverage.py's figures."""
        self.db.execute(
            "UPDATE scans SET status = ?, ended_unix_s = ?, duration_s = ?, reading_count = ?, "
            "point_count = ?, message = ?, points = ?, progress = ?, coverage = ?, "
            "readings = ? WHERE id = ?",
            (
                status,
                time.time(),
                duration_s,
                reading_count,
                int(np.asarray(points_m).shape[0]),
                message,
                points_to_blob(points_m),
                progress,
                None if coverage is None else json.dumps(coverage),
                None if readings is None else _readings_blob(readings),
                scan_id,
            ),
        )

    def set_pose(self, scan_id: int, q_rad: list[float]) -> None:
        """The arm pose that places the scan's readings (the one measured once it was held)."""
        self.db.execute("UPDATE scans SET q_rad = ? WHERE id = ?", (json.dumps(q_rad), scan_id))

    def readings(self, scan_id: int) -> F64 | None:
        """(R, 6) the scan's raw readings, or None (imports, scans from before they were kept)."""
        rows = self.db.query("SELECT readings FROM scans WHERE id = ?", (scan_id,))
        if not rows or rows[0][0] is None:
            return None
        return np.frombuffer(rows[0][0], dtype="<f8").reshape(-1, 6).copy()

    def complete_ids(self, limit: int) -> list[int]:
        """The newest ``limit`` complete scans (imports left out), oldest first."""
        rows = self.db.query(
            "SELECT id FROM scans WHERE status = 'complete' AND kind != 'import' "
            "ORDER BY id DESC LIMIT ?",
            (limit,),
        )
        return sorted(int(r[0]) for r in rows)

    def reopen(self, scan_id: int) -> None:
        """Mark a finished scan running again (it is being resumed)."""
        self.db.execute("UPDATE scans SET status = 'running' WHERE id = ?", (scan_id,))

    def add_complete(
        self, kind: str, points_m: F64, parameters: dict[str, Any], role: str, message: str = ""
    ) -> int:
        """Store a finished scan in one statement (imports): all of it or nothing."""
        now = time.time()
        cur = self.db.execute(
            "INSERT INTO scans (kind, status, parameters, started_unix_s, ended_unix_s, "
            "point_count, message, role, points, progress) "
            "VALUES (?, 'complete', ?, ?, ?, ?, ?, ?, ?, 1.0)",
            (
                kind,
                json.dumps(parameters),
                now,
                now,
                int(points_m.shape[0]),
                message,
                role,
                points_to_blob(points_m),
            ),
        )
        return int(cur.lastrowid or 0)

    def get(self, scan_id: int) -> ScanRecord | None:
        rows = self.db.query(f"SELECT {_COLUMNS} FROM scans WHERE id = ?", (scan_id,))
        return _record(rows[0]) if rows else None

    def recent(self, *, limit: int = 100, before_id: int | None = None) -> list[ScanRecord]:
        sql, params = f"SELECT {_COLUMNS} FROM scans", []
        if before_id is not None:
            sql += " WHERE id < ?"
            params.append(before_id)
        rows = self.db.query(sql + " ORDER BY id DESC LIMIT ?", (*params, limit))
        return [_record(r) for r in rows]

    def points(self, scan_id: int) -> F64:
        rows = self.db.query("SELECT points FROM scans WHERE id = ?", (scan_id,))
        return blob_to_points(rows[0][0]) if rows else np.empty((0, 3))

    def delete(self, scan_id: int) -> bool:
        return bool(self.db.execute("DELETE FROM scans WHERE id = ?", (scan_id,)).rowcount)

    def latest_complete(self) -> int | None:
        rows = self.db.query(
            "SELECT id FROM scans WHERE status = 'complete' AND kind != 'import' "
            "ORDER BY id DESC LIMIT 1"
        )
        return int(rows[0][0]) if rows else None

    # ---- the active map ------------------------------------------------------------------
    def selection(self) -> list[int] | None:
        """The chosen scan ids, or None for the default (the latest complete scan)."""
        rows = self.db.query("SELECT scan_ids FROM active_map WHERE id = 1")
        if not rows or rows[0][0] is None:
            return None
        return [int(i) for i in json.loads(rows[0][0])]

    def set_selection(self, scan_ids: list[int] | None) -> None:
        value = None if scan_ids is None else json.dumps(sorted(set(scan_ids)))
        self.db.execute(
            "INSERT INTO active_map (id, scan_ids) VALUES (1, ?) "
            "ON CONFLICT(id) DO UPDATE SET scan_ids = excluded.scan_ids",
            (value,),
        )

    def active_ids(self) -> list[int]:
        chosen = self.selection()
        if chosen is not None:
            return chosen
        latest = self.latest_complete()
        return [] if latest is None else [latest]

    def union(self, scan_ids: list[int]) -> F64:
        chunks = [self.points(i) for i in scan_ids]
        return np.concatenate(chunks) if chunks else np.empty((0, 3))

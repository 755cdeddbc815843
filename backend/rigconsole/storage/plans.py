"""Plans and saved poses in SQLite (the console's database, storage/db.py).

A plan row keeps its goal, summary, waypoints and how it ended; the sampled trajectory lives in
memory only (a plan from before a restart is stale anyway: the world version starts afresh).
Saved poses are the operator's named configurations ("save the current configuration as ...").
A plan left "executing" by a process that died is marked aborted when the store opens and
listed in :attr:`PlanStore.interrupted` (the plan service logs an event for each).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from typing import Any

from rigconsole.storage.db import Database

SCHEMA = """
CREATE TABLE IF NOT EXISTS plans (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    t_unix_s REAL NOT NULL,
    role TEXT NOT NULL,
    status TEXT NOT NULL,
    goal TEXT NOT NULL,
    summary TEXT NOT NULL,
    waypoints TEXT NOT NULL,
    reason TEXT NOT NULL DEFAULT ''
);
CREATE TABLE IF NOT EXISTS saved_poses (
    name TEXT PRIMARY KEY,
    q_rad TEXT NOT NULL,
    t_unix_s REAL NOT NULL,
    role TEXT NOT NULL
);
"""


@dataclass(frozen=True)
class PlanRow:
    id: int
    t_unix_s: float
    role: str
    status: str
    goal: dict[str, Any]
    summary: dict[str, Any]
    waypoints_rad: list[list[float]]
    reason: str


class PlanStore:
    def __init__(self, db: Database) -> None:
        self.db = db
        for stmt in SCHEMA.split(";"):
            if stmt.strip():
                db.execute(stmt)
        # plans left "executing" by a process that died: aborted, remembered for an event
        rows = db.query(
            "UPDATE plans SET status = 'aborted', reason = 'interrupted: the console stopped "
            "while the plan ran' WHERE status = 'executing' RETURNING id"
        )
        self.interrupted: list[int] = sorted(int(r[0]) for r in rows)

    # ---- plans ------------------------------------------------------------------------------
    def add(
        self,
        role: str,
        status: str,
        goal: dict[str, Any],
        summary: dict[str, Any],
        waypoints_rad: list[list[float]],
    ) -> int:
        cur = self.db.execute(
            "INSERT INTO plans (t_unix_s, role, status, goal, summary, waypoints) "
            "VALUES (?, ?, ?, ?, ?, ?)",
            (
                time.time(),
                role,
                status,
                json.dumps(goal),
                json.dumps(summary),
                json.dumps(waypoints_rad),
            ),
        )
        return int(cur.lastrowid or 0)

    def set_status(self, plan_id: int, status: str, reason: str = "") -> None:
        self.db.execute(
            "UPDATE plans SET status = ?, reason = ? WHERE id = ?", (status, reason, plan_id)
        )

    def get(self, plan_id: int) -> PlanRow | None:
        rows = self.db.query(
            "SELECT id, t_unix_s, role, status, goal, summary, waypoints, reason FROM plans "
            "WHERE id = ?",
            (plan_id,),
        )
        return _row(rows[0]) if rows else None

    def recent(self, limit: int = 50) -> list[PlanRow]:
        rows = self.db.query(
            "SELECT id, t_unix_s, role, status, goal, summary, waypoints, reason FROM plans "
            "ORDER BY id DESC LIMIT ?",
            (limit,),
        )
        return [_row(r) for r in rows]

    # ---- saved poses ------------------------------------------------------------------------
    def save_pose(self, name: str, q_rad: list[float], role: str) -> None:
        self.db.execute(
            "INSERT INTO saved_poses (name, q_rad, t_unix_s, role) VALUES (?, ?, ?, ?) "
            "ON CONFLICT(name) DO UPDATE SET q_rad = excluded.q_rad, "
            "t_unix_s = excluded.t_unix_s, role = excluded.role",
            (name, json.dumps(q_rad), time.time(), role),
        )

    def pose(self, name: str) -> list[float] | None:
        rows = self.db.query("SELECT q_rad FROM saved_poses WHERE name = ?", (name,))
        return [float(v) for v in json.loads(rows[0][0])] if rows else None

    def poses(self) -> dict[str, list[float]]:
        rows = self.db.query("SELECT name, q_rad FROM saved_poses ORDER BY name")
        return {str(r[0]): [float(v) for v in json.loads(r[1])] for r in rows}

    def delete_pose(self, name: str) -> bool:
        cur = self.db.execute("DELETE FROM saved_poses WHERE name = ?", (name,))
        return cur.rowcount > 0


def _row(r: tuple[Any, ...]) -> PlanRow:
    return PlanRow(
        int(r[0]),
        float(r[1]),
        str(r[2]),
        str(r[3]),
        json.loads(r[4]),
        json.loads(r[5]),
        json.loads(r[6]),
        str(r[7]),
    )

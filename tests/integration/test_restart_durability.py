"""After a crash (kill -9 leaves a scan "running" and a plan "executing" in SQLite), the next
start says so in the event log; the event log's retention runs at start-up."""

from __future__ import annotations

import json
import time
from pathlib import Path

from rigconsole.storage.db import Database
from rigconsole.storage.plans import PlanStore
from rigconsole.storage.scans import ScanStore
from support.app import OP, console

Q = [0.0, -1.0, 1.0, -0.5, 0.0]
SUMMARY = {
    "q_start_rad": Q,
    "q_goal_rad": Q,
    "waypoints_rad": [Q, Q],
    "duration_s": 1.0,
    "path_length_rad": 0.0,
}


def _crashed_database(path: Path) -> None:
    """What a killed console leaves: a running scan, an executing plan, a very old event."""
    db = Database(path)
    ScanStore(db)
    PlanStore(db)
    db.execute(
        "INSERT INTO scans (kind, status, parameters, started_unix_s, role) "
        "VALUES ('main', 'running', '{}', ?, 'operator')",
        (time.time() - 60,),
    )
    db.execute(
        "INSERT INTO plans (t_unix_s, role, status, goal, summary, waypoints) "
        "VALUES (?, 'operator', 'executing', '{}', ?, '[]')",
        (time.time() - 60, json.dumps(SUMMARY)),
    )
    db.execute(
        "INSERT INTO events (t_unix_s, kind, role, message) VALUES (?, 'ancient', 'system', 'x')",
        (time.time() - 400 * 86400,),
    )
    db.close()


def test_a_scan_and_a_plan_interrupted_by_a_crash_get_events_at_the_next_start(
    tmp_path: Path,
) -> None:
    _crashed_database(tmp_path / "events.db")
    with console(tmp_path) as c:
        events = c.get("/api/events?limit=1000", headers=OP).json()["events"]
        kinds = {e["kind"]: e for e in events}
        assert kinds["scan_interrupted"]["data"] == {"id": 1, "kind": "main"}
        assert kinds["plan_interrupted"]["data"] == {"id": 1}
        assert "ancient" not in kinds  # older than storage.events_max_age_s: pruned at start
        scan = c.get("/api/scans/1", headers=OP).json()
        assert scan["status"] == "failed" and "interrupted" in scan["message"]
        plan = c.get("/api/plans/1", headers=OP).json()
        assert plan["status"] == "aborted" and "interrupted" in plan["reason"]
    with console(tmp_path) as c:  # once only: a clean restart logs nothing more
        events = c.get("/api/events?kind=scan_interrupted", headers=OP).json()["events"]
        assert len(events) == 1

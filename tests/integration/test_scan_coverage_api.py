"""A scan that could not read at its planned density ends ``incomplete`` with its coverage
and why, and a resume rescans only the missing part at the same pose (REST, simulated rig)."""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient

from rigconsole.mapping.patterns import ScanIO
from support.app import OP, SUP, console, home, wait_for

# three short rows: 0.1 rad each at 0.1 rad/s, 1 s apiece in real time, where the reading
# loop has the sensor's whole 38 ms per reading (the product's min_coverage, 0.9)
SMALL = {"kind": "main", "pan_min_rad": -0.05, "pan_max_rad": 0.05, "tilt_min_rad": -0.14,
         "tilt_max_rad": 0.0, "tilt_step_rad": 0.07, "pan_speed_rad_s": 0.1}  # fmt: skip


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    tmp = tmp_path_factory.mktemp("coverage")
    defaults = tmp / "defaults.toml"
    # the product's min_coverage, said here; homing shortened (it is not what is tested)
    defaults.write_text(
        "[scan]\nmin_coverage = 0.9\n[arm]\nhoming_time_s = 1.0\ninitialize_time_s = 0.5\n"
    )
    with console(tmp, time_scale=1.0, config_file=defaults) as c:
        home(c)
        yield c


def _post(c: TestClient, url: str, body: dict[str, Any] | None = None) -> Any:
    for _ in range(20):  # scans are rate limited: wait out a 429 as a tester must
        r = c.post(url, headers=OP, json=body)
        if r.status_code != 429:
            return r
        time.sleep(float(r.headers.get("Retry-After", "1")))
    raise AssertionError("still rate limited")


def _finished(c: TestClient, scan_id: int) -> dict[str, Any]:
    def done() -> bool:
        return c.get(f"/api/scans/{scan_id}", headers=SUP).json()["status"] != "running"

    wait_for(done, timeout_s=60)
    return c.get(f"/api/scans/{scan_id}", headers=SUP).json()  # type: ignore[no-any-return]


def test_a_scan_that_lost_readings_is_incomplete_and_a_resume_completes_it(
    client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    read = ScanIO.voltages

    def slow_on_the_top_row(io: ScanIO) -> tuple[float, float]:
        if abs(io.position()[1]) < 0.02:  # the top row (tilt 0): a reader 10x too slow
            io.clock.sleep(9 * io.period_s)
        return read(io)

    monkeypatch.setattr(ScanIO, "voltages", slow_on_the_top_row)
    first = _finished(client, int(_post(client, "/api/scans", SMALL).json()["id"]))
    assert first["status"] == "incomplete", first
    cov = first["coverage"]
    assert 0 in cov["missing"] and cov["fraction"] < 0.9
    assert cov["readings_taken"] < cov["readings_planned"]
    assert "resume" in first["message"] and "%" in first["message"]
    # the default map is the latest *complete* scan: an incomplete one is not used silently
    assert first["active_map"] is False

    monkeypatch.setattr(ScanIO, "voltages", read)
    r = _post(client, f"/api/scans/{first['id']}/resume")
    assert r.status_code == 202, r.json()
    second = _finished(client, first["id"])
    assert second["status"] == "complete", second
    assert 0 not in second["coverage"]["missing"] and second["coverage"]["fraction"] >= 0.9
    assert second["reading_count"] > first["reading_count"]
    assert second["point_count"] >= first["point_count"]
    kinds = [e["kind"] for e in client.get("/api/events", headers=SUP).json()["events"]]
    assert "scan_resumed" in kinds and "scan_incomplete" in kinds


def test_only_an_incomplete_scan_can_be_resumed_and_nothing_changes_otherwise(
    client: TestClient,
) -> None:
    scan_id = int(_post(client, "/api/scans", SMALL).json()["id"])
    client.post(f"/api/scans/{scan_id}/cancel", headers=OP)
    done = _finished(client, scan_id)
    assert done["status"] == "cancelled"
    r = _post(client, f"/api/scans/{scan_id}/resume")
    assert r.status_code == 409 and r.json()["error"] == "scan_not_incomplete"
    assert client.get(f"/api/scans/{scan_id}", headers=SUP).json() == done
    assert _post(client, "/api/scans/999999/resume").status_code == 404

"""Scans end to end through REST on the simulated rig: the real PTU and range drivers over
ptys, the map feeding the guard, a PTU fault mid-scan, imports, the map across a restart."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from support.app import OP, SUP, console, home, wait_for

# a small sector in front of the arm at the home pose: the wall is about 0.5 m ahead
SMALL = {
    "kind": "main",
    "pan_min_rad": -0.3,
    "pan_max_rad": 0.3,
    "tilt_min_rad": -0.14,
    "tilt_max_rad": 0.0,
    "tilt_step_rad": 0.07,
    "pan_speed_rad_s": 0.1,  # slow: more readings per sweep at 50x simulated speed
}
# the same sector in 43 rows: a scan that runs long enough to interrupt, seeing the wall throughout
LONG = {**SMALL, "tilt_min_rad": -0.42, "tilt_step_rad": 0.01}


def state(client: TestClient) -> dict[str, Any]:
    r = client.get("/api/state", headers=OP)
    assert r.status_code == 200
    return r.json()  # type: ignore[no-any-return]


def scan(client: TestClient, scan_id: int) -> dict[str, Any]:
    r = client.get(f"/api/scans/{scan_id}", headers=SUP)
    assert r.status_code == 200
    return r.json()  # type: ignore[no-any-return]


def post_scan(c: TestClient, body: dict[str, Any]) -> Any:
    """POST /api/scans as a tester should: scans are rate limited (config/limits.toml), so a
    429 is waited out for its Retry-After. The first other answer."""
    for _ in range(20):
        r = c.post("/api/scans", headers=OP, json=body)
        if r.status_code != 429:
            return r
        time.sleep(float(r.headers.get("Retry-After", "1")))
    raise AssertionError("still rate limited")


def start_scan(c: TestClient, body: dict[str, Any]) -> int:
    r = post_scan(c, body)
    assert r.status_code == 202, r.json()
    return int(r.json()["id"])


def finished(client: TestClient, scan_id: int, timeout_s: float = 30.0) -> dict[str, Any]:
    wait_for(lambda: scan(client, scan_id)["status"] != "running", timeout_s=timeout_s)
    return scan(client, scan_id)


def settle(c: TestClient) -> None:
    """Wait until the arm has stopped (a scan needs it still)."""
    time.sleep(0.05)

    def still() -> bool:
        robot = state(c)["robot"]
        return max(abs(v) for v in robot["qd_rad_s"]) < 1e-4

    wait_for(still, timeout_s=10)


@contextlib.contextmanager
def scanning_time_scale(c: TestClient, scale: float = 5.0) -> Iterator[None]:
    """Run the simulated rig slower while a scan must reach its density: at the tests' 50x the
    reading loop gets too little real time per sensor period, more so on a loaded machine
    (tests/support/fast_sim.toml). A tester does the same through the scenario API."""
    before = state(c)["sim"]["time_scale"]
    assert c.put("/api/sim/time-scale", headers=OP, json={"time_scale": scale}).status_code == 200
    try:
        yield
    finally:
        c.put("/api/sim/time-scale", headers=OP, json={"time_scale": before})


@pytest.fixture(scope="module")
def rig_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("scans")


@pytest.fixture(scope="module")
def client(rig_dir: Path) -> Iterator[TestClient]:
    with console(rig_dir) as c:
        home(c)  # scans run at the home pose: the sensors look up at the wall, 0.5 m ahead
        yield c


def test_a_main_scan_runs_through_rest_holds_the_arm_and_feeds_the_guard(
    client: TestClient,
) -> None:
    rig = client.app.state.rig  # type: ignore[attr-defined]
    with scanning_time_scale(client):
        r = client.post("/api/scans", headers=OP, json={**SMALL, "tilt_min_rad": -0.42})
        assert r.status_code == 202
        scan_id = r.json()["id"]
        assert rig.scanner.active == scan_id
        # the arm is held still while the scan runs
        jog = {"mode": "joint", "velocity": [0.3, 0, 0, 0, 0], "duration_s": 0.2}
        assert client.post("/api/robot/jog", headers=OP, json=jog).status_code == 409
        home = {"pose": "home"}
        assert client.post("/api/robot/goto", headers=OP, json=home).status_code == 409
        assert client.post("/api/scans", headers=OP, json=SMALL).status_code == 409
        assert state(client)["scan"]["id"] == scan_id
        done = finished(client, scan_id, timeout_s=60.0)
    assert done["status"] == "complete" and done["progress"] == 1.0
    assert done["kind"] == "main" and done["parameters"]["pan_max_rad"] == 0.3
    assert len(done["q_rad"]) == 5 and done["point_count"] > 20
    assert state(client)["scan"] == {
        "id": scan_id,
        "kind": "main",
        "status": "complete",
        "progress": 1.0,
        "point_count": done["point_count"],
    }
    # the wall at x = 0.60..0.64 m: the points lie on it
    pts = np.array(client.get(f"/api/scans/{scan_id}/points", headers=SUP).json()["points_m"])
    assert pts.shape == (done["point_count"], 3)
    truth = rig.sim_world.distance_to_surface(pts)
    # (at 50x simulated speed a pty round trip lasts ~0.1 simulated s, so the PTU moves
    # between the position reads; the accuracy at real-time speed is the benchmark's)
    assert float(np.median(truth)) < 0.025
    # the latest complete scan is the active map and the guard's collision world
    wait_for(lambda: rig.world.current().n_points == done["point_count"])
    m = client.get("/api/map", headers=SUP).json()
    assert m["scan_ids"] == [scan_id] and m["point_count"] == done["point_count"]
    assert m["default"] is True
    # after the scan the arm moves again
    assert client.post("/api/robot/jog", headers=OP, json=jog).status_code == 200
    wait_for(lambda: max(abs(v) for v in state(client)["robot"]["qd_rad_s"]) < 1e-4)
    settle(client)


def test_scan_points_come_as_json_3dmapdata_and_ply(client: TestClient) -> None:
    scan_id = start_scan(client, SMALL)
    n = finished(client, scan_id)["point_count"]
    txt = client.get(f"/api/scans/{scan_id}/points?format=txt", headers=SUP)
    assert txt.status_code == 200 and int(txt.text.splitlines()[0]) == n
    assert len(txt.text.splitlines()) == 1 + 3 * n
    ply = client.get(f"/api/scans/{scan_id}/points?format=ply", headers=SUP).text
    assert f"element vertex {n}" in ply
    assert client.get(f"/api/scans/{scan_id}/points?format=xyz", headers=SUP).status_code == 422
    listed = client.get("/api/scans", headers=SUP).json()["scans"]
    assert listed[0]["id"] == scan_id


def test_bad_scan_requests_are_refused_with_typed_errors(client: TestClient) -> None:
    post = lambda body: client.post("/api/scans", headers=OP, json=body)  # noqa: E731
    assert post({"kind": "sideways"}).status_code == 422
    assert post({"kind": "main", "pan_min_rad": 1.0, "pan_max_rad": -1.0}).status_code == 422
    assert post({"kind": "main", "pan_min_rad": -3.0}).status_code == 422  # beyond the PTU
    assert post({"kind": "main", "tilt_step_rad": 0.0}).status_code == 422
    assert post({"kind": "local", "pan_speed_rad_s": 0.3}).status_code == 422  # not a local field
    assert post({"kind": "local", "repetitions": 6}).status_code == 422
    r = client.post(
        "/api/scans",
        headers=OP,
        content=b'{"kind": "main", "pan_min_rad": NaN}',
    )
    assert r.status_code == 422
    assert client.post("/api/scans", headers=SUP, json=SMALL).status_code == 403
    assert client.get("/api/scans/99999", headers=SUP).status_code == 404
    assert client.post("/api/scans/99999/cancel", headers=OP).status_code == 404
    assert client.put("/api/map", headers=OP, json={"scan_ids": [99999]}).status_code == 422


def test_a_local_scan_keeps_one_point_per_step_and_sensor(client: TestClient) -> None:
    body = {
        "kind": "local",
        "half_width_pan_rad": 0.07,
        "half_width_tilt_rad": 0.035,
        "step_rad": 0.035,
        "repetitions": 7,
    }
    assert (
        client.put("/api/ptu", headers=OP, json={"pan_rad": 0.0, "tilt_rad": -0.1}).status_code
        == 200
    )
    scan_id = start_scan(client, body)
    done = finished(client, scan_id)
    assert done["status"] == "complete", done["message"]
    assert done["reading_count"] == 5 * 3  # a 5 x 3 grid of steps
    assert 0 < done["point_count"] <= 2 * 15


def test_a_local_scan_centres_where_asked_even_while_the_ptu_is_still_on_its_way(
    client: TestClient,
) -> None:
    """PUT /ptu returns before the head arrives; a local scan started at once used to centre on
    wherever the head was on its way (a tester's rescan of a moved pipe then looked elsewhere
    and the guard never learnt of it). An explicit centre is where the grid goes."""
    body = {"kind": "local", "half_width_pan_rad": 0.07, "half_width_tilt_rad": 0.035,
            "step_rad": 0.035, "centre_pan_rad": 0.6, "centre_tilt_rad": -0.1}  # fmt: skip
    put = client.put("/api/ptu", headers=OP, json={"pan_rad": -0.6, "tilt_rad": 0.2})
    assert put.status_code == 200
    scan_id = start_scan(client, body)
    done = finished(client, scan_id)
    assert done["status"] == "complete", done["message"]
    coverage = done["coverage"]
    assert coverage["centre"] == [0.6, -0.1]
    assert coverage["fraction"] == 1.0, coverage  # every step of the grid around the centre
    assert done["reading_count"] == 5 * 3


def test_a_bad_local_scan_centre_is_refused_and_starts_no_scan(client: TestClient) -> None:
    listed = lambda: [s["id"] for s in client.get("/api/scans", headers=SUP).json()["scans"]]  # noqa: E731
    before = listed()
    for body, field in [
        ({"kind": "local", "centre_pan_rad": 0.1}, "centre_tilt_rad"),  # half a centre
        ({"kind": "local", "centre_tilt_rad": 0.1}, "centre_pan_rad"),
        ({"kind": "main", "centre_pan_rad": 0.1, "centre_tilt_rad": 0.0}, "centre_pan_rad"),
        ({"kind": "local", "centre_pan_rad": 9.0, "centre_tilt_rad": 0.0}, "centre_pan_rad"),
        ({"kind": "local", "centre_pan_rad": 0.0, "centre_tilt_rad": -9.0}, "centre_tilt_rad"),
    ]:
        r = post_scan(client, body)
        assert r.status_code == 422, (body, r.text)
        assert field in r.text, (body, r.text)
    assert listed() == before  # no scan was created


def test_cancel_ends_the_scan_cancelled_with_its_points(client: TestClient) -> None:
    scan_id = start_scan(client, LONG)
    wait_for(
        lambda: (
            scan(client, scan_id)["point_count"] > 10
            or scan(client, scan_id)["status"] != "running"
        ),
        timeout_s=30,
    )
    assert scan(client, scan_id)["status"] == "running", scan(client, scan_id)
    r = client.post(f"/api/scans/{scan_id}/cancel", headers=OP)
    assert r.status_code == 200 and r.json()["status"] == "cancelled"
    assert r.json()["point_count"] > 0
    assert 0.0 < r.json()["progress"] < 1.0  # how far it got
    assert client.post(f"/api/scans/{scan_id}/cancel", headers=OP).status_code == 409


def test_a_scan_fails_if_the_arm_is_moved_by_a_path_that_bypasses_the_refusal(
    client: TestClient,
) -> None:
    rig = client.app.state.rig  # type: ignore[attr-defined]
    scan_id = start_scan(client, LONG)
    wait_for(
        lambda: (
            scan(client, scan_id)["point_count"] > 10
            or scan(client, scan_id)["status"] != "running"
        ),
        timeout_s=30,
    )
    assert scan(client, scan_id)["status"] == "running", scan(client, scan_id)
    # the simulated arm is pushed (no motion request would pass the arbiter's hold)
    q = np.array(state(client)["robot"]["q_rad"]) + np.array([0, 0, 0, 0, 0.1])
    rig.core.call("sim", action="place", q_rad=q)
    done = finished(client, scan_id)
    assert done["status"] == "failed" and "moved" in done["message"]
    settle(client)


def test_a_ptu_fault_mid_scan_fails_the_scan_keeps_its_points_and_the_driver_recovers(
    client: TestClient,
) -> None:
    rig = client.app.state.rig  # type: ignore[attr-defined]
    q_before = np.array(state(client)["robot"]["setpoint_q_rad"])
    scan_id = start_scan(client, LONG)
    wait_for(
        lambda: (
            scan(client, scan_id)["point_count"] > 20
            or scan(client, scan_id)["status"] != "running"
        ),
        timeout_s=30,
    )
    assert scan(client, scan_id)["status"] == "running", scan(client, scan_id)
    rig.core.call("sim", action="ptu_silent", on=True)
    try:
        done = finished(client, scan_id)
        assert done["status"] == "failed" and "ptu" in done["message"]
        assert done["point_count"] > 0
        pts = client.get(f"/api/scans/{scan_id}/points", headers=SUP).json()["points_m"]
        assert len(pts) == done["point_count"]
        assert state(client)["ptu"]["fault"] is not None
        assert client.post("/api/scans", headers=OP, json=SMALL).status_code == 503
        # the arm was not touched and still answers
        assert np.allclose(state(client)["robot"]["setpoint_q_rad"], q_before, atol=1e-6)
        jog = {"mode": "joint", "velocity": [0, 0, 0, 0, 0.2], "duration_s": 0.1}
        assert client.post("/api/robot/jog", headers=OP, json=jog).status_code == 200
        # a failed scan is not the default map
        assert client.get("/api/map", headers=SUP).json()["scan_ids"] != [scan_id]
    finally:
        rig.core.call("sim", action="ptu_silent", on=False)
    wait_for(lambda: state(client)["ptu"]["fault"] is None, timeout_s=15)
    settle(client)
    again = start_scan(client, SMALL)
    assert finished(client, again)["status"] == "complete"
    kinds = [e["kind"] for e in client.get("/api/events?limit=1000", headers=OP).json()["events"]]
    assert "scan_failed" in kinds and "device_recovered" in kinds


def test_imports_refuse_bad_content_by_line_and_the_map_survives_a_restart(
    tmp_path: Path,
) -> None:
    good = "3\n0.5\n0.5\n0.5\n0.0\n0.1\n0.2\n0.3\n0.3\n0.3\n"
    with console(tmp_path) as c:
        for text, line in (
            ("3\n0.5\n0.5\n", 4),
            ("2\n1\nx\n1\n1\n1\n1\n", 3),
            ("1\n0.1\nnan\n0.2\n", 3),
            ("two\n", 1),
        ):
            r = c.post("/api/scans/import", headers=OP, content=text.encode())
            assert r.status_code == 422, text
            assert f"line {line}" in r.json()["detail"]
        assert c.get("/api/scans", headers=SUP).json()["scans"] == []
        r = c.post("/api/scans/import", headers=OP, content=good.encode())
        assert r.status_code == 201
        scan_id = r.json()["id"]
        assert r.json()["kind"] == "import" and r.json()["point_count"] == 3
        m = c.put("/api/map", headers=OP, json={"scan_ids": [scan_id]}).json()
        assert m == {"scan_ids": [scan_id], "point_count": 3, "default": False}
    with console(tmp_path) as c:
        rig = c.app.state.rig  # type: ignore[attr-defined]
        assert c.get("/api/map", headers=SUP).json()["scan_ids"] == [scan_id]
        wait_for(lambda: rig.world.current().n_points == 3)
        pts = np.array(c.get(f"/api/scans/{scan_id}/points", headers=SUP).json()["points_m"])
        assert np.allclose(pts, [[0.5, 0.0, 0.3], [0.5, 0.1, 0.3], [0.5, 0.2, 0.3]], atol=1e-6)
        assert c.delete(f"/api/scans/{scan_id}", headers=OP).status_code == 200
        wait_for(lambda: rig.world.current().n_points == 0)
        assert c.get("/api/map", headers=SUP).json()["scan_ids"] == []

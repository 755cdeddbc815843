"""The scenario API (/api/sim/) end to end through REST on the simulated rig: obstacles in the
true world that the guard learns of only by scanning, per-device faults as the drivers see
them, the time scale, the power-on reset, typed errors and the event log."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from support.app import OP, SUP, console, home, wait_for

CRATE = {
    "kind": "box",
    "name": "crate",
    "centre_m": [0.3, -0.3, 0.1],
    "half_extents_m": [0.1, 0.1, 0.1],
}


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    with console(tmp_path_factory.mktemp("sim")) as c:
        home(c)
        yield c


def state(c: TestClient) -> dict[str, Any]:
    r = c.get("/api/state", headers=OP)
    assert r.status_code == 200
    return r.json()  # type: ignore[no-any-return]


def names(c: TestClient) -> list[str]:
    return [o["name"] for o in c.get("/api/sim/obstacles", headers=OP).json()["obstacles"]]


def kinds_since(c: TestClient, after_id: int) -> list[str]:
    r = c.get("/api/events", headers=OP, params={"after_id": after_id, "limit": 200})
    return [e["kind"] for e in r.json()["events"]]


def last_event_id(c: TestClient) -> int:
    events = c.get("/api/events", headers=OP, params={"limit": 1}).json()["events"]
    return int(events[-1]["id"]) if events else 0


def test_scenario_routes_are_operator_only(client: TestClient) -> None:
    assert client.get("/api/sim").status_code == 401
    assert client.get("/api/sim", headers=SUP).status_code == 403
    assert client.post("/api/sim/obstacles", headers=SUP, json=CRATE).status_code == 403
    assert (
        client.put("/api/sim/time-scale", headers=SUP, json={"time_scale": 2.0}).status_code == 403
    )


def test_an_obstacle_is_added_moved_and_removed_in_the_true_world_only(client: TestClient) -> None:
    before = last_event_id(client)
    world_version = client.get("/api/sim/faults", headers=OP).json()["world_version"]
    r = client.post("/api/sim/obstacles", headers=OP, json=CRATE)
    assert r.status_code == 201, r.text
    assert r.json()["half_extents_m"] == [0.1, 0.1, 0.1] and r.json()["radius_m"] is None
    assert "crate" in names(client)
    # the truth changed (the sensors would see it); the guard's world did not: it is unscanned
    guard = client.get("/api/guard", headers=OP).json()
    assert guard["no_map"] is True and guard["scene_primitives"] == 0
    assert client.get("/api/sim/faults", headers=OP).json()["world_version"] == world_version + 1
    moved = client.post(
        "/api/sim/obstacles/crate/move", headers=OP, json={"by_m": [0.0, -0.1, 0.0]}
    )
    assert moved.status_code == 200 and moved.json()["centre_m"] == pytest.approx([0.3, -0.4, 0.1])
    turned = client.post("/api/sim/obstacles/crate/move", headers=OP, json={"yaw_rad": 0.5})
    assert turned.json()["yaw_rad"] == 0.5 and turned.json()["centre_m"][1] == pytest.approx(-0.4)
    left = client.delete("/api/sim/obstacles/crate", headers=OP)
    assert left.status_code == 200 and "crate" not in [o["name"] for o in left.json()["obstacles"]]
    kinds = kinds_since(client, before)
    for kind in ("sim_obstacle_added", "sim_obstacle_moved", "sim_obstacle_removed"):
        assert kind in kinds


def test_moving_a_primitive_into_the_arm_changes_the_true_clearance(client: TestClient) -> None:
    clear_before = state(client)["sim"]["true_clearance_m"]
    sphere = {
        "kind": "sphere",
        "name": "ball",
        "centre_m": state(client)["robot"]["tcp_m"],
        "radius_m": 0.02,
    }
    assert client.post("/api/sim/obstacles", headers=OP, json=sphere).status_code == 201
    try:
        wait_for(lambda: state(client)["sim"]["true_clearance_m"] < 0.0)
    finally:
        client.delete("/api/sim/obstacles/ball", headers=OP)
    wait_for(lambda: state(client)["sim"]["true_clearance_m"] == pytest.approx(clear_before))


@pytest.mark.parametrize(
    ("method", "path", "body", "status", "error"),
    [
        ("post", "/api/sim/obstacles", {**CRATE, "name": "floor"}, 409, "obstacle_exists"),
        ("post", "/api/sim/obstacles", {**CRATE, "half_extents_m": [0.1, 0, 0.1]}, 422, None),
        ("post", "/api/sim/obstacles", {**CRATE, "radius_m": 0.1}, 422, None),  # not a box field
        ("post", "/api/sim/obstacles", {**CRATE, "kind": "cone"}, 422, None),
        ("post", "/api/sim/obstacles", {**CRATE, "name": "a b"}, 422, None),
        (
            "post",
            "/api/sim/obstacles",
            {"kind": "plane", "name": "p", "centre_m": [0, 0, 1], "normal": [0, 0, 0]},
            422,
            None,
        ),
        ("post", "/api/sim/obstacles/nope/move", {"by_m": [0.1, 0, 0]}, 404, "not_found"),
        ("post", "/api/sim/obstacles/pipe/move", {}, 422, None),
        ("post", "/api/sim/obstacles/pipe/move", {"by_m": [0, 0, 0], "to_m": [0, 0, 0]}, 422, None),
        ("delete", "/api/sim/obstacles/nope", None, 404, "not_found"),
        ("post", "/api/sim/faults", {"device": "ptu", "fault": "melted"}, 422, None),
        ("post", "/api/sim/faults", {"device": "range", "fault": "stuck"}, 422, None),
        (
            "post",
            "/api/sim/faults",
            {"device": "range", "fault": "stuck", "sensor": 5, "value_v": 1.0},
            422,
            "bad_request",
        ),
        (
            "post",
            "/api/sim/faults",
            {"device": "range", "fault": "silent", "value_v": 1.0},
            422,
            None,
        ),
        ("delete", "/api/sim/faults/toaster", None, 422, None),
        ("put", "/api/sim/time-scale", {"time_scale": 0.0}, 422, None),
        ("put", "/api/sim/time-scale", {"time_scale": "2"}, 422, None),
        ("post", "/api/sim/reset", {"keep_obstacles": 1}, 422, None),
    ],
)
def test_bad_scenario_requests_get_typed_errors(  # type: ignore[no-untyped-def]
    client: TestClient, method, path, body, status, error
) -> None:
    r = client.request(method, path, headers=OP, json=body)
    assert r.status_code == status, r.text
    if error is not None:
        assert r.json()["error"] == error


def test_a_stuck_range_sensor_reads_its_voltage_until_cleared(client: TestClient) -> None:
    r = client.post(
        "/api/sim/faults",
        headers=OP,
        json={"device": "range", "fault": "stuck", "sensor": 1, "value_v": 2.0},
    )
    assert r.status_code == 200 and r.json()["range_stuck_v"] == {"1": 2.0}
    # through the real BV4221 driver: 8-bit A/D steps of 5 V / 256
    wait_for(lambda: abs(state(client)["sensors"]["voltages_v"][1] - 2.0) < 0.03)
    assert client.delete("/api/sim/faults/range", headers=OP).json()["range_stuck_v"] == {}
    wait_for(lambda: abs(state(client)["sensors"]["voltages_v"][1] - 2.0) > 0.03)


def test_a_silent_range_bridge_is_a_driver_fault_that_recovers(client: TestClient) -> None:
    before = last_event_id(client)
    r = client.post("/api/sim/faults", headers=OP, json={"device": "range", "fault": "silent"})
    assert r.json()["range_silent"] is True
    wait_for(lambda: state(client)["sensors"]["fault"] is not None)
    client.delete("/api/sim/faults/range", headers=OP)
    wait_for(lambda: state(client)["sensors"]["fault"] is None, timeout_s=15)
    kinds = kinds_since(client, before)
    assert {"sim_fault", "device_fault", "sim_fault_cleared", "device_recovered"} <= set(kinds)


@pytest.mark.parametrize("fault", ["garbled", "unplugged"])
def test_a_ptu_fault_answers_503_and_the_driver_reconnects_when_cleared(
    client: TestClient, fault: str
) -> None:
    r = client.post("/api/sim/faults", headers=OP, json={"device": "ptu", "fault": fault})
    assert r.status_code == 200 and r.json()["ptu"] == fault
    wait_for(lambda: state(client)["ptu"]["fault"] is not None)
    refused = client.put("/api/ptu", headers=OP, json={"pan_rad": 0.1, "tilt_rad": 0.0})
    assert refused.status_code == 503 and refused.json()["error"] == "device_fault"
    assert client.delete("/api/sim/faults/ptu", headers=OP).json()["ptu"] is None
    wait_for(lambda: state(client)["ptu"]["fault"] is None, timeout_s=15)
    assert (
        client.put("/api/ptu", headers=OP, json={"pan_rad": 0.1, "tilt_rad": 0.0}).status_code
        == 200
    )


def test_an_arm_fault_stops_the_servo_until_cleared(client: TestClient) -> None:
    r = client.post(
        "/api/sim/faults",
        headers=OP,
        json={"device": "arm", "fault": "controller_fault", "reason": "overcurrent"},
    )
    assert r.json()["arm"] == "overcurrent"
    wait_for(lambda: state(client)["robot"]["status"] == "fault")
    client.delete("/api/sim/faults/arm", headers=OP)
    wait_for(lambda: state(client)["robot"]["status"] != "fault")


def test_the_camera_fault_is_reported_and_cleared(client: TestClient) -> None:
    r = client.post("/api/sim/faults", headers=OP, json={"device": "camera", "fault": "lost"})
    assert r.json()["camera_lost"] is True
    assert client.delete("/api/sim/faults/camera", headers=OP).json()["camera_lost"] is False


def test_the_time_scale_changes_while_running_and_shows_in_the_state(client: TestClient) -> None:
    old = state(client)["sim"]["time_scale"]
    r = client.put("/api/sim/time-scale", headers=OP, json={"time_scale": 20.0})
    assert r.status_code == 200 and r.json() == {"time_scale": 20.0}
    assert state(client)["sim"]["time_scale"] == 20.0
    assert client.get("/api/sim", headers=OP).json()["faults"]["time_scale"] == 20.0
    client.put("/api/sim/time-scale", headers=OP, json={"time_scale": old})


def test_reset_brings_the_rig_to_power_on_and_the_configured_world(client: TestClient) -> None:
    client.post("/api/sim/obstacles", headers=OP, json={**CRATE, "name": "left_behind"})
    client.post("/api/sim/faults", headers=OP, json={"device": "camera", "fault": "lost"})
    client.post(
        "/api/sim/faults", headers=OP, json={"device": "range", "fault": "stuck", "value_v": 1.0}
    )
    before = last_event_id(client)
    r = client.post("/api/sim/reset", headers=OP)
    assert r.status_code == 200, r.text
    body = r.json()
    assert [o["name"] for o in body["obstacles"]] == ["floor", "wall", "pipe"]
    faults = body["faults"]
    assert faults["camera_lost"] is False and faults["range_stuck_v"] == {}
    robot = state(client)["robot"]
    assert robot["initialized"] is False and robot["homed"] is False
    # power-cycled behind the drivers' backs: a fault until they reconnect by themselves
    assert "power cycled" in (state(client)["ptu"]["fault"] or "")
    wait_for(lambda: state(client)["ptu"]["fault"] is None, timeout_s=30)
    wait_for(lambda: state(client)["sensors"]["fault"] is None, timeout_s=30)
    assert "sim_reset" in kinds_since(client, before)
    home(client)  # and it comes up again like a freshly started rig


def test_reset_can_keep_the_scenarios_obstacles(client: TestClient) -> None:
    client.post("/api/sim/obstacles", headers=OP, json={**CRATE, "name": "kept"})
    r = client.post("/api/sim/reset", headers=OP, json={"keep_obstacles": True})
    assert "kept" in [o["name"] for o in r.json()["obstacles"]]
    client.delete("/api/sim/obstacles/kept", headers=OP)
    wait_for(lambda: state(client)["ptu"]["fault"] is None, timeout_s=30)
    home(client)


def test_a_restarted_core_gets_the_scenarios_world_again(tmp_path: Path) -> None:
    with console(tmp_path) as c:
        sphere = {"kind": "sphere", "name": "ball", "centre_m": [0.3, -0.3, 0.1], "radius_m": 0.05}
        assert c.post("/api/sim/obstacles", headers=OP, json=sphere).status_code == 201
        version = c.get("/api/sim/faults", headers=OP).json()["world_version"]
        rig = c.app.state.rig  # type: ignore[attr-defined]
        pid = rig.core.pid
        import os
        import signal

        os.kill(pid, signal.SIGKILL)
        wait_for(lambda: rig.core.pid not in (None, pid) and rig.core.up, timeout_s=120)
        wait_for(lambda: c.get("/api/sim/faults", headers=OP).status_code == 200, timeout_s=60)
        # the new core's world was replaced by the scenario's (its version counts from 0)
        wait_for(
            lambda: c.get("/api/sim/faults", headers=OP).json()["world_version"] >= 1, timeout_s=30
        )
        assert version >= 1
        assert "ball" in [
            o["name"] for o in c.get("/api/sim/obstacles", headers=OP).json()["obstacles"]
        ]

"""Every REST route, including its refusals: roles, bad input, not homed, device faults."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from support.app import ARM_DRIVERS, OP, SUP, arm_driver_config, console, home, wait_for


@pytest.fixture(scope="module", params=ARM_DRIVERS)
def client(
    tmp_path_factory: pytest.TempPathFactory, request: pytest.FixtureRequest
) -> Iterator[TestClient]:
    tmp = tmp_path_factory.mktemp("api")
    with console(tmp, config_file=arm_driver_config(tmp, request.param)) as c:
        yield c


@pytest.fixture(scope="module")
def homed(client: TestClient) -> TestClient:
    home(client)
    return client


def state(client: TestClient) -> dict:  # type: ignore[type-arg]
    return client.get("/api/state", headers=OP).json()


def test_state_has_the_fixed_shape(client: TestClient) -> None:
    s = state(client)
    assert len(s["robot"]["q_rad"]) == 5 and len(s["robot"]["tcp_m"]) == 3
    assert isinstance(s["robot"]["homed"], bool)
    assert isinstance(s["ptu"]["pan_rad"], float) and isinstance(s["ptu"]["tilt_rad"], float)
    for key in ("status", "clearance_m", "margin_m", "override"):
        assert key in s["guard"]
    assert isinstance(s["sim"]["contacts"], int)
    assert s["sim"]["true_clearance_m"] is None or s["sim"]["true_clearance_m"] > 0


def test_no_token_is_refused_with_401_and_a_reason(client: TestClient) -> None:
    r = client.get("/api/state")
    assert r.status_code == 401
    assert r.json()["error"] == "unauthorized" and "Bearer" in r.json()["detail"]
    assert client.get("/api/state", headers={"Authorization": "Bearer nope"}).status_code == 401
    assert client.get("/api/health").status_code == 200


@pytest.mark.parametrize(
    ("method", "path", "body"),
    [
        ("post", "/api/robot/initialize", None),
        ("post", "/api/robot/home", None),
        (
            "post",
            "/api/robot/jog",
            {"mode": "joint", "velocity": [0.1, 0, 0, 0, 0], "duration_s": 0.1},
        ),
        ("post", "/api/robot/stop", None),
        ("post", "/api/robot/gripper", {"action": "open"}),
        ("post", "/api/robot/goto", {"pose": "scan"}),
        ("put", "/api/ptu", {"pan_rad": 0.1, "tilt_rad": 0.0}),
        ("post", "/api/ptu/reset-heading", None),
        ("put", "/api/guard/override", {"active": True}),
        ("put", "/api/robot/speed", {"level": 1}),
    ],
)
def test_supervisors_cannot_command(client: TestClient, method: str, path: str, body) -> None:  # type: ignore[no-untyped-def]
    before = state(client)["robot"]["q_rad"]
    r = client.request(method, path, headers=SUP, json=body)
    assert r.status_code == 403
    assert "read-only" in r.json()["detail"]
    assert state(client)["robot"]["q_rad"] == before


def test_supervisors_read_state_events_ptu_and_guard(client: TestClient) -> None:
    for path in ("/api/state", "/api/events", "/api/ptu", "/api/guard"):
        assert client.get(path, headers=SUP).status_code == 200


def test_jog_before_homing_is_a_409_conflict(tmp_path: Path) -> None:
    with console(tmp_path) as c:
        r = c.post(
            "/api/robot/jog",
            headers=OP,
            json={"mode": "joint", "velocity": [0.5, 0, 0, 0, 0], "duration_s": 0.5},
        )
        assert r.status_code == 409
        assert r.json()["error"] == "not_initialized"  # the arbiter's typed reason
        assert c.post("/api/robot/home", headers=OP).status_code == 409  # not initialized
        assert c.post("/api/robot/goto", headers=OP, json={"pose": "scan"}).status_code == 409


@pytest.mark.parametrize(
    "body",
    [
        {"mode": "joint", "velocity": [2, 0, 0, 0, 0], "duration_s": 0.5},
        {"mode": "joint", "velocity": [0, 0, 0, 0], "duration_s": 0.5},
        {"mode": "joint", "velocity": [0, 0, 0, 0, 0], "duration_s": 1.5},
        {"mode": "joint", "velocity": [0, 0, 0, 0, 0], "duration_s": 0},
        {"mode": "polar", "velocity": [0, 0, 0, 0, 0], "duration_s": 0.5},
        {"mode": "joint", "velocity": ["x", 0, 0, 0, 0], "duration_s": 0.5},
        {"mode": "joint", "velocity": [0, 0, 0, 0, 0]},
        {"mode": "joint", "velocity": [0, 0, 0, 0, 0], "duration_s": 0.5, "extra": 1},
    ],
)
def test_bad_jog_is_refused_with_422_and_changes_nothing(homed: TestClient, body) -> None:  # type: ignore[no-untyped-def]
    before = state(homed)["robot"]["setpoint_q_rad"]
    r = homed.post("/api/robot/jog", headers=OP, json=body)
    assert r.status_code == 422
    assert state(homed)["robot"]["setpoint_q_rad"] == before


def test_nan_and_malformed_json_are_422_not_500(homed: TestClient) -> None:
    r = homed.post(
        "/api/robot/goto",
        headers={**OP, "content-type": "application/json"},
        content=b'{"q_rad": [NaN, 0, 0, 0, 0]}',
    )
    assert r.status_code == 422
    r = homed.post(
        "/api/robot/jog", headers={**OP, "content-type": "application/json"}, content=b"{not json"
    )
    assert r.status_code == 422
    r = homed.put(
        "/api/ptu",
        headers={**OP, "content-type": "application/json"},
        content=b'{"pan_rad": Infinity, "tilt_rad": 0}',
    )
    assert r.status_code == 422


def test_rest_jog_moves_the_joint_and_ends_by_itself(homed: TestClient) -> None:
    q0 = state(homed)["robot"]["q_rad"]
    # no map yet: motion needs the operator's held acknowledgement (control/guard.py)
    assert homed.put("/api/guard/unmapped", headers=OP, json={"active": True}).status_code == 200
    r = homed.post(
        "/api/robot/jog",
        headers=OP,
        json={"mode": "joint", "velocity": [0.5, 0, 0, 0, 0], "duration_s": 0.4},
    )
    assert r.status_code == 200
    wait_for(lambda: state(homed)["robot"]["q_rad"][0] - q0[0] > 0.01)
    wait_for(
        lambda: (
            state(homed)["robot"]["status"] == "idle" and not any(state(homed)["robot"]["qd_rad_s"])
        )
    )
    q1 = state(homed)["robot"]["q_rad"]
    # 0.4 s at half of 0.6 rad/s, under the no-map speed cap: about 0.03 rad, then it stops
    assert 0.01 < q1[0] - q0[0] < 0.2
    assert q1[1:] == pytest.approx(q0[1:], abs=1e-6)
    # release it: the acknowledgement is the operator's, held, never left behind
    assert homed.put("/api/guard/unmapped", headers=OP, json={"active": False}).status_code == 200


def test_goto_refuses_unknown_poses_and_out_of_limit_joints(homed: TestClient) -> None:
    r = homed.post("/api/robot/goto", headers=OP, json={"pose": "moon"})
    assert r.status_code == 422 and "known:" in r.json()["detail"]
    r = homed.post("/api/robot/goto", headers=OP, json={"q_rad": [0, 3.0, 0, 0, 0]})
    assert r.status_code == 422 and "shoulder" in r.json()["detail"]
    r = homed.post("/api/robot/goto", headers=OP, json={"pose": "scan", "q_rad": [0, 0, 0, 0, 0]})
    assert r.status_code == 422


def test_goto_named_pose_reaches_it(homed: TestClient) -> None:
    r = homed.post("/api/robot/goto", headers=OP, json={"pose": "scan"})
    assert r.status_code == 202
    goal = r.json()["q_goal_rad"]

    def at_goal() -> bool:
        q = state(homed)["robot"]["q_rad"]
        return max(abs(a - b) for a, b in zip(q, goal, strict=True)) < 0.003

    wait_for(at_goal, timeout_s=20)


def test_gripper_opens_and_refuses_nonsense(homed: TestClient) -> None:
    assert homed.post("/api/robot/gripper", headers=OP, json={"opening_m": 0.03}).status_code == 200
    # within one encoder count of the real gripper (5000 counts for 70 mm: 14 um)
    wait_for(lambda: abs(state(homed)["robot"]["gripper_m"] - 0.03) < 1.5e-5)
    assert homed.post("/api/robot/gripper", headers=OP, json={"opening_m": 0.09}).status_code == 422
    assert homed.post("/api/robot/gripper", headers=OP, json={}).status_code == 422


def test_ptu_moves_through_its_real_driver_and_refuses_out_of_limits(homed: TestClient) -> None:
    r = homed.put("/api/ptu", headers=OP, json={"pan_rad": 0.3, "tilt_rad": -0.2})
    assert r.status_code == 200
    sent = r.json()
    assert sent["pan_rad"] == pytest.approx(0.3, abs=0.001)  # quantized to PTU positions
    wait_for(
        lambda: abs(homed.get("/api/ptu", headers=OP).json()["pan_rad"] - sent["pan_rad"]) < 1e-9
    )
    r = homed.put("/api/ptu", headers=OP, json={"pan_rad": 3.0, "tilt_rad": 0})
    assert r.status_code == 422 and r.json()["field"] == "pan_rad"
    r = homed.post("/api/ptu/reset-heading", headers=OP)
    assert r.status_code == 200 and r.json()["pan_rad"] == 0.0


def test_speed_setting_is_validated(homed: TestClient) -> None:
    assert homed.put("/api/robot/speed", headers=OP, json={"level": 2}).status_code == 200
    wait_for(lambda: state(homed)["robot"]["speed_level"] == 2)
    assert homed.put("/api/robot/speed", headers=OP, json={"level": 9}).status_code == 422
    assert homed.put("/api/robot/speed", headers=OP, json={"level": -1}).status_code == 422


def test_override_shows_in_state_and_is_logged(homed: TestClient) -> None:
    assert homed.put("/api/guard/override", headers=OP, json={"active": True}).status_code == 200
    wait_for(lambda: state(homed)["guard"]["override"])
    assert homed.put("/api/guard/override", headers=OP, json={"active": False}).status_code == 200
    kinds = [e["kind"] for e in homed.get("/api/events?limit=1000", headers=OP).json()["events"]]
    assert "override_on" in kinds and "override_off" in kinds


def test_events_page_through_startup_and_homing(homed: TestClient) -> None:
    page = homed.get("/api/events?limit=2", headers=OP).json()
    assert len(page["events"]) == 2
    nxt = homed.get(f"/api/events?after_id={page['next_after_id']}&limit=1000", headers=OP).json()
    kinds = [e["kind"] for e in page["events"] + nxt["events"]]
    assert kinds[0] == "startup"
    assert "home" in kinds and "initialize" in kinds
    assert all(e["role"] in ("operator", "system", "supervisor") for e in nxt["events"])
    assert homed.get("/api/events?limit=0", headers=OP).status_code == 422


def test_openapi_documents_units(client: TestClient) -> None:
    spec = client.get("/openapi.json").json()
    jog = spec["components"]["schemas"]["JogRequest"]["properties"]
    assert "seconds" in jog["duration_s"]["description"]
    assert "/api/robot/jog" in spec["paths"]


def test_true_clearance_is_finite_in_simulation(homed: TestClient) -> None:
    s = state(homed)
    c = s["sim"]["true_clearance_m"]
    assert c is not None and math.isfinite(c) and c > 0
    assert s["sim"]["contacts"] == 0


def test_a_silent_ptu_is_a_503_the_rig_stays_safe_and_the_driver_recovers(
    homed: TestClient,
) -> None:
    rig = homed.app.state.rig  # type: ignore[attr-defined]
    rig.core.call("sim", action="ptu_silent", on=True)  # the emulated PTU stops answering
    try:
        r = homed.put("/api/ptu", headers=OP, json={"pan_rad": 0.2, "tilt_rad": 0.0})
        assert r.status_code == 503
        assert r.json()["device"] == "ptu"
        wait_for(lambda: state(homed)["ptu"]["fault"] is not None)
        # the arm still answers and moves
        r = homed.post(
            "/api/robot/jog",
            headers=OP,
            json={"mode": "joint", "velocity": [0, 0, 0, 0, 0.3], "duration_s": 0.2},
        )
        assert r.status_code == 200
    finally:
        rig.core.call("sim", action="ptu_silent", on=False)
    wait_for(lambda: state(homed)["ptu"]["fault"] is None, timeout_s=15)
    assert (
        homed.put("/api/ptu", headers=OP, json={"pan_rad": 0.1, "tilt_rad": 0.0}).status_code == 200
    )
    kinds = [e["kind"] for e in homed.get("/api/events?limit=1000", headers=OP).json()["events"]]
    assert "device_fault" in kinds and "device_recovered" in kinds


def test_without_a_map_the_guard_says_no_map_and_a_jog_waits_for_the_acknowledgement(
    homed: TestClient,
) -> None:
    # the setpoint (what the arm is commanded to): the measured joints may still be settling
    q0 = state(homed)["robot"]["setpoint_q_rad"]
    jog = {"mode": "joint", "velocity": [0.5, 0, 0, 0, 0], "duration_s": 0.3}
    assert homed.post("/api/robot/jog", headers=OP, json=jog).status_code == 200
    wait_for(lambda: state(homed)["robot"]["status"] == "idle")
    assert state(homed)["robot"]["setpoint_q_rad"] == pytest.approx(q0, abs=1e-9)
    guard = homed.get("/api/guard", headers=SUP).json()
    assert guard["status"] == "no_map" and guard["no_map"] and not guard["unmapped"]
    assert "uncertainty_m" in guard and "point_spacing_m" in guard
    assert homed.put("/api/guard/unmapped", headers=OP, json={"active": True}).status_code == 200
    assert homed.put("/api/guard/unmapped", headers=OP, json={"active": False}).status_code == 200

    def kinds() -> list[str]:
        events = homed.get("/api/events?limit=1000", headers=SUP).json()["events"]
        return [e["kind"] for e in events]

    wait_for(lambda: "unmapped_on" in kinds() and "unmapped_off" in kinds())
    # the planner refuses anything but a safe pose with no map
    r = homed.post("/api/plans", headers=OP, json={"q_rad": [0.3, -1.2, 1.2, -0.5, 0.0]})
    assert r.status_code == 409 and r.json()["error"] == "no_map"

"""One arbiter, one answer: during homing, a scan or a plan, every motion source — REST and
/ws/teleop alike — is refused with the same typed reason (core/arbiter.py)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient

from support.app import OP, OPERATOR, console, wait_for

JOG = {"mode": "joint", "velocity": [0.3, 0, 0, 0, 0], "duration_s": 0.2}
SCAN = {"kind": "main", "pan_min_rad": -1.2, "pan_max_rad": 1.2, "tilt_min_rad": -0.6,
        "tilt_max_rad": 0.4}  # fmt: skip
FAR = {"q_rad": [1.2, -0.2, 0.3, -1.2, 0.5]}


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    # at 2x simulated time homing takes 10 s: long enough to ask everything during it
    with console(tmp_path_factory.mktemp("arbiter"), time_scale=2.0) as c:
        yield c


def _state(c: TestClient) -> dict[str, Any]:
    return c.get("/api/state", headers=OP).json()  # type: ignore[no-any-return]


def _rest_refusals(c: TestClient) -> dict[str, Any]:
    """What every REST motion source answers now: (status, error code)."""
    calls = {
        "jog": c.post("/api/robot/jog", headers=OP, json=JOG),
        "goto": c.post("/api/robot/goto", headers=OP, json=FAR),
        "home": c.post("/api/robot/home", headers=OP),
        "gripper": c.post("/api/robot/gripper", headers=OP, json={"action": "open"}),
        "scan": c.post("/api/scans", headers=OP, json=SCAN),
        "override": c.put("/api/guard/override", headers=OP, json={"active": True}),
        "ptu": c.put("/api/ptu", headers=OP, json={"pan_rad": 0.2, "tilt_rad": 0.0}),
    }
    return {k: (r.status_code, r.json().get("error")) for k, r in calls.items()}


def _ws_refusals(c: TestClient) -> dict[str, Any]:
    """What /ws/teleop answers to a gamepad command and a head-tracked PTU target now."""
    out: dict[str, Any] = {}
    headers = {"Authorization": f"Bearer {OPERATOR}"}
    with c.websocket_connect("/ws/teleop", headers=headers) as ws:
        assert ws.receive_json()["type"] == "welcome"
        for seq, msg in enumerate(
            (
                {"type": "command", "deadman": True, "mode": "joint", "axes": [0.3, 0, 0, 0, 0]},
                {"type": "ptu", "pan_rad": 0.3, "tilt_rad": 0.0},
            ),
            start=1,
        ):
            ws.send_text(json.dumps({"v": 1, "seq": seq, "t_client_ms": 1.0, **msg}))
            out[msg["type"]] = None
            states = 0
            while states < 5:  # a refusal answers at once; five state frames without one: none
                reply = ws.receive_json()
                if reply["type"] == "error" and reply.get("seq") == seq:
                    out[msg["type"]] = reply["code"]
                    break
                states += reply["type"] == "state"
        ws.send_text(json.dumps({"v": 1, "type": "stop", "seq": 9, "t_client_ms": 1.0}))
    return out


def test_homing_refuses_every_motion_source_with_one_reason(client: TestClient) -> None:
    assert client.post("/api/robot/initialize", headers=OP).status_code == 202
    wait_for(lambda: _state(client)["robot"]["initialized"], timeout_s=20)
    wait_for(lambda: _state(client)["robot"]["busy"] is None, timeout_s=20)
    assert client.post("/api/robot/home", headers=OP).status_code == 202
    assert _state(client)["robot"]["phase"] == "homing"
    rest = _rest_refusals(client)
    ws = _ws_refusals(client)
    assert _state(client)["robot"]["phase"] == "homing"  # all of it was asked during homing
    for name in ("jog", "goto", "home", "gripper", "scan", "override"):
        assert rest[name] == (409, "homing"), (name, rest[name])
    assert ws["command"] == "homing"
    # the PTU does not depend on the arm: it may move while the arm homes
    assert rest["ptu"][0] == 200 and ws["ptu"] is None
    wait_for(lambda: _state(client)["robot"]["homed"], timeout_s=30)
    wait_for(lambda: _state(client)["robot"]["phase"] == "idle", timeout_s=10)


def test_a_scan_refuses_every_motion_source_with_one_reason(client: TestClient) -> None:
    r = client.post("/api/scans", headers=OP, json=SCAN)
    assert r.status_code == 202, r.json()
    scan_id = r.json()["id"]
    try:
        assert _state(client)["robot"]["phase"] == "scan_hold"
        rest = _rest_refusals(client)
        ws = _ws_refusals(client)
        assert _state(client)["scan"]["status"] == "running"
        for name in ("jog", "goto", "home", "gripper", "scan", "override", "ptu"):
            assert rest[name] == (409, "scan_running"), (name, rest[name])
        assert ws == {"command": "scan_running", "ptu": "scan_running"}
    finally:
        client.post(f"/api/scans/{scan_id}/cancel", headers=OP)
    wait_for(lambda: _state(client)["robot"]["phase"] == "idle", timeout_s=20)


def test_a_plan_refuses_other_plans_scans_and_homing_with_one_reason(client: TestClient) -> None:
    assert client.put("/api/robot/speed", headers=OP, json={"level": 0}).status_code == 200
    # no map: the start-up line to a safe pose is the plan that may run (guard.toml)
    plan = client.post("/api/plans", headers=OP, json={"pose": "scan"})
    assert plan.status_code == 201, plan.json()
    assert client.post(f"/api/plans/{plan.json()['id']}/execute", headers=OP).status_code == 202
    wait_for(lambda: _state(client)["robot"]["phase"] == "plan", timeout_s=5)
    goto = client.post("/api/robot/goto", headers=OP, json={"pose": "home"})
    home = client.post("/api/robot/home", headers=OP)
    scan = client.post("/api/scans", headers=OP, json=SCAN)
    assert _state(client)["robot"]["phase"] == "plan"
    for r in (goto, home, scan):
        assert (r.status_code, r.json()["error"]) == (409, "plan_executing"), r.json()
    # a jog takes over (the newest command wins) and so ends the plan
    assert client.post("/api/robot/jog", headers=OP, json=JOG).status_code == 200
    wait_for(lambda: _state(client)["plan"]["status"] == "aborted", timeout_s=5)
    assert "jog" in _state(client)["plan"]["reason"]
    assert _state(client)["sim"]["contacts"] == 0

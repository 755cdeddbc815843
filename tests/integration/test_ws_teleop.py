"""/ws/teleop end to end on the app: schema, refusals, the lease against REST, events."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient

from support.app import (
    ARM_DRIVERS,
    OP,
    OPERATOR,
    SUP,
    SUPERVISOR,
    acknowledge_unmapped,
    arm_driver_config,
    console,
    home,
    wait_for,
)


@pytest.fixture(scope="module", params=ARM_DRIVERS)
def client(
    tmp_path_factory: pytest.TempPathFactory, request: pytest.FixtureRequest
) -> Iterator[TestClient]:
    tmp = tmp_path_factory.mktemp("teleop")
    config = arm_driver_config(tmp, request.param)
    with console(tmp, time_scale=10.0, config_file=config) as c:
        home(c)
        yield c


class Conn:
    def __init__(self, ws: Any) -> None:
        self.ws = ws
        self.seq = 0
        self.welcome = ws.receive_json()

    def send(self, kind: str, **fields: Any) -> None:
        self.seq += 1
        self.ws.send_text(
            json.dumps({"v": 1, "type": kind, "seq": self.seq, "t_client_ms": 1.5, **fields})
        )

    def next(self, kind: str, limit: int = 200) -> dict[str, Any]:
        for _ in range(limit):
            msg = self.ws.receive_json()
            if msg["type"] == kind:
                return msg  # type: ignore[no-any-return]
        raise AssertionError(f"no {kind} message")


def connect(client: TestClient, token: str = OPERATOR, label: str = "") -> Any:
    return client.websocket_connect(
        f"/ws/teleop?label={label}", headers={"Authorization": f"Bearer {token}"}
    )


def test_teleop_refuses_connections_without_a_valid_token(client: TestClient) -> None:
    from starlette.websockets import WebSocketDisconnect

    with pytest.raises(WebSocketDisconnect) as exc, connect(client, "nope") as ws:
        ws.receive_json()
    assert exc.value.code == 4401


def test_welcome_and_state_messages_carry_version_seq_and_the_lease(client: TestClient) -> None:
    with connect(client, label="alice") as ws:
        c = Conn(ws)
        w = c.welcome
        assert w["v"] == 1 and w["type"] == "welcome" and w["role"] == "operator"
        assert w["you_hold"] is True and w["command_timeout_s"] == pytest.approx(0.1)
        a, b = c.next("state"), c.next("state")
        assert a["v"] == 1 and b["seq"] > a["seq"]
        assert len(b["state"]["robot"]["q_rad"]) == 5 and "guard" in b["state"]
        assert b["lease"]["holder"] == "alice" and b["lease"]["you_hold"] is True
        c.send("ping")
        pong = c.next("pong")
        assert pong["seq"] == c.seq and pong["t_client_ms"] == 1.5


def test_malformed_messages_get_errors_and_the_connection_stays_up(client: TestClient) -> None:
    with connect(client) as ws:
        c = Conn(ws)
        ws.send_text("{broken")
        assert c.next("error")["code"] == "malformed"
        c.send("command", deadman=True, mode="joint", axes=[0, 5, 0, 0, 0])
        err = c.next("error")
        assert err["code"] == "invalid" and "axes" in err["detail"] and err["seq"] == c.seq
        ws.send_bytes(b"\xff\xfe")
        assert c.next("error")["code"] == "malformed"
        c.send("ping")
        assert c.next("pong")["seq"] == c.seq


def test_streamed_commands_move_the_arm_and_the_state_shows_it(client: TestClient) -> None:
    acknowledge_unmapped(client)  # no map yet: the operator holds the acknowledgement
    with connect(client, label="driver") as ws:
        c = Conn(ws)
        q0 = c.next("state")["state"]["robot"]["q_rad"][0]
        for _ in range(25):
            c.send("command", deadman=True, mode="joint", axes=[0.8, 0, 0, 0, 0])
            st = c.next("state")
        assert st["state"]["robot"]["command_source"] == "teleop"
        assert st["ack_seq"] <= c.seq and st["teleop"]["deadman"] is True
        c.send("command", deadman=False, mode="joint", axes=[0.8, 0, 0, 0, 0])
        wait_for(lambda: c.next("state")["state"]["robot"]["status"] == "idle", timeout_s=5)
        q1 = c.next("state")["state"]["robot"]["q_rad"][0]
        assert q1 > q0 + 0.005


def test_second_operator_is_read_only_and_rest_respects_the_lease(client: TestClient) -> None:
    with connect(client, label="alice") as wa, connect(client, label="bob") as wb:
        a, b = Conn(wa), Conn(wb)
        assert a.welcome["you_hold"] and not b.welcome["you_hold"]
        b.send("command", deadman=True, mode="joint", axes=[1, 0, 0, 0, 0])
        err = b.next("error")
        assert err["code"] == "not_holder" and "alice" in err["detail"]
        jog = {"mode": "joint", "velocity": [0.1, 0, 0, 0, 0], "duration_s": 0.1}
        r = client.post("/api/robot/jog", json=jog, headers=OP)
        assert r.status_code == 409 and "alice" in r.json()["detail"]
        ok = client.post(
            "/api/robot/jog", json=jog, headers={**OP, "X-Client-Id": a.welcome["client_id"]}
        )
        assert ok.status_code == 200
        assert client.post("/api/robot/stop", headers=OP).status_code == 200  # anyone stops
        b.send("lease", action="request")
        assert b.next("ack")["detail"] == "pending"
        wait_for(lambda: (a.next("state")["lease"]["request"] or {}).get("from") == "bob")
        a.send("lease", action="refuse")
        assert a.next("ack")["detail"] == "refused"
        b.send("lease", action="request")
        a.send("lease", action="accept")
        wait_for(lambda: b.next("state")["lease"]["you_hold"], timeout_s=5)
    events = client.get("/api/events?kind=lease_acquired&limit=1000", headers=OP).json()
    assert any(e["data"]["reason"] == "handed over" for e in events["events"])


def test_supervisor_sees_state_but_every_command_is_refused(client: TestClient) -> None:
    with connect(client, SUPERVISOR) as ws:
        c = Conn(ws)
        assert c.welcome["role"] == "supervisor" and not c.welcome["you_hold"]
        assert "robot" in c.next("state")["state"]
        for kind, fields in (
            ("command", {"deadman": True, "mode": "xyz", "axes": [0.5, 0, 0, 0, 0]}),
            ("stop", {}),
            ("lease", {"action": "request"}),
            ("ptu", {"pan_rad": 0.1, "tilt_rad": 0.0}),
        ):
            c.send(kind, **fields)
            assert c.next("error")["code"] == "read_only", kind
    r = client.post("/api/robot/stop", headers=SUP)
    assert r.status_code == 403


def test_ptu_targets_from_head_tracking_are_applied_within_limits(client: TestClient) -> None:
    with connect(client) as ws:
        c = Conn(ws)
        c.send("ptu", pan_rad=0.3, tilt_rad=-0.1)

        def pan() -> float:
            return float(c.next("state")["state"]["ptu"]["pan_rad"])

        wait_for(lambda: math.isclose(pan(), 0.3, abs_tol=0.01), timeout_s=10)
        c.send("ptu", pan_rad=9.0, tilt_rad=0.0)
        assert c.next("error")["code"] == "out_of_range"


def test_disconnects_and_watchdog_stops_are_logged_events(client: TestClient) -> None:
    acknowledge_unmapped(client)
    with connect(client, label="carol") as ws:
        c = Conn(ws)
        for _ in range(5):
            c.send("command", deadman=True, mode="joint", axes=[0, 0, 0, 0, 0.5])
            c.next("state")
        # the stream stops without a release: the watchdog decelerates the arm

        def stale() -> bool:
            return bool(c.next("state")["state"]["robot"]["status"] in ("stale", "idle"))

        wait_for(stale, timeout_s=5)
    kinds = {e["kind"] for e in client.get("/api/events?limit=1000", headers=OP).json()["events"]}
    assert {"teleop_connect", "teleop_disconnect", "watchdog_stop", "lease_acquired"} <= kinds


def test_console_config_serves_the_site_gamepad_mapping(client: TestClient) -> None:
    cfg = client.get("/api/console/config", headers=SUP).json()
    assert cfg["role"] == "supervisor" and cfg["protocol_version"] == 1
    assert len(cfg["gamepad"]["joint"]) == 5 and "main_scan" in cfg["gamepad"]["buttons"]
    schema = client.get("/api/teleop/schema", headers=OP).json()
    assert schema["version"] == 1
    page = client.get("/")
    assert page.status_code == 200 and 'id="video-area"' in page.text


def test_gamepad_motion_and_head_tracking_are_refused_while_a_scan_runs(
    client: TestClient,
) -> None:
    r = client.post("/api/scans", headers=OP, json={"kind": "local"})
    assert r.status_code == 202
    scan_id = r.json()["id"]
    try:
        with connect(client, label="scanner-watch") as ws:
            c = Conn(ws)
            q0 = c.next("state")["state"]["robot"]["setpoint_q_rad"]
            c.send("command", deadman=True, mode="joint", axes=[0.8, 0, 0, 0, 0])
            err = c.next("error")
            assert err["code"] == "scan_running"
            c.send("ptu", pan_rad=0.2, tilt_rad=0.0)
            assert c.next("error")["code"] == "scan_running"
            assert c.next("state")["state"]["robot"]["setpoint_q_rad"] == q0
    finally:
        client.post(f"/api/scans/{scan_id}/cancel", headers=OP)
        wait_for(
            lambda: client.get(f"/api/scans/{scan_id}", headers=OP).json()["status"] != "running",
            timeout_s=20,
        )

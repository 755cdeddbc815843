"""The console on the native Controller-USB driver against its emulator: every latched
controller fault, injected mid-move, ends in a stopped arm, a typed 503 on REST naming the
fault, a ``device_fault`` event, and a new initialize (and homing after a lost link) before the
arm moves again; a REST stop mid-move clears the emulated controller's queue."""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient

from support.app import OP, acknowledge_unmapped, arm_driver_config, console, home, wait_for

JOG = {"mode": "joint", "velocity": [1.0, 0, 0, 0, 0], "duration_s": 1.0}


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    tmp = tmp_path_factory.mktemp("er4u")
    with console(tmp, config_file=arm_driver_config(tmp, "er4u_usb")) as c:
        home(c)
        yield c


def robot(client: TestClient) -> dict:  # type: ignore[type-arg]
    return client.get("/api/state", headers=OP).json()["robot"]  # type: ignore[no-any-return]


def _emulator(client: TestClient):  # type: ignore[no-untyped-def]
    rig = client.app.state.rig  # type: ignore[attr-defined]
    return lambda kind, on=True: rig.core.call("sim", action="controller_fault", kind=kind, on=on)


def _recover(client: TestClient) -> None:
    assert client.post("/api/robot/initialize", headers=OP).status_code == 202
    wait_for(lambda: robot(client)["initialized"] and robot(client)["busy"] is None)
    if not robot(client)["homed"]:
        assert client.post("/api/robot/home", headers=OP).status_code == 202
        wait_for(lambda: robot(client)["homed"] and robot(client)["busy"] is None)


@pytest.mark.parametrize(
    ("kind", "fault"),
    [
        ("emergency", "emergency"),
        ("impact", "impact"),
        ("jam", "position_error"),
        ("unplug", "usb_disconnected"),
        ("silent", "usb_timeout"),
    ],
)
def test_each_controller_fault_stops_the_arm_and_is_a_typed_503(
    client: TestClient, kind: str, fault: str
) -> None:
    inject = _emulator(client)
    acknowledge_unmapped(client)
    assert client.post("/api/robot/jog", headers=OP, json=JOG).status_code == 200
    inject(kind)
    answers: list[dict] = []  # type: ignore[type-arg]

    def refused() -> bool:
        r = client.post("/api/robot/jog", headers=OP, json=JOG)
        if r.status_code == 503:
            answers.append(r.json())
            return True
        assert r.status_code == 200, r.text
        return False

    wait_for(refused, timeout_s=20)
    body = answers[-1]
    assert body["error"] == "device_fault" and body["device"] == "arm"
    assert body["fault"] == fault
    assert not robot(client)["initialized"]
    q0 = robot(client)["q_rad"]
    time.sleep(0.2)  # 10 s of simulated time: nothing moves
    assert robot(client)["q_rad"] == q0
    r = client.post("/api/robot/gripper", headers=OP, json={"action": "open"})
    assert r.status_code == 503 and r.json()["fault"] == fault
    events = client.get("/api/events?limit=200", headers=OP).json()["events"]
    assert any(e["kind"] == "device_fault" for e in events)
    inject(kind, False)
    _recover(client)
    acknowledge_unmapped(client)
    assert client.post("/api/robot/jog", headers=OP, json=JOG).status_code == 200
    assert client.post("/api/robot/stop", headers=OP).status_code == 200


def test_a_rest_stop_mid_move_clears_the_controllers_queue(client: TestClient) -> None:
    rig = client.app.state.rig  # type: ignore[attr-defined]

    def controller() -> dict[str, int]:
        return rig.core.call("sim", action="arm_controller")  # type: ignore[no-any-return]

    errors_before = controller()["protocol_errors"]
    acknowledge_unmapped(client)
    assert client.post("/api/robot/jog", headers=OP, json=JOG).status_code == 200
    wait_for(lambda: abs(robot(client)["qd_rad_s"][0]) > 0.01)
    clears = controller()["clears"]
    assert client.post("/api/robot/stop", headers=OP).status_code == 200
    after = controller()
    assert after["clears"] > clears  # the stop sent G: the queued setpoints are gone
    assert after["queued"] <= 1  # at most the hold at the measured counts
    q0 = robot(client)["q_rad"]
    wait_for(lambda: not any(robot(client)["qd_rad_s"]))
    assert abs(robot(client)["q_rad"][0] - q0[0]) < 0.01  # it held, it did not run on
    assert after["protocol_errors"] == errors_before  # the stop broke no lock-step

"""Build the console app on the simulated rig for tests, with fast simulated time."""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from fastapi.testclient import TestClient

from rigconsole.app import create_app
from rigconsole.settings import Settings

OPERATOR = "op-token-0123456789abcdef"
SUPERVISOR = "sup-token-0123456789abcdef"
OP = {"Authorization": f"Bearer {OPERATOR}"}
SUP = {"Authorization": f"Bearer {SUPERVISOR}"}
FAST_SIM = Path(__file__).with_name("fast_sim.toml")  # what 50x simulated time cannot keep


def settings(tmp: Path, *, time_scale: float = 50.0, config_file: Path | None = None) -> Settings:
    return Settings(
        operator_token=OPERATOR,
        supervisor_token=SUPERVISOR,
        db_path=str(tmp / "events.db"),
        time_scale=time_scale,
        config_file=FAST_SIM if config_file is None else config_file,
        port=0,
        viser_port=0,
    )


# the arm's drivers the REST and WS suites run over: SimArm, and the native Controller-USB
# driver against its byte-level emulator (the servo loop at the controller's 16 ms period)
ARM_DRIVERS = ("sim", "er4u_usb")
ER4U_EMULATED = """
[rig.arm]
driver = "er4u_usb"
emulate = true
[servo]
rate_hz = 62.5
"""


def arm_driver_config(tmp: Path, driver: str) -> Path | None:
    """A config file putting the arm on ``driver`` (None: the defaults, SimArm)."""
    if driver == "sim":
        return None
    path = tmp / f"arm-{driver}.toml"
    path.write_text(ER4U_EMULATED)
    return path


@contextmanager
def console(tmp: Path, **kw: object) -> Iterator[TestClient]:
    app = create_app(settings(tmp, **kw))  # type: ignore[arg-type]
    with TestClient(app) as client:
        yield client


def wait_for(predicate, timeout_s: float = 10.0, period_s: float = 0.02) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(period_s)
    raise AssertionError("condition not met in time")


def home(client: TestClient) -> None:
    assert client.post("/api/robot/initialize", headers=OP).status_code == 202
    wait_for(lambda: client.get("/api/state", headers=OP).json()["robot"]["initialized"])
    wait_for(lambda: client.get("/api/state", headers=OP).json()["robot"]["busy"] is None)
    assert client.post("/api/robot/home", headers=OP).status_code == 202
    wait_for(lambda: client.get("/api/state", headers=OP).json()["robot"]["homed"])
    wait_for(lambda: client.get("/api/state", headers=OP).json()["robot"]["busy"] is None)


UNMAPPED = {"active": True}


def acknowledge_unmapped(client) -> None:  # type: ignore[no-untyped-def]
    """The operator's held acknowledgement of motion with no scanned map (control/guard.py):
    tests that drive the arm before any scan hold it, as an operator would; it lapses after
    guard.unmapped_timeout_s unless sent again."""
    r = client.put("/api/guard/unmapped", headers=OP, json=UNMAPPED)
    assert r.status_code == 200, r.text

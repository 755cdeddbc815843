"""The control core is its own process: a frozen web process stops the arm as a lost link
does, and a killed core is reported (503, state) and restarted with the arm stopped and not
initialized. Runs the real `rigconsole serve` on 127.0.0.1 and reads the core's own published
state from shared memory while the web process is frozen."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from rigconsole.bench.live import free_port
from rigconsole.core.seqlock import SeqlockReader
from rigconsole.core.state import CoreState
from support.app import OPERATOR, SUPERVISOR

OP = {"Authorization": f"Bearer {OPERATOR}"}


class Served:
    def __init__(self, proc: subprocess.Popen[bytes], base: str) -> None:
        self.proc = proc
        self.http = httpx.Client(base_url=base, headers=OP, timeout=10.0)

    def state(self) -> dict[str, Any]:
        return self.http.get("/api/state").json()  # type: ignore[no-any-return]

    def wait(self, pred: Any, timeout_s: float = 30.0) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                if pred():
                    return
            except (httpx.HTTPError, KeyError):
                pass
            time.sleep(0.05)
        raise AssertionError("condition not met in time")


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Served]:
    tmp: Path = tmp_path_factory.mktemp("core")
    port = free_port()
    env = {
        **os.environ,
        "RIGCONSOLE_OPERATOR_TOKEN": OPERATOR,
        "RIGCONSOLE_SUPERVISOR_TOKEN": SUPERVISOR,
        "RIGCONSOLE_PORT": str(port),
        "RIGCONSOLE_VISER_PORT": str(free_port()),
        "RIGCONSOLE_DB_PATH": str(tmp / "events.db"),
        "RIGCONSOLE_TIME_SCALE": "20",
        "RIGCONSOLE_VIDEO": "0",
        "RIGCONSOLE_VIZ": "0",
    }
    proc = subprocess.Popen(
        [sys.executable, "-m", "rigconsole.cli", "serve"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=open(tmp / "serve.log", "wb"),  # noqa: SIM115 - closed with the process
    )
    s = Served(proc, f"http://127.0.0.1:{port}")
    try:
        s.wait(lambda: s.http.get("/api/health").json()["ok"], timeout_s=90)
        assert s.http.post("/api/robot/initialize").status_code == 202
        s.wait(lambda: s.state()["robot"]["initialized"])
        assert s.http.post("/api/robot/home").status_code == 202
        s.wait(lambda: s.state()["robot"]["homed"] and s.state()["robot"]["busy"] is None)
        yield s
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGCONT)
            proc.terminate()
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()


def _core_state(reader: SeqlockReader) -> CoreState:
    got = reader.read()
    assert got is not None
    return CoreState.decode(got[1])


def test_a_frozen_web_process_stops_the_arm_like_a_lost_link(served: Served) -> None:
    core = served.state()["core"]
    reader = SeqlockReader(core["shm_name"])
    try:
        # no map yet: the operator holds the acknowledgement (control/guard.py)
        assert served.http.put("/api/guard/unmapped", json={"active": True}).status_code == 200
        jog = {"mode": "joint", "velocity": [0.6, 0, 0, 0, 0], "duration_s": 1.0}
        assert served.http.post("/api/robot/jog", json=jog).status_code == 200
        deadline = time.monotonic() + 2.0
        while abs(_core_state(reader).loop.setpoint_qd_rad_s[0]) < 1e-3:
            assert time.monotonic() < deadline, "the jog never started"
            time.sleep(0.005)
        os.kill(served.proc.pid, signal.SIGSTOP)  # the web process freezes mid-jog
        t_freeze = time.monotonic()
        try:
            while abs(_core_state(reader).loop.setpoint_qd_rad_s[0]) > 0.0:
                # the jog would hold for 1 s; the core's link watchdog stops it much sooner
                assert time.monotonic() - t_freeze < 0.9, "still moving with the web frozen"
                time.sleep(0.005)
            stopped_after_s = time.monotonic() - t_freeze
            frozen = _core_state(reader)
            assert not frozen.web_link_ok
            assert frozen.loop.status in ("stopping", "idle")
            ticks = frozen.loop.tick
            time.sleep(0.25)  # at rest the core publishes every 0.1 s (core/publish_gate.py)
            assert _core_state(reader).loop.tick > ticks  # the core keeps ticking alone
        finally:
            os.kill(served.proc.pid, signal.SIGCONT)
        assert stopped_after_s < 0.9
        served.wait(lambda: served.state()["core"]["web_link_ok"], timeout_s=5)
        kinds = [e["kind"] for e in served.http.get("/api/events?limit=1000").json()["events"]]
        assert "web_link_lost" in kinds and "web_link_restored" in kinds
    finally:
        reader.close()


def test_a_killed_core_is_reported_and_restarted_stopped_and_uninitialized(
    served: Served,
) -> None:
    before = served.state()
    assert before["core"]["up"] and before["robot"]["homed"]
    os.kill(before["core"]["pid"], signal.SIGKILL)
    served.wait(lambda: not served.state()["core"]["up"], timeout_s=5)
    down = served.state()
    assert down["robot"]["phase"] == "core_down" and "exited" in down["core"]["reason"]
    jog = {"mode": "joint", "velocity": [0.3, 0, 0, 0, 0], "duration_s": 0.2}
    r = served.http.post("/api/robot/jog", json=jog)
    assert r.status_code == 503 and r.json()["error"] == "core_down"
    assert served.http.get("/api/health").json()["ok"] is False
    served.wait(lambda: served.state()["core"]["up"], timeout_s=60)
    after = served.state()
    assert after["core"]["pid"] != before["core"]["pid"] and after["core"]["restarts"] == 1
    assert not after["robot"]["initialized"] and not after["robot"]["homed"]
    assert np.allclose(after["robot"]["qd_rad_s"], 0.0)
    r = served.http.post("/api/robot/jog", json=jog)
    assert r.status_code == 409 and r.json()["error"] == "not_initialized"
    kinds = [e["kind"] for e in served.http.get("/api/events?limit=1000").json()["events"]]
    assert "core_down" in kinds and "core_restarted" in kinds

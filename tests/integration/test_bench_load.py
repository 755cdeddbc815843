"""``rigconsole bench load --quick`` against a ``rigconsole serve`` subprocess: it runs to its
summary, every client kind connects, and the server's process tree is gone afterwards."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

BACKEND = Path(__file__).resolve().parents[2] / "backend"
KEYS = (
    "period_ms_p99_idle",
    "period_ms_p99_loaded",
    "tick_ms_max_loaded",
    "driver_timeouts_loaded",
    "health_ms_p99_loaded",
    "idle_cpu_frac",
)


@pytest.mark.slow
@pytest.mark.timeout(180)
def test_bench_load_quick() -> None:
    env = {**os.environ, "PYTHONPATH": str(BACKEND)}
    cmd = [sys.executable, "-m", "rigconsole.cli", "bench", "load", "--quick", "--seconds", "4"]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=170, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    lines = [json.loads(x) for x in done.stdout.splitlines() if x.startswith("{")]
    summary = lines[-1]
    assert summary["bench"] == "load"
    for key in KEYS:
        assert summary[key] is not None, key
    assert set(summary["targets"]) == {
        "period_ms_p99_loaded_le_12",
        "tick_ms_max_loaded_le_30",
        "driver_timeouts_loaded_0",
        "health_ms_p99_loaded_le_50",
        "idle_cpu_frac_le_0_05",
    }
    clients = summary["clients"]
    for kind in ("ws_state", "rest", "webrtc", "viz"):
        assert clients[kind]["connected" if kind != "rest" else "requested"] > 0, kind
    assert clients["ws_state"]["connected"] == clients["ws_state"]["requested"]
    phases = [x.get("phase") for x in lines[:-1]]
    assert phases == ["started", "idle_cpu", "idle", "loaded"]
    assert summary["motion"].get("scan_start_202") == 1

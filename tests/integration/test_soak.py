"""A 2.5-minute ``rigconsole bench soak`` against a ``rigconsole serve`` subprocess: video
viewers, 3D viewers, teleop sessions passing the lease, scans, plans and imports churn while
the server's process tree is sampled every 10 s with the churn quiesced (no client connected).

What a short run can show, checked strictly after the warm-up (the first third): open fds and
threads, counted with no client connected so they are comparable, grow by at most 2 (median of
the last three samples against the first three: a file opened lazily, a worker pool still
growing to its bound); no WebRTC peer outlives its viewer; every kind of churn happened.

RSS is not judged here: the tree's RSS still climbs for 1-3 minutes after start (native memory:
allocator, video pipeline; tracemalloc keeps < 0.25 MB of Python objects over 3 minutes), so a
2.5-minute slope says little, and a 3-minute run cost 3.5 of the suite's minutes as an expected
failure that could not fail. ``rigconsole bench soak --minutes 30`` judges it (target 1 MB/h;
figures in the closing notes: 787 MB/h over a 3-minute run at session 4, flattening).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

BACKEND = Path(__file__).resolve().parents[2] / "backend"
MINUTES = 2.5
GROWTH_TOLERANCE = 2

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def soak() -> list[dict[str, Any]]:
    env = {**os.environ, "PYTHONPATH": str(BACKEND)}
    cmd = [sys.executable, "-m", "rigconsole.cli", "bench", "soak",
           "--minutes", str(MINUTES), "--sample-s", "10"]  # fmt: skip
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=420, check=False)
    assert done.returncode == 0, done.stderr[-3000:]
    return [json.loads(x) for x in done.stdout.splitlines() if x.startswith("{")]


@pytest.mark.timeout(450)
def test_soak_churns_without_growth(soak: list[dict[str, Any]]) -> None:
    s = soak[-1]
    assert s["bench"] == "soak"
    # 10 s apart from 50 s on when calm (10); each sample first waits for the churn to go
    # quiet, so a loaded machine gets fewer (4 in a full suite run at 08:22). Growth is the
    # median of the last three against the first three (overlapping when few)
    assert s["samples_after_warmup"] >= 4
    assert s["all_samples_quiet"], soak
    churn = s["churn"]
    for key in ("video_sessions", "viz_sessions", "lease_passed", "import_201", "plan_201"):
        assert churn.get(key, 0) >= 2, (key, churn, s["churn_errors"])
    # a scan ran to its end (complete, or incomplete when a loaded machine slowed its readings)
    ended = churn.get("scan_complete", 0) + churn.get("scan_incomplete", 0)
    assert ended >= 1, (churn, s["churn_errors"])
    assert s["fd_growth"] <= GROWTH_TOLERANCE, soak
    assert s["thread_growth"] <= GROWTH_TOLERANCE, soak
    assert all(r.get("video_peers") in (0, None) for r in soak[:-1]), "peers outlived viewers"
    assert s["period_ms_p99_max"] is not None

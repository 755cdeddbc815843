"""The scenario scripts in examples/ run as a tester would run them: as programs, over HTTP
(httpx) against a console on loopback, each exiting 0 only when every expectation held."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from rigconsole.bench.live import live_server
from support import app as support_app
from support.app import OPERATOR

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    tmp = tmp_path_factory.mktemp("examples")
    cfg = support_app.settings(tmp, time_scale=50.0).model_copy(
        update={"viz": False, "video": False}
    )
    with live_server(cfg) as (base, _app):
        yield base


@pytest.mark.timeout(600)
@pytest.mark.parametrize("script", ["pipe_guard_stop.py", "ptu_unplugged_mid_scan.py"])
def test_the_example_scenario_holds(live: str, script: str) -> None:
    run = subprocess.run(
        [sys.executable, str(EXAMPLES / script), "--url", live, "--token", OPERATOR],
        capture_output=True,
        text=True,
        timeout=500,
    )
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    summary = json.loads(run.stdout.strip().splitlines()[-1])
    assert summary["ok"] is True

"""The replay page in headless Chromium: a recording of a jog, replayed — seeking moves the
drawn arm and both eyes show the recorded video (decoded from the MCAP's H.264), play advances
the time, markers and events are on the timeline."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from support.app import OP, SUPERVISOR, settings, wait_for
from support.browser import artifacts_dir, chromium, live_server

pytestmark = [pytest.mark.browser, pytest.mark.timeout(600)]
SEEK = """(v) => { const el = document.getElementById('timeline');
  el.value = String(v); el.dispatchEvent(new Event('input')); }"""
CONFIG = '[recorder]\nvideo = "always"\nflush_interval_s = 0.2\n'


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, str]]:
    tmp: Path = tmp_path_factory.mktemp("replay-page")
    (tmp / "rec.toml").write_text(CONFIG)
    s = settings(tmp, time_scale=20, config_file=tmp / "rec.toml").model_copy(update={"viz": False})
    with live_server(s) as (base, _app):
        http = httpx.Client(base_url=base, headers=OP, timeout=60)
        assert http.post("/api/robot/initialize").status_code == 202
        wait_for(lambda: http.get("/api/state").json()["robot"]["initialized"], timeout_s=30)
        wait_for(lambda: not http.get("/api/state").json()["robot"]["busy"], timeout_s=30)
        assert http.post("/api/robot/home").status_code == 202
        wait_for(lambda: http.get("/api/state").json()["robot"]["homed"], timeout_s=30)
        wait_for(lambda: not http.get("/api/state").json()["robot"]["busy"], timeout_s=30)
        http.put("/api/recording", json={"active": False})  # a fresh file for the jog
        wait_for(lambda: http.get("/api/recording").json()["file"] is None)
        http.put("/api/recording", json={"active": True})
        wait_for(lambda: http.get("/api/recording").json()["file"] is not None)
        for _ in range(4):
            assert http.put("/api/guard/unmapped", json={"active": True}).status_code == 200
            jog = {"mode": "joint", "velocity": [1.0, 0.0, 0.0, 0.0, 0.0], "duration_s": 1.0}
            assert http.post("/api/robot/jog", json=jog).status_code == 200
            time.sleep(1.0)  # the jog holds for its duration on the live server
        assert http.post("/api/recording/markers", json={"label": "turned"}).status_code == 201
        name = http.get("/api/recording").json()["file"]
        http.put("/api/recording", json={"active": False})
        wait_for(lambda: http.get("/api/recording").json()["file"] is None)
        yield base, name


def _arm_pixels(page) -> str:  # type: ignore[no-untyped-def]
    return page.evaluate("document.getElementById('arm').toDataURL()")


def test_replay_shows_the_arm_and_the_video_moving_with_the_timeline(recording) -> None:
    base, name = recording
    with chromium() as ctx:
        page = ctx.new_page()
        page.goto(f"{base}/static/replay.html?file={name}#token={SUPERVISOR}")
        page.wait_for_function("window.__replay && window.__replay.tl !== null", timeout=30_000)
        assert page.locator("#marks .marker").count() == 1
        assert "recording_marker" in page.inner_text("#events")
        page.wait_for_function(
            "document.getElementById('eye0').naturalWidth === 800"
            " && document.getElementById('eye1').naturalWidth === 800",
            timeout=30_000,
        )
        start_arm, start_src = _arm_pixels(page), page.get_attribute("#eye0", "src")
        page.evaluate(SEEK, 900)
        page.wait_for_function(
            f"document.getElementById('eye0').src !== {start_src!r}"
            " && document.getElementById('eye0').naturalWidth === 800",
            timeout=30_000,
        )
        assert _arm_pixels(page) != start_arm  # the base turned: the drawn arm moved
        page.evaluate(SEEK, 0)
        page.click("#play")
        page.wait_for_function("window.__replay.t > 5e8", timeout=30_000)
        page.click("#play")
        assert "joints (deg)" in page.inner_text("#hud")
        page.screenshot(path=str(artifacts_dir() / "replay_page.png"))

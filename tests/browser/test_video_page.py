"""Headless Chromium plays both eyes on the operator page and measures fps and latency."""

from __future__ import annotations

import time
from pathlib import Path

import httpx
import pytest

from support.app import OPERATOR, SUP, settings
from support.browser import artifacts_dir, chromium, live_server

pytestmark = pytest.mark.browser


def test_operator_page_plays_both_eyes_with_fps_and_latency_readouts(tmp_path: Path) -> None:
    # the 3D view off: its software WebGL would take the CPU the video test is about
    quiet = settings(tmp_path).model_copy(update={"viz": False})
    with live_server(quiet) as (url, _app), chromium() as ctx:
        page = ctx.new_page()
        page.goto(f"{url}/#token={OPERATOR}")
        page.wait_for_function(
            "() => [...document.querySelectorAll('#video-area video')]"
            ".filter(v => v.videoWidth > 0 && v.currentTime > 0).length === 2",
            timeout=60_000,
        )
        page.wait_for_function(
            "() => parseFloat(document.getElementById('video-area').dataset.fps) > 0"
            " && document.getElementById('video-area').dataset.latencyMs !== ''"
            " && document.getElementById('video-area').dataset.latencyMs !== undefined",
            timeout=30_000,
        )
        latency = float(page.eval_on_selector("#video-area", "e => e.dataset.latencyMs"))
        assert 0 <= latency < 5000
        sizes = page.eval_on_selector_all("#video-area video", "vs => vs.map(v => v.videoWidth)")
        assert sizes == [800, 800]
        # the views: side by side is two eyes wide; anaglyph and one eye are one eye wide
        page.select_option("#video-view", "sbs")
        page.wait_for_function("() => document.querySelector('.video-canvas').width === 1600")
        page.select_option("#video-view", "anaglyph")
        page.wait_for_function("() => document.querySelector('.video-canvas').width === 800")
        page.screenshot(path=str(artifacts_dir() / "video_anaglyph.png"))
        # the page's own figures reach the server's state
        deadline = time.monotonic() + 20
        clients: list[dict[str, object]] = []
        while time.monotonic() < deadline:
            clients = httpx.get(f"{url}/api/state", headers=SUP).json()["video"]["clients"]
            if any(isinstance(c.get("fps"), float | int) and c["fps"] > 0 for c in clients):  # type: ignore[operator]
                break
            time.sleep(0.3)
        assert any(c.get("role") == "operator" and c.get("fps", 0) > 0 for c in clients)  # type: ignore[operator]

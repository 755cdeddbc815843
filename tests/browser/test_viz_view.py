"""Headless Chromium renders the 3D view through the console's port: the arm and a cloud are
visible (the screenshot is not blank) and the picture changes when the arm moves."""

from __future__ import annotations

import io
from pathlib import Path

import httpx
import numpy as np
import pytest

from support.app import OP, SUPERVISOR, settings, wait_for
from support.browser import artifacts_dir, chromium, live_server

PAGE_PARAMS = "hideViserLogo"


def _image(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)


def _ready_arm(base: str) -> None:
    with httpx.Client(base_url=base, headers=OP, timeout=10) as api:
        assert api.post("/api/robot/initialize").status_code == 202
        wait_for(lambda: api.get("/api/state").json()["robot"]["initialized"], timeout_s=15)
        wait_for(lambda: api.get("/api/state").json()["robot"]["busy"] is None, timeout_s=15)
        assert api.post("/api/robot/home").status_code == 202
        wait_for(lambda: api.get("/api/state").json()["robot"]["homed"], timeout_s=15)
        wait_for(lambda: api.get("/api/state").json()["robot"]["busy"] is None, timeout_s=15)


def _jog_base(base: str) -> None:
    with httpx.Client(base_url=base, headers=OP, timeout=10) as api:
        assert api.put("/api/robot/speed", json={"level": 4}).status_code in (200, 202)
        body = {"mode": "joint", "velocity": [1.0, 0, 0, 0, 0], "duration_s": 1.0}
        assert api.post("/api/robot/jog", json=body).status_code in (200, 202)
        wait_for(lambda: abs(api.get("/api/state").json()["robot"]["q_rad"][0]) > 0.3, 10)


@pytest.mark.browser
@pytest.mark.timeout(90)
def test_headless_chromium_renders_arm_and_cloud_and_follows_the_arm(tmp_path: Path) -> None:
    # time_scale 10: homing takes 2 s, and the simulated arm's integration stays cheap per tick
    with live_server(settings(tmp_path, time_scale=10.0)) as (base, app):
        rig, viz = app.state.rig, app.state.viz
        rng = np.random.default_rng(0)
        cloud = rig.sim_world.sample_surface_points(0.015, (0.2, -0.6, 0.01), (0.8, 0.6, 0.9), rng)
        rig.set_map(cloud, "browser-test", wait=True)
        _ready_arm(base)
        with chromium() as ctx:
            page = ctx.new_page()
            requests: list[str] = []
            page.on("request", lambda r: requests.append(r.url))
            page.set_viewport_size({"width": 800, "height": 600})
            login = ctx.request.post(f"{base}/api/session", data={"token": SUPERVISOR})
            assert login.ok  # the context's cookie jar now holds the session
            page.goto(f"{base}/viz/?{PAGE_PARAMS}")
            page.wait_for_selector("canvas", timeout=30_000)
            wait_for(lambda: len(viz.server.get_clients()) >= 1, timeout_s=30)
            page.wait_for_timeout(2500)  # software WebGL renders at a few frames per second
            before_png = page.screenshot()
            _jog_base(base)
            page.wait_for_timeout(2500)
            after_png = page.screenshot()
        out = artifacts_dir()
        (out / "viz_before.png").write_bytes(before_png)
        (out / "viz_after.png").write_bytes(after_png)
    before, after = _image(before_png), _image(after_png)
    assert before.std() > 10  # not blank: arm, cloud, grid on the background
    changed = np.mean(np.any(np.abs(after - before) > 30, axis=2))
    assert changed > 0.005, changed  # the arm moved in the picture
    offline = [u for u in requests if not u.startswith((base, f"blob:{base}", "data:"))]
    assert offline == [], offline  # everything from the console itself, no CDN

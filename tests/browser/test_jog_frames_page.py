"""The operator page selects the xyz jog frame with the mode button (gamepad X, key M):
joint -> xyz base -> xyz tool -> xyz camera; the HUD names it; the teleop commands carry it,
and in the camera frame the stick's "forward" drives the TCP where the cameras look."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from rigconsole.bench.live import live_server
from rigconsole.config import load_config
from rigconsole.kinematics.arm import ArmKinematics
from rigconsole.kinematics.head import pose_base_head
from support.app import OP, OPERATOR, acknowledge_unmapped, settings, wait_for
from support.browser import chromium

FAKE_GAMEPAD = Path(__file__).resolve().parents[1] / "support" / "fake_gamepad.js"
DEADMAN = 4  # config/gamepad.toml


def state(http: httpx.Client) -> dict[str, Any]:
    return http.get("/api/state").json()  # type: ignore[no-any-return]


def open_console(browser: Any, base: str) -> Any:
    page = browser.new_page()
    page.set_viewport_size({"width": 1400, "height": 900})
    page.goto(f"{base}/?label=frames#token={OPERATOR}")
    page.wait_for_function("!location.hash.includes('token')")
    page.wait_for_function("window.__console && window.__console.ui.state !== null")
    return page


def pad(page: Any, *, axes: list[float], deadman: bool) -> None:
    page.evaluate(f"__fakeGamepad.set({{axes: {axes}, buttons: {{{DEADMAN}: {int(deadman)}}}}})")


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    s = settings(tmp_path_factory.mktemp("frames"), time_scale=10).model_copy(
        update={"video": False, "viz": False}
    )
    with live_server(s) as (base, _app):
        http = httpx.Client(base_url=base, headers=OP, timeout=10)
        assert http.post("/api/robot/initialize").status_code == 202
        wait_for(lambda: state(http)["robot"]["initialized"] and not state(http)["robot"]["busy"])
        assert http.post("/api/robot/home").status_code == 202
        wait_for(lambda: state(http)["robot"]["homed"] and not state(http)["robot"]["busy"])
        yield base


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    with chromium() as ctx:
        ctx.add_init_script(path=str(FAKE_GAMEPAD))
        yield ctx


def test_the_mode_button_cycles_the_jog_frames_and_camera_forward_follows_the_view(
    server: str, browser: Any
) -> None:
    cfg = load_config()
    kin = ArmKinematics(cfg.arm)
    http = httpx.Client(base_url=server, headers=OP, timeout=10)
    assert http.put("/api/ptu", json={"pan_rad": 0.8, "tilt_rad": -0.2}).status_code == 200
    wait_for(lambda: abs(state(http)["ptu"]["pan_rad"] - 0.8) < 0.01)
    acknowledge_unmapped(http)
    page = open_console(browser, server)
    try:
        page.wait_for_function("window.__console.ui.lease.you_hold === true")
        for label in ("xyz (base)", "xyz (tool)", "xyz (camera)"):
            page.click("#mode-btn")
            page.wait_for_function(
                f"document.getElementById('mode-btn').innerText.includes({label!r})"
            )
        page.wait_for_function(
            "document.getElementById('hud').dataset.text.includes('MODE XYZ · CAMERA FRAME')"
        )
        s0 = state(http)
        view = pose_base_head(
            kin,
            np.array(s0["robot"]["q_rad"]),
            s0["ptu"]["pan_rad"],
            s0["ptu"]["tilt_rad"],
            cfg.arm.ptu_mount,
        )[:3, 0]
        tcp0 = np.array(s0["robot"]["tcp_m"])
        page.evaluate("__fakeGamepad.connect()")
        pad(page, axes=[0, -0.8, 0, 0], deadman=True)  # left stick up: forward
        wait_for(
            lambda: np.linalg.norm(np.array(state(http)["robot"]["tcp_m"]) - tcp0) > 0.01,
            timeout_s=10,
        )
        pad(page, axes=[0, 0, 0, 0], deadman=False)
        moved = np.array(state(http)["robot"]["tcp_m"]) - tcp0
        assert float(moved @ view / np.linalg.norm(moved)) > 0.95
        page.click("#mode-btn")  # and round to joint mode
        page.wait_for_function("window.__console.ui.mode === 'joint'")
    finally:
        page.close()


def test_the_page_has_a_favicon_served_without_credentials(server: str, browser: Any) -> None:
    page = browser.new_page()
    try:
        page.goto(f"{server}/")
        href = page.get_attribute("link[rel=icon]", "href")
        assert href == "/static/favicon.svg"
        r = httpx.get(f"{server}{href}")  # public, like the page's other static files
        assert r.status_code == 200 and r.headers["content-type"].startswith("image/svg")
        assert "<svg" in r.text
    finally:
        page.close()


def test_without_a_session_the_page_shows_only_the_sign_in_form(server: str, browser: Any) -> None:
    browser.clear_cookies()
    page = browser.new_page()
    try:
        page.goto(f"{server}/?label=nobody")
        page.wait_for_selector("#login:not([hidden])")
        assert page.is_visible("#login-token") and page.is_visible("#login-go")
        for hidden in ("#topbar", "#layout", "#stop", "[data-action=main_scan]"):
            assert not page.is_visible(hidden), hidden
        page.fill("#login-token", "not-a-valid-token-0123456789")
        page.click("#login-go")
        page.wait_for_function("document.getElementById('login-error').innerText.length > 0")
        assert not page.is_visible("#layout")
        page.fill("#login-token", OPERATOR)
        page.click("#login-go")
        page.wait_for_function("window.__console && window.__console.ui.state !== null")
        assert page.is_visible("#layout") and page.is_visible("#stop")
    finally:
        page.close()

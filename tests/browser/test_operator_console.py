"""The operator console in headless Debian Chromium with a fake gamepad (WEBSTACK.md R5, R6):
drive the simulated rig end to end through the page, the deadman, page close, the lease, the
supervisor view, a scan button, and a screenshot for the record."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from support.app import OP, OPERATOR, SUPERVISOR, acknowledge_unmapped, settings, wait_for
from support.browser import artifacts_dir, chromium, live_server

pytestmark = pytest.mark.browser
FAKE_GAMEPAD = Path(__file__).resolve().parents[1] / "support" / "fake_gamepad.js"
DEADMAN = 4  # config/gamepad.toml


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    # video and the 3D view are other pages' business: off, so the 2 cores drive this one.
    # time_scale 10 (homing in 2 s): at 50x the simulated arm's integration of a moving arm
    # costs ~0.4 s CPU per second and starves a loaded 2-core machine
    s = settings(tmp_path_factory.mktemp("console"), time_scale=10).model_copy(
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


def state(http: httpx.Client) -> dict[str, Any]:
    return http.get("/api/state").json()  # type: ignore[no-any-return]


def api(base: str) -> httpx.Client:
    return httpx.Client(base_url=base, headers=OP, timeout=10)


def open_console(browser: Any, base: str, token: str = OPERATOR, label: str = "alice") -> Any:
    page = browser.new_page()
    page.set_viewport_size({"width": 1400, "height": 900})
    page.goto(f"{base}/?label={label}#token={token}")  # the printed URL: token after '#'
    page.wait_for_function("!location.hash.includes('token')")
    page.wait_for_function("window.__console && window.__console.ui.state !== null")
    return page


def pad(page: Any, *, axes: list[float] | None = None, deadman: bool | None = None) -> None:
    fields = []
    if axes is not None:
        fields.append(f"axes: {axes}")
    if deadman is not None:
        fields.append(f"buttons: {{{DEADMAN}: {int(deadman)}}}")
    page.evaluate(f"__fakeGamepad.set({{{', '.join(fields)}}})")


def at_rest(http: httpx.Client) -> bool:
    s = state(http)["robot"]
    return not any(s["qd_rad_s"]) and s["status"] in ("idle", "stale", "stopping")


def test_page_loads_with_an_operator_token_and_takes_control(server: str, browser: Any) -> None:
    page = open_console(browser, server)
    try:
        page.wait_for_function("window.__console.ui.lease.you_hold === true")
        page.wait_for_function("!document.querySelector('[data-action=main_scan]').disabled")
        page.wait_for_function("document.querySelector('#st-rig').innerText.includes('homed')")
        assert page.inner_text("#conn") == "connected"
        assert page.inner_text("#role") == "operator"
        assert page.is_enabled("[data-action=main_scan]") and page.is_enabled("#stop")
        assert page.locator("#video-area").count() == 1 and page.locator("#hud").count() == 1
        assert "homed" in page.inner_text("#st-rig")
    finally:
        page.close()


def test_deadman_and_stick_drive_the_arm_in_both_modes_and_release_stops(
    server: str, browser: Any
) -> None:
    http = api(server)
    acknowledge_unmapped(http)  # no map yet: the operator holds the acknowledgement
    page = open_console(browser, server)
    try:
        page.wait_for_function("window.__console.ui.lease.you_hold === true")
        page.evaluate("__fakeGamepad.connect()")
        q0 = state(http)["robot"]["q_rad"]
        pad(page, axes=[0.0, 0.0, 0.0, 0.0])  # stick without the deadman: nothing moves
        pad(page, axes=[0.7, 0, 0, 0])
        time.sleep(0.3)
        assert state(http)["robot"]["q_rad"][0] == pytest.approx(q0[0], abs=1e-6)
        shown = page.inner_text("#st-joints")
        pad(page, deadman=True)  # joint mode: left stick x -> base (inverted in the mapping)
        wait_for(lambda: state(http)["robot"]["q_rad"][0] < q0[0] - 0.03, timeout_s=10)
        assert state(http)["robot"]["command_source"] == "teleop"
        page.wait_for_function(f"document.getElementById('st-joints').innerText !== {shown!r}")
        pad(page, deadman=False)
        wait_for(lambda: at_rest(http), timeout_s=5)
        q_rest = state(http)["robot"]["setpoint_q_rad"]
        time.sleep(0.3)
        assert state(http)["robot"]["setpoint_q_rad"] == q_rest  # stays stopped
        # xyz mode via the button; left stick up = forward (+x of the base frame)
        page.click("#mode-btn")
        page.wait_for_function("window.__console.ui.mode === 'xyz'")
        x0 = state(http)["robot"]["tcp_m"][0]
        pad(page, axes=[0, -0.8, 0, 0], deadman=True)
        wait_for(lambda: state(http)["robot"]["tcp_m"][0] > x0 + 0.01, timeout_s=10)
        assert state(http)["robot"]["mode"] == "xyz"
        # a gamepad unplugged mid-motion (deadman still "held") stops the arm
        page.evaluate("__fakeGamepad.disconnect()")
        wait_for(lambda: at_rest(http), timeout_s=5)
        page.wait_for_function(
            "document.getElementById('log').innerText.includes('gamepad disconnected')"
        )
    finally:
        page.close()


def test_closing_the_page_stops_the_arm_and_passes_the_lease(server: str, browser: Any) -> None:
    http = api(server)
    acknowledge_unmapped(http)
    a = open_console(browser, server, label="alice")
    b = open_console(browser, server, label="bob")
    try:
        a.wait_for_function("window.__console.ui.lease.you_hold === true")
        b.wait_for_function("window.__console.ui.lease.holder === 'alice'")
        assert not b.is_enabled("[data-action=home]")  # read-only until the lease passes
        assert b.is_visible("#lease-request")
        b.click("#lease-request")
        a.wait_for_selector("#takeover", state="visible")
        assert "bob" in a.inner_text("#takeover-text")
        a.evaluate("__fakeGamepad.connect()")
        pad(a, axes=[0, 0, 0, 0.6], deadman=True)  # right stick y -> elbow
        wait_for(lambda: any(state(http)["robot"]["qd_rad_s"]), timeout_s=10)
        t_close = time.monotonic()
        a.close()
        wait_for(lambda: at_rest(http), timeout_s=5, period_s=0.005)
        assert time.monotonic() - t_close < 1.5  # ws close -> stop; the watchdog backs it up
        b.wait_for_function("window.__console.ui.lease.you_hold === true")
        # the controls are re-enabled on the next render after the lease passes
        b.wait_for_function("!document.querySelector('[data-action=home]').disabled")
        assert b.is_enabled("[data-action=home]")
        kinds = [e["kind"] for e in http.get("/api/events?limit=1000").json()["events"]]
        assert "teleop_disconnect" in kinds and "lease_request" in kinds
    finally:
        for p in (a, b):
            if not p.is_closed():
                p.close()


def test_supervisor_page_shows_state_but_cannot_command(server: str, browser: Any) -> None:
    http = api(server)
    page = open_console(browser, server, token=SUPERVISOR, label="sue")
    try:
        assert "SUPERVISOR" in page.inner_text("#role")
        buttons = page.locator("[data-action]")
        assert buttons.count() >= 13
        for i in range(buttons.count()):
            assert not buttons.nth(i).is_enabled()
        assert not page.is_visible("#lease-request")
        q0 = state(http)["robot"]["setpoint_q_rad"]
        page.evaluate(
            "window.__console.teleop.send('command', "
            "{deadman: true, mode: 'joint', axes: [1, 0, 0, 0, 0]})"
        )
        page.wait_for_function("document.getElementById('log').innerText.includes('read_only')")
        time.sleep(0.2)
        assert state(http)["robot"]["setpoint_q_rad"] == q0
        assert "homed" in page.inner_text("#st-rig")  # the state still streams
    finally:
        page.close()


def test_main_scan_button_starts_a_scan(server: str, browser: Any) -> None:
    http = api(server)
    acknowledge_unmapped(http)  # no map yet: the operator holds the acknowledgement
    page = open_console(browser, server)
    try:
        page.wait_for_function("window.__console.ui.lease.you_hold === true")
        with page.expect_response("**/api/scans") as resp:
            page.click("[data-action=main_scan]")
        assert resp.value.status == 202
        scan_id = resp.value.json()["id"]
        page.wait_for_function("document.getElementById('st-scan').innerText.includes('main')")
        assert http.get(f"/api/scans/{scan_id}").json()["kind"] == "main"
        client_id = page.evaluate("window.__console.teleop.welcome.client_id")
        http.post(f"/api/scans/{scan_id}/cancel", headers={"X-Client-Id": client_id})
    finally:
        page.close()


def test_console_screenshot_for_the_record(server: str, browser: Any) -> None:
    page = open_console(browser, server, label="alice")
    try:
        page.wait_for_function("window.__console.ui.lease.you_hold === true")
        page.evaluate("__fakeGamepad.connect()")
        pad(page, axes=[0, 0, 0, -0.4], deadman=True)
        time.sleep(1.0)
        out = artifacts_dir() / "operator_console.png"
        page.screenshot(path=str(out))
        pad(page, axes=[0, 0, 0, 0], deadman=False)
        assert out.stat().st_size > 10_000
    finally:
        page.close()


def test_remap_panel_learns_an_axis_and_saves_it_in_the_browser(server: str, browser: Any) -> None:
    page = open_console(browser, server)
    try:
        page.evaluate("__fakeGamepad.connect()")
        page.click("#remap summary")
        page.locator("#remap-body button", has_text="learn").first.click()  # joint: base
        pad(page, axes=[0, 0, 0, 0.9])
        page.wait_for_function("window.__console.mapping.joint[0].axis === 3")
        saved = page.evaluate("JSON.parse(localStorage.getItem('rigconsole.gamepad.mapping.v1'))")
        assert saved["joint"][0]["axis"] == 3
        pad(page, axes=[0, 0, 0, 0])
        page.click("text=Reset to site default")
        page.wait_for_function("window.__console.mapping.joint[0].axis === 0")
        assert page.evaluate("localStorage.getItem('rigconsole.gamepad.mapping.v1')") is None
    finally:
        page.close()


def test_login_field_then_logout_button_end_to_end(server: str, browser: Any) -> None:
    """No token in the URL: the page asks for one; the typed token becomes a session cookie
    (never stored by the page); "Log out" ends the session and shows the login field again."""
    browser.clear_cookies()  # earlier tests' session
    page = browser.new_page()
    try:
        page.goto(f"{server}/?label=lou")
        page.wait_for_selector("#login:not([hidden])")
        page.fill("#login-token", OPERATOR)
        page.click("#login-go")
        page.wait_for_function("window.__console && window.__console.ui.state !== null")
        assert page.evaluate("document.cookie") == ""  # HttpOnly: the page cannot read it
        assert OPERATOR not in page.evaluate("JSON.stringify({...sessionStorage, ...localStorage})")
        page.click("#logout")
        page.wait_for_selector("#login:not([hidden])")
        assert page.evaluate("fetch('/api/state').then(r => r.status)") == 401
    finally:
        page.close()


HUD_WITH = """async ([guard]) => {
  const { drawHud } = await import("/static/hud.js");
  const s = structuredClone(window.__console.ui.state);
  Object.assign(s.guard, guard);
  const canvas = document.createElement("canvas");
  canvas.style.width = "1280px"; canvas.style.height = "720px";
  document.body.append(canvas);
  const m = { state: s, mode: "joint", frame: "base", deadman: false, connected: true,
              lease: null, role: "operator", rttMs: 3, link: null, video: null, notice: null,
              head: { on: false, yaw: null, pitch: null }, timeoutMs: 300 };
  drawHud(canvas, m);
  drawHud(canvas, m);  // dataset.text holds the previous frame's lines
  canvas.remove();
  return canvas.dataset.text;
}"""


def test_the_hud_says_when_unseen_space_caps_the_speed(server: str, browser: Any) -> None:
    """The guard slows the arm near never-observed space (guard.unknown_policy); the HUD says
    so, with the distance and the cap, instead of leaving the operator with a slow arm."""
    page = open_console(browser, server, label="uma")

    def hud(**guard: Any) -> str:
        text: str = page.evaluate(HUD_WITH, [guard])
        return text

    try:
        capped = hud(no_map=False, status="clear", unknown_distance_m=0.042, unknown_speed_cap=0.35)
        assert "UNSEEN SPACE 4.2 cm away — speed capped to 35%" in capped, capped
        free = hud(no_map=False, status="clear", unknown_distance_m=0.3, unknown_speed_cap=1.0)
        assert "UNSEEN SPACE" not in free, free
        no_map = hud(no_map=True, unmapped=False, status="no_map", unknown_distance_m=0.0,
                     unknown_speed_cap=0.1)  # fmt: skip
        assert "NO MAP" in no_map and "UNSEEN SPACE" not in no_map, no_map  # one reason shown
    finally:
        page.close()

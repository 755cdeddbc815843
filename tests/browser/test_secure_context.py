"""The page knows its context (frontend/context.js). Chromium reaches the console as a remote
host, ``rig.test`` mapped to 127.0.0.1 with ``--host-resolver-rules`` (WEBSTACK.md §6): over
``http://`` it is not a secure context, the banner says gamepad/headset/orientation are
unavailable and how to fix it, and the keyboard still drives; over ``https://`` with a test CA
(trustme) it is a secure context, there is no banner and the (fake) gamepad drives."""

from __future__ import annotations

import ssl
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from rigconsole.tls import spki_sha256_base64
from support.app import OP, OPERATOR, acknowledge_unmapped, settings, wait_for
from support.browser import chromium, live_server

pytestmark = pytest.mark.browser
trustme = pytest.importorskip("trustme", reason="pip install trustme (the [test] extra)")
FAKE_GAMEPAD = Path(__file__).resolve().parents[1] / "support" / "fake_gamepad.js"
HOST = "rig.test"
DEADMAN = 4  # config/gamepad.toml


def _homed(http: httpx.Client) -> None:
    state = lambda: http.get("/api/state").json()["robot"]  # noqa: E731
    assert http.post("/api/robot/initialize").status_code == 202
    wait_for(lambda: state()["initialized"] and not state()["busy"])
    assert http.post("/api/robot/home").status_code == 202
    wait_for(lambda: state()["homed"] and not state()["busy"])


@pytest.fixture(scope="module")
def ca() -> Any:
    return trustme.CA()


@pytest.fixture(scope="module")
def https_server(
    tmp_path_factory: pytest.TempPathFactory, ca: Any
) -> Iterator[tuple[str, httpx.Client, str]]:
    tmp = tmp_path_factory.mktemp("https")
    leaf = ca.issue_cert(HOST, "127.0.0.1")
    cert, key = tmp / "rig.crt", tmp / "rig.key"
    leaf.cert_chain_pems[0].write_to_path(str(cert))
    for extra in leaf.cert_chain_pems[1:]:
        extra.write_to_path(str(cert), append=True)
    leaf.private_key_pem.write_to_path(str(key))
    s = settings(tmp, time_scale=10).model_copy(update={"video": False, "viz": False})
    with live_server(s, tls=(cert, key), url_host=HOST) as (base, _app):
        ctx = ssl.create_default_context()
        ca.configure_trust(ctx)
        port = base.rsplit(":", 1)[1]
        http = httpx.Client(base_url=f"https://127.0.0.1:{port}", headers=OP, verify=ctx)
        _homed(http)
        yield base, http, spki_sha256_base64(leaf.cert_chain_pems[0].bytes())


@pytest.fixture(scope="module")
def http_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, httpx.Client]]:
    s = settings(tmp_path_factory.mktemp("http"), time_scale=10).model_copy(
        update={"video": False, "viz": False}
    )
    with live_server(s, url_host=HOST) as (base, _app):
        port = base.rsplit(":", 1)[1]
        http = httpx.Client(base_url=f"http://127.0.0.1:{port}", headers=OP, timeout=10)
        _homed(http)
        yield base, http


def open_console(ctx: Any, base: str) -> Any:
    page = ctx.new_page()
    page.set_viewport_size({"width": 1400, "height": 900})
    page.goto(f"{base}/?label=remote#token={OPERATOR}")
    page.wait_for_function("window.__console && window.__console.ui.state !== null")
    page.wait_for_function("window.__console.ui.lease.you_hold === true")
    return page


def test_over_http_from_a_remote_name_the_banner_shows_and_the_keyboard_still_drives(
    http_server: tuple[str, httpx.Client],
) -> None:
    base, http = http_server
    assert base.startswith(f"http://{HOST}:")
    acknowledge_unmapped(http)
    with chromium((f"--host-resolver-rules=MAP {HOST} 127.0.0.1",)) as ctx:
        page = open_console(ctx, base)
        assert page.evaluate("window.isSecureContext") is False
        assert page.is_visible("#insecure")
        banner = page.inner_text("#insecure")
        for words in ("gamepad", "headset", "orientation", "HTTPS", "Keyboard driving"):
            assert words in banner
        q0 = http.get("/api/state").json()["robot"]["q_rad"][0]
        page.keyboard.down("Space")  # the deadman
        page.keyboard.down("d")  # channel 0 (base) positive
        moved = lambda: abs(http.get("/api/state").json()["robot"]["q_rad"][0] - q0) > 0.03  # noqa: E731
        wait_for(moved, timeout_s=10)
        page.keyboard.up("d")
        page.keyboard.up("Space")


def test_over_https_with_a_trusted_certificate_there_is_no_banner_and_the_gamepad_drives(
    https_server: tuple[str, httpx.Client, str],
) -> None:
    base, http, spki = https_server
    assert base.startswith(f"https://{HOST}:")
    acknowledge_unmapped(http)
    flags = (
        f"--host-resolver-rules=MAP {HOST} 127.0.0.1",
        f"--ignore-certificate-errors-spki-list={spki}",
    )
    with chromium(flags) as ctx:
        ctx.add_init_script(path=str(FAKE_GAMEPAD))
        page = open_console(ctx, base)
        assert page.evaluate("window.isSecureContext") is True
        assert page.evaluate("location.protocol") == "https:"
        assert not page.is_visible("#insecure")
        page.evaluate("__fakeGamepad.connect()")
        page.wait_for_function("document.getElementById('pad').innerText.includes('Fake Xbox')")
        q0 = http.get("/api/state").json()["robot"]["q_rad"][0]
        page.evaluate(f"__fakeGamepad.set({{axes: [0.7, 0, 0, 0], buttons: {{{DEADMAN}: 1}}}})")
        moved = lambda: http.get("/api/state").json()["robot"]["q_rad"][0] < q0 - 0.03  # noqa: E731
        wait_for(moved, timeout_s=10)
        assert http.get("/api/state").json()["robot"]["command_source"] == "teleop"
        page.evaluate(f"__fakeGamepad.set({{buttons: {{{DEADMAN}: 0}}}})")

"""The operator page through the userspace impairment proxy (bench/impair.py): under 150 ms
RTT, 30 ms jitter and 2 % loss the page shows the degraded link (RTT, loss, age of the last
state), and after the link drops for 5 s it reconnects by itself and the lease goes back to
the same operator (nobody took it)."""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import httpx
import pytest

from rigconsole.bench.impair import Impairment, TcpImpairProxy
from support.app import OP, OPERATOR, settings
from support.browser import chromium, live_server

pytestmark = pytest.mark.browser
CLEAN = Impairment(delay_ms=0, jitter_ms=0, loss=0)


@pytest.fixture
def proxied(tmp_path: Any) -> Iterator[tuple[TcpImpairProxy, httpx.Client]]:
    s = settings(tmp_path, time_scale=10).model_copy(update={"video": False, "viz": False})
    with live_server(s) as (base, _app):
        proxy = TcpImpairProxy(int(base.rsplit(":", 1)[1]), CLEAN)
        try:
            yield proxy, httpx.Client(base_url=base, headers=OP, timeout=10)
        finally:
            proxy.close()


@pytest.mark.timeout(180)
def test_degraded_link_shows_and_a_dropped_link_reconnects_to_the_same_lease(
    proxied: tuple[TcpImpairProxy, httpx.Client],
) -> None:
    proxy, http = proxied
    with chromium() as ctx:
        page = ctx.new_page()
        page.goto(f"http://127.0.0.1:{proxy.port}/?label=alice#token={OPERATOR}")
        page.wait_for_function("window.__console && window.__console.ui.lease?.you_hold === true")
        page.wait_for_function("window.__console.ui.link?.lastRttMs !== null", timeout=10_000)
        assert page.evaluate("window.__console.ui.link.degraded") is False

        proxy.imp = Impairment()  # 150 ms RTT, 30 ms jitter, 2 % loss from now on
        t0 = time.monotonic()
        # what the operator sees: the HUD's link pill says so
        page.wait_for_function(
            "document.getElementById('rtt').innerText.includes('DEGRADED')", timeout=5_000
        )
        shown_s = time.monotonic() - t0
        print(f"\ndegraded link shown {shown_s * 1000:.0f} ms after the impairment began")
        assert shown_s < 1.0  # the HUD shows a degraded link within 1 s (641 ms at load 20+)
        # the RTT figure catches up with the link (a ping still unanswered counts as it waits)
        page.wait_for_function("window.__console.ui.link.lastRttMs > 100", timeout=5_000)
        # and the warning holds while the link stays bad: it does not flicker off between two
        # late messages (it once read "RTT 2 ms ... state 55 ms old" a moment after DEGRADED)
        for _ in range(10):
            pill = page.inner_text("#rtt")
            assert "DEGRADED" in pill and "loss" in pill and "state" in pill, pill
            assert page.evaluate("window.__console.ui.link.degraded") is True
            time.sleep(0.1)

        proxy.down(5.0)  # the link drops for 5 s
        page.wait_for_function("window.__console.ui.connected === false", timeout=5_000)
        t_back = proxy.up_until_s
        page.wait_for_function(
            "window.__console.ui.connected && window.__console.ui.lease?.you_hold === true",
            timeout=20_000,
        )
        print(f"reconnected {time.perf_counter() - t_back:.1f} s after the link returned")
        lease = http.get("/api/state").json().get("lease") or {}
        holder = page.evaluate("window.__console.ui.lease.holder")
        assert holder == "alice", (holder, lease)

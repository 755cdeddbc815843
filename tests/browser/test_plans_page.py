"""The plans page in headless Chromium: pick a goal, plan, see the preview, approve, and watch
the simulated arm follow it without contact."""

from __future__ import annotations

from collections.abc import Iterator

import httpx
import pytest

from support.app import OP, OPERATOR, settings, wait_for
from support.browser import artifacts_dir, chromium, live_server

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, httpx.Client]]:
    s = settings(tmp_path_factory.mktemp("plans-page"), time_scale=10).model_copy(
        update={"video": False, "viz": False}
    )
    with live_server(s) as (base, _app):
        http = httpx.Client(base_url=base, headers=OP, timeout=10)
        assert http.post("/api/robot/initialize").status_code == 202
        wait_for(lambda: http.get("/api/state").json()["robot"]["initialized"], timeout_s=20)
        wait_for(lambda: not http.get("/api/state").json()["robot"]["busy"], timeout_s=20)
        assert http.post("/api/robot/home").status_code == 202
        wait_for(lambda: http.get("/api/state").json()["robot"]["homed"], timeout_s=20)
        assert http.put("/api/robot/speed", json={"level": 4}).status_code == 200
        yield base, http


def test_the_operator_plans_previews_approves_and_the_arm_follows(
    server: tuple[str, httpx.Client],
) -> None:
    base, http = server
    with chromium() as ctx:
        page = ctx.new_page()
        page.goto(f"{base}/static/plans.html#token={OPERATOR}")
        page.wait_for_function("!location.hash.includes('token')")
        page.wait_for_selector("#pose option[value=scan]", state="attached")
        page.select_option("#pose", "scan")
        page.click("#plan")
        page.wait_for_selector("#summary tr")
        assert "planned" in page.inner_text("#summary")
        assert page.is_enabled("#execute")
        page.click("#execute")
        page.wait_for_function(
            "document.getElementById('progress').textContent.includes('complete')",
            timeout=30_000,
        )
        page.screenshot(path=str(artifacts_dir() / "plans_page.png"))
    s = http.get("/api/state").json()
    assert s["plan"]["status"] == "complete" and s["sim"]["contacts"] == 0

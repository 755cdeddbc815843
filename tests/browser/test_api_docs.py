"""/docs renders Swagger UI in headless Chromium from files the console ships (no CDN): the
operations list appears, and every request the page makes goes to the console itself."""

from __future__ import annotations

from pathlib import Path

import pytest

from support.app import settings
from support.browser import chromium, live_server

pytestmark = pytest.mark.browser


@pytest.mark.timeout(90)
def test_swagger_ui_renders_offline_from_shipped_assets(tmp_path: Path) -> None:
    quiet = settings(tmp_path).model_copy(update={"video": False, "viz": False})
    with live_server(quiet) as (base, _app), chromium() as ctx:
        page = ctx.new_page()
        requests: list[str] = []
        page.on("request", lambda r: requests.append(r.url))
        page.goto(f"{base}/docs")  # public: no credentials
        page.wait_for_selector(".opblock", timeout=30_000)
        operations = page.locator(".opblock-summary-path").all_inner_texts()
        assert "/api/session" in operations and "/api/robot/jog" in operations
        assert len(operations) > 20
        elsewhere = [u for u in requests if not u.startswith((base, "data:"))]
        assert elsewhere == [], elsewhere  # nothing from a CDN
        assert f"{base}/static/vendor/swagger-ui/swagger-ui-bundle.js" in requests

"""A real uvicorn server on loopback answering an httpx client."""

from __future__ import annotations

from pathlib import Path

import httpx

from rigconsole.bench.live import live_server
from support.app import OP, settings


def test_uvicorn_on_loopback_serves_state_and_docs(tmp_path: Path) -> None:
    with (
        live_server(settings(tmp_path)) as (base, _app),
        httpx.Client(base_url=base, timeout=5.0) as client,
    ):
        assert base.startswith("http://127.0.0.1:")
        r = client.get("/api/state", headers=OP)
        assert r.status_code == 200
        assert len(r.json()["robot"]["q_rad"]) == 5
        assert client.get("/api/state").status_code == 401
        assert client.get("/openapi.json").status_code == 200
        assert "rigconsole" in client.get("/").text

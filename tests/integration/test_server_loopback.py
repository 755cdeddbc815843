"""A real uvicorn server on loopback answering an httpx client."""

from __future__ import annotations

import socket
import threading
import time
from pathlib import Path

import httpx
import uvicorn

from rigconsole.app import create_app
from support.app import OP, settings


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_uvicorn_on_loopback_serves_state_and_docs(tmp_path: Path) -> None:
    port = _free_port()
    app = create_app(settings(tmp_path))
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    try:
        base = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 20
        while not server.started and time.monotonic() < deadline:
            time.sleep(0.05)
        assert server.started
        with httpx.Client(base_url=base, timeout=5.0) as client:
            r = client.get("/api/state", headers=OP)
            assert r.status_code == 200
            assert len(r.json()["robot"]["q_rad"]) == 5
            assert client.get("/api/state").status_code == 401
            assert client.get("/openapi.json").status_code == 200
            assert "rigconsole" in client.get("/").text
    finally:
        server.should_exit = True
        thread.join(timeout=10)
    assert not thread.is_alive()

"""Limits through the real app: body size (413), rate limits (429 + Retry-After), and the
import parsed off the event loop."""

from __future__ import annotations

import threading
from collections.abc import Iterator

import numpy as np
import pytest
from fastapi.testclient import TestClient

from rigconsole.api.limits import RateLimiter
from rigconsole.api.routes import scans as scans_routes
from rigconsole.limits_config import RateLimit
from rigconsole.mapping.formats import format_3dmapdata
from support.app import OP, SUP, console


class ManualClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture(scope="module")
def client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    tmp = tmp_path_factory.mktemp("limits")
    extra = tmp / "limits.toml"
    extra.write_text("[limits]\nmax_body_bytes = 8192\nmax_import_bytes = 65536\n")
    with console(tmp, config_file=extra) as c:
        yield c


def test_a_body_over_the_limit_is_413_with_the_error_body(client: TestClient) -> None:
    big = b'{"active": true, "pad": "' + b"x" * 10_000 + b'"}'
    r = client.put(
        "/api/guard/override", headers={**OP, "Content-Type": "application/json"}, content=big
    )
    assert r.status_code == 413
    assert r.json()["error"] == "too_large" and "8192" in r.json()["detail"]
    assert client.get("/api/guard", headers=OP).json()["override"] is False


def test_an_oversized_body_without_a_token_is_refused_unread(client: TestClient) -> None:
    # credentials come first (api/gate.py): no token is 401, before the body is read
    r = client.post("/api/robot/jog", content=b"x" * 9000)
    assert r.status_code == 401


def test_a_chunked_body_over_the_limit_is_413(client: TestClient) -> None:
    def chunks() -> Iterator[bytes]:
        for _ in range(20):
            yield b"x" * 1000

    r = client.post("/api/robot/jog", headers=OP, content=chunks())
    assert r.status_code == 413 and r.json()["error"] == "too_large"


def test_imports_have_their_own_larger_limit(client: TestClient) -> None:
    small = format_3dmapdata(np.zeros((300, 3)) + 0.5).encode()  # ~3.6 kB < 8 kB
    assert client.post("/api/scans/import", headers=OP, content=small).status_code == 201
    medium = format_3dmapdata(np.full((1000, 3), 0.123456789)).encode()  # > 8 kB, < 64 kB
    assert 8192 < len(medium) < 65536
    assert client.post("/api/scans/import", headers=OP, content=medium).status_code == 201
    huge = b"1\n" + b"0.5\n" * 20_000  # > 64 kB
    r = client.post("/api/scans/import", headers=OP, content=huge)
    assert r.status_code == 413 and "65536" in r.json()["detail"]


def test_costly_commands_are_rate_limited_per_client_with_retry_after(
    client: TestClient,
) -> None:
    app = client.app
    clock = ManualClock()
    saved = app.state.rate_limiter  # type: ignore[attr-defined]
    app.state.rate_limiter = RateLimiter(  # type: ignore[attr-defined]
        {**saved.limits, "plans": RateLimit(burst=2, per_s=0.25)}, clock
    )
    try:
        goal = {"pose": "home"}
        codes = [client.post("/api/plans", headers=OP, json=goal).status_code for _ in range(2)]
        assert 429 not in codes  # 409: not homed; the tokens are spent all the same
        r = client.post("/api/plans", headers=OP, json=goal)
        assert r.status_code == 429
        assert r.headers["retry-after"] == "4"
        assert r.json()["error"] == "rate_limited"
        # supervisors are refused before any token is spent; other limits are untouched
        assert client.post("/api/plans", headers=SUP, json=goal).status_code == 403
        assert client.post("/api/robot/goto", headers=OP, json=goal).status_code != 429
        clock.t += 4.0
        assert client.post("/api/plans", headers=OP, json=goal).status_code != 429
    finally:
        app.state.rate_limiter = saved  # type: ignore[attr-defined]


def test_openapi_documents_429_with_retry_after_on_costly_commands(client: TestClient) -> None:
    paths = client.get("/openapi.json").json()["paths"]
    for path, method in [
        ("/api/scans", "post"),
        ("/api/plans", "post"),
        ("/api/robot/goto", "post"),
        ("/api/scans/import", "post"),
    ]:
        assert "Retry-After" in paths[path][method]["responses"]["429"]["headers"]
    assert "429" not in paths["/api/robot/jog"]["post"]["responses"]


def test_the_import_is_parsed_off_the_event_loop_so_health_answers_meanwhile(
    client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The parser blocks until /api/health has answered: on the event loop it would deadlock."""
    health_answered = threading.Event()
    parsing = threading.Event()
    real = scans_routes.parse_3dmapdata

    def slow_parse(text: str) -> np.ndarray:  # type: ignore[type-arg]
        parsing.set()
        assert health_answered.wait(10.0), "health did not answer while the import was parsed"
        return real(text)

    monkeypatch.setattr(scans_routes, "parse_3dmapdata", slow_parse)
    result: dict[str, int] = {}
    body = format_3dmapdata(np.full((10, 3), 0.4)).encode()
    thread = threading.Thread(
        target=lambda: result.update(
            status=client.post("/api/scans/import", headers=OP, content=body).status_code
        )
    )
    thread.start()
    assert parsing.wait(10.0)
    assert client.get("/api/health").status_code == 200
    health_answered.set()
    thread.join(10.0)
    assert result["status"] == 201


def test_exports_stream_the_same_text_as_before(client: TestClient) -> None:
    points = np.array([[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]])
    r = client.post("/api/scans/import", headers=OP, content=format_3dmapdata(points).encode())
    scan_id = r.json()["id"]
    txt = client.get(f"/api/scans/{scan_id}/points?format=txt", headers=OP)
    assert txt.text == format_3dmapdata(points.astype(np.float32).astype(np.float64))
    js = client.get(f"/api/scans/{scan_id}/points", headers=OP).json()
    assert js["frame"] == "base" and np.allclose(js["points_m"], points)
    ply = client.get(f"/api/scans/{scan_id}/points?format=ply", headers=OP)
    assert ply.headers["content-type"].startswith("application/x-ply")
    assert ply.text.splitlines()[-1] == "0.400000 0.500000 0.600000"

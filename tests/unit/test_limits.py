"""Request limits: the body size middleware (pure ASGI) and the token-bucket rate limiter."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

import pytest
from starlette.types import Message, Receive, Scope, Send

from rigconsole.api.limits import BodySizeLimit, RateLimiter
from rigconsole.config import ConfigError, load_config
from rigconsole.limits_config import RateLimit


class ManualClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_a_bucket_allows_its_burst_then_says_when_to_retry() -> None:
    clock = ManualClock()
    limiter = RateLimiter({"plans": RateLimit(burst=3, per_s=0.5)}, clock)
    assert [limiter.take("plans", "a") for _ in range(3)] == [None, None, None]
    wait = limiter.take("plans", "a")
    assert wait == pytest.approx(2.0)  # one token back at 0.5 per second
    clock.t += 1.0
    assert limiter.take("plans", "a") == pytest.approx(1.0)
    clock.t += 1.0
    assert limiter.take("plans", "a") is None


def test_buckets_are_per_client_and_per_limit() -> None:
    clock = ManualClock()
    limits = {"plans": RateLimit(burst=1, per_s=1.0), "scans": RateLimit(burst=1, per_s=1.0)}
    limiter = RateLimiter(limits, clock)
    assert limiter.take("plans", "a") is None
    assert limiter.take("plans", "a") is not None
    assert limiter.take("plans", "b") is None
    assert limiter.take("scans", "a") is None


def test_a_bucket_refills_only_to_its_burst() -> None:
    clock = ManualClock()
    limiter = RateLimiter({"x": RateLimit(burst=2, per_s=10.0)}, clock)
    clock.t += 3600.0
    assert [limiter.take("x", "a") is None for _ in range(3)] == [True, True, False]


def test_full_buckets_are_forgotten_so_memory_stays_bounded() -> None:
    clock = ManualClock()
    limiter = RateLimiter({"x": RateLimit(burst=1, per_s=1.0)}, clock)
    for i in range(5000):
        clock.t += 0.01
        limiter.take("x", f"client-{i}")
    assert len(limiter) <= 1100


# ---- the body size middleware -------------------------------------------------------------


def _run(
    limit: int, chunks: list[bytes], headers: list[tuple[bytes, bytes]]
) -> tuple[list[Message], int, bytes]:
    """Send ``chunks`` through BodySizeLimit to an app that reads the whole body."""
    read = 0
    seen = b""
    sent: list[Message] = []

    async def app(scope: Scope, receive: Receive, send: Send) -> None:
        nonlocal seen
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                break
            seen += message.get("body", b"")
            if not message.get("more_body"):
                break
        await send({"type": "http.response.start", "status": 200, "headers": []})
        await send({"type": "http.response.body", "body": b"ok"})

    async def receive() -> Message:
        nonlocal read
        chunk = chunks[read]
        read += 1
        return {"type": "http.request", "body": chunk, "more_body": read < len(chunks)}

    async def send(message: Message) -> None:
        sent.append(message)

    scope: Scope = {"type": "http", "path": "/api/robot/jog", "headers": headers}
    asyncio.run(BodySizeLimit(app, max_bytes=limit, per_path={})(scope, receive, send))
    return sent, read, seen


def test_a_declared_content_length_over_the_limit_is_413_with_nothing_read() -> None:
    sent, read, _ = _run(100, [b"x" * 200], [(b"content-length", b"200")])
    assert read == 0
    assert sent[0]["status"] == 413
    body = json.loads(sent[1]["body"])
    assert body["error"] == "too_large" and "100 bytes" in body["detail"]


def test_a_chunked_body_is_refused_when_it_passes_the_limit_and_not_read_further() -> None:
    chunks = [b"x" * 40] * 10  # 400 bytes, no Content-Length
    sent, read, seen = _run(100, chunks, [(b"transfer-encoding", b"chunked")])
    assert read == 3  # 120 bytes > 100: the fourth chunk is never asked for
    assert [m["status"] for m in sent if m["type"] == "http.response.start"] == [413]
    assert len(seen) == 80  # the app saw what was under the limit, then a disconnect


def test_bodies_within_the_limit_pass_untouched() -> None:
    sent, read, seen = _run(100, [b"x" * 50, b"y" * 50], [(b"content-length", b"100")])
    assert read == 2 and seen == b"x" * 50 + b"y" * 50
    assert sent[0]["status"] == 200


def test_limits_config_refuses_bad_values_naming_file_and_field(tmp_path: Path) -> None:
    bad = tmp_path / "limits.toml"
    bad.write_text("[limits]\nmax_body_bytes = 10\n")
    with pytest.raises(ConfigError) as info:
        load_config(bad)
    assert str(bad) in str(info.value) and "limits.max_body_bytes" in str(info.value)
    bad.write_text("[limits.rate_limits]\nplans = { burst = 0, per_s = 1.0 }\n")
    with pytest.raises(ConfigError, match=r"limits\.rate_limits\.plans\.burst"):
        load_config(bad)
    bad.write_text("[limits]\nmax_body_bytes = 8192\nmax_import_bytes = 4096\n")
    with pytest.raises(ConfigError, match="max_import_bytes must be at least"):
        load_config(bad)

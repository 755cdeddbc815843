"""Request limits: a body size limit (pure ASGI middleware) and per-client rate limits on the
commands that cost (token buckets, injected clock). Values: config/limits.toml.

Body size. A request whose ``Content-Length`` is over the limit is answered 413 before any of
its body is read; a chunked body is counted as it streams and answered 413 the moment it
passes the limit (the rest is not read: the app sees the client gone). The limit is
``limits.max_body_bytes``, or ``limits.max_import_bytes`` on the import route.

Rate limits. One token bucket per (limit name, client); the client is the credential (hashed,
never kept in clear) plus the peer address. An empty bucket answers 429 with ``Retry-After``
(whole seconds until a token is back). Buckets are forgotten once full again, so memory stays
bounded by the clients active in the last ``burst / per_s`` seconds.
"""

from __future__ import annotations

import hashlib
import json
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Any

from fastapi import Depends, HTTPException, Request, status
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from rigconsole.api.auth import Role
from rigconsole.api.deps import operator_role
from rigconsole.limits_config import LimitsConfig, RateLimit

IMPORT_PATH = "/api/scans/import"


def _too_large_body(limit: int) -> bytes:
    detail = f"the request body is larger than {limit} bytes"
    return json.dumps({"error": "too_large", "detail": detail, "field": "body"}).encode()


class BodySizeLimit:
    """Pure ASGI middleware: 413 ``{"error": "too_large", ...}`` for bodies over the limit."""

    def __init__(self, app: ASGIApp, *, max_bytes: int, per_path: dict[str, int]) -> None:
        self.app = app
        self.max_bytes = max_bytes
        self.per_path = dict(per_path)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        limit = self.per_path.get(scope.get("path", ""), self.max_bytes)
        declared = _content_length(scope)
        if declared is not None and declared > limit:
            await _send_413(send, limit)
            return
        received = 0
        refused = False
        started = False

        async def limited_receive() -> Message:
            nonlocal received, refused
            if refused:
                return {"type": "http.disconnect"}
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > limit:
                    refused = True
                    if not started:
                        await _send_413(send, limit)
                    return {"type": "http.disconnect"}
            return message

        async def guarded_send(message: Message) -> None:
            nonlocal started
            if refused:
                return  # the 413 has been sent: whatever the app answers now is dropped
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        await self.app(scope, limited_receive, guarded_send)


def _content_length(scope: Scope) -> int | None:
    for name, value in scope.get("headers", ()):
        if name == b"content-length":
            try:
                return int(value)
            except ValueError:
                return None
    return None


async def _send_413(send: Send, limit: int) -> None:
    body = _too_large_body(limit)
    await send(
        {
            "type": "http.response.start",
            "status": status.HTTP_413_CONTENT_TOO_LARGE,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
                (b"connection", b"close"),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})


# ---- rate limits ------------------------------------------------------------------------------
@dataclass
class _Bucket:
    tokens: float
    t_s: float


class RateLimiter:
    """Token buckets per (name, client). ``clock`` returns seconds (monotonic)."""

    def __init__(self, limits: dict[str, RateLimit], clock: Callable[[], float]) -> None:
        self.limits = dict(limits)
        self.clock = clock
        self._buckets: dict[tuple[str, str], _Bucket] = {}
        self._lock = threading.Lock()

    @classmethod
    def from_config(cls, cfg: LimitsConfig, clock: Callable[[], float]) -> RateLimiter:
        return cls(dict(cfg.rate_limits), clock)

    def take(self, name: str, client: str) -> float | None:
        """Spend one token: None if allowed, else the seconds until one is back."""
        limit = self.limits[name]
        now = self.clock()
        with self._lock:
            bucket = self._buckets.get((name, client))
            if bucket is None:
                bucket = _Bucket(float(limit.burst), now)
            tokens = min(float(limit.burst), bucket.tokens + (now - bucket.t_s) * limit.per_s)
            if tokens < 1.0:
                self._buckets[(name, client)] = _Bucket(tokens, now)
                return (1.0 - tokens) / limit.per_s
            self._buckets[(name, client)] = _Bucket(tokens - 1.0, now)
            self._forget_full(now)
        return None

    def _forget_full(self, now: float) -> None:
        if len(self._buckets) < 1024:
            return
        for key, bucket in list(self._buckets.items()):
            limit = self.limits[key[0]]
            if bucket.tokens + (now - bucket.t_s) * limit.per_s >= limit.burst:
                del self._buckets[key]

    def __len__(self) -> int:
        return len(self._buckets)


def client_key(request: Request) -> str:
    """The credential (hashed) and the peer address: two tokens on one host, or one token on
    two hosts, have separate buckets."""
    credential = (
        request.headers.get("authorization")
        or request.query_params.get("token")
        or request.headers.get("cookie")
        or ""
    )
    digest = hashlib.sha256(credential.encode()).hexdigest()[:16]
    host = request.client.host if request.client else "-"
    return f"{digest}@{host}"


def rate_limited(name: str) -> Any:
    """A route dependency: after the operator check, spend a token of limit ``name``."""

    def dependency(request: Request, _role: Annotated[Role, Depends(operator_role)]) -> None:
        limiter: RateLimiter = request.app.state.rate_limiter
        wait_s = limiter.take(name, client_key(request))
        if wait_s is not None:
            retry = max(1, math.ceil(wait_s))
            raise HTTPException(
                status.HTTP_429_TOO_MANY_REQUESTS,
                f"too many {name} requests from this client: retry in {retry} s",
                headers={"Retry-After": str(retry)},
            )

    dependency.rate_limited = True  # type: ignore[attr-defined]  # read by api/openapi.py
    return Depends(dependency)

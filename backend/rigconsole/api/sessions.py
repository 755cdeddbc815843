"""Login sessions and WebSocket tickets, in memory.

A page exchanges its long-lived token once (``POST /api/session``) for a session: a random
secret in an HttpOnly cookie, an expiry, and a public id that operators see in
``GET /api/sessions`` and can revoke. Only a hash of each secret is kept, and secrets are
looked up by that hash, so neither a listing nor a timing difference reveals one.

A ticket is a short-lived single-use secret for a WebSocket client that cannot send the
cookie (``?ticket=`` on the URL): it carries the role and session of whoever asked for it, is
removed when redeemed, and dies with its session.

Time comes from an injected clock (wall-clock seconds), so tests fake it.
"""

from __future__ import annotations

import hashlib
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from rigconsole.api.auth import Role

COOKIE = "rigconsole_session"
SECRET_BYTES = 32


def _digest(secret: str) -> str:
    return hashlib.sha256(secret.encode("utf-8", "surrogatepass")).hexdigest()


@dataclass
class Session:
    """One login. ``id`` is public (listings, revocation); the secret is never stored."""

    id: str
    role: Role
    created_unix_s: float
    last_seen_unix_s: float
    expires_unix_s: float
    client: str


@dataclass(frozen=True)
class Ticket:
    role: Role
    session_id: str | None
    expires_unix_s: float


class SessionStore:
    """Thread-safe: the ASGI middleware, routes and worker threads all ask it."""

    def __init__(
        self,
        *,
        ttl_s: float,
        ticket_ttl_s: float,
        max_sessions: int,
        clock: Callable[[], float] = time.time,
    ) -> None:
        if ttl_s <= 0 or ticket_ttl_s <= 0 or max_sessions < 1:
            raise ValueError("ttl_s, ticket_ttl_s and max_sessions must be positive")
        self.ttl_s = ttl_s
        self.ticket_ttl_s = ticket_ttl_s
        self.max_sessions = max_sessions
        self._clock = clock
        self._lock = threading.Lock()
        self._by_digest: dict[str, Session] = {}
        self._digest_of: dict[str, str] = {}  # session id -> digest
        self._tickets: dict[str, Ticket] = {}  # ticket digest -> ticket

    # ---- sessions ---------------------------------------------------------------------------
    def create(self, role: Role, client: str) -> tuple[Session, str]:
        """A new session for ``role``; returns it and its secret (for the cookie only)."""
        secret = secrets.token_urlsafe(SECRET_BYTES)
        now = self._clock()
        session = Session(
            id=secrets.token_urlsafe(9),
            role=role,
            created_unix_s=now,
            last_seen_unix_s=now,
            expires_unix_s=now + self.ttl_s,
            client=client[:64],
        )
        with self._lock:
            self._prune(now)
            while len(self._by_digest) >= self.max_sessions:
                oldest = min(self._by_digest.values(), key=lambda s: s.created_unix_s)
                self._drop(oldest.id)
            digest = _digest(secret)
            self._by_digest[digest] = session
            self._digest_of[session.id] = digest
        return session, secret

    def lookup(self, secret: str | None) -> Session | None:
        """The live session with this secret (and note it was seen now), or None."""
        if not secret:
            return None
        now = self._clock()
        with self._lock:
            session = self._by_digest.get(_digest(secret))
            if session is None:
                return None
            if session.expires_unix_s <= now:
                self._drop(session.id)
                return None
            session.last_seen_unix_s = now
            return session

    def get(self, session_id: str) -> Session | None:
        """The live session with this public id, or None."""
        now = self._clock()
        with self._lock:
            digest = self._digest_of.get(session_id)
            session = self._by_digest.get(digest) if digest is not None else None
            return session if session is not None and session.expires_unix_s > now else None

    def active(self, session_id: str) -> bool:
        """Whether the session still exists and has not expired (open WebSockets ask)."""
        return self.get(session_id) is not None

    def now(self) -> float:
        return self._clock()

    def revoke(self, session_id: str) -> Session | None:
        """End a session by its public id; returns it, or None if there was none."""
        with self._lock:
            return self._drop(session_id)

    def list(self) -> list[Session]:
        now = self._clock()
        with self._lock:
            self._prune(now)
            return sorted(self._by_digest.values(), key=lambda s: s.created_unix_s)

    # ---- tickets ----------------------------------------------------------------------------
    def issue_ticket(self, role: Role, session_id: str | None) -> str:
        """A single-use ticket for one WebSocket, valid ``ticket_ttl_s``."""
        ticket = secrets.token_urlsafe(SECRET_BYTES)
        now = self._clock()
        with self._lock:
            self._tickets = {d: t for d, t in self._tickets.items() if t.expires_unix_s > now}
            if len(self._tickets) >= 4 * self.max_sessions:  # bounded even if never redeemed
                self._tickets.pop(next(iter(self._tickets)))
            self._tickets[_digest(ticket)] = Ticket(role, session_id, now + self.ticket_ttl_s)
        return ticket

    def redeem_ticket(self, ticket: str | None) -> Ticket | None:
        """The ticket's grant if it is valid now; it is used up either way."""
        if not ticket:
            return None
        now = self._clock()
        with self._lock:
            grant = self._tickets.pop(_digest(ticket), None)
        if grant is None or grant.expires_unix_s <= now:
            return None
        if grant.session_id is not None and not self.active(grant.session_id):
            return None  # its session was revoked or has expired
        return grant

    # ---- internals (lock held) --------------------------------------------------------------
    def _drop(self, session_id: str) -> Session | None:
        digest = self._digest_of.pop(session_id, None)
        return self._by_digest.pop(digest, None) if digest is not None else None

    def _prune(self, now: float) -> None:
        for session in [s for s in self._by_digest.values() if s.expires_unix_s <= now]:
            self._drop(session.id)

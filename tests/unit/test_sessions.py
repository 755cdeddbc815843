"""Login sessions and WebSocket tickets (api/sessions.py) on a fake clock; the sessions
config refuses bad values; the printed URLs carry tokens only after ``#``."""

from __future__ import annotations

from pathlib import Path

import pytest

from rigconsole.api.auth import Role
from rigconsole.api.gate import OriginPolicy, scrub_secrets
from rigconsole.api.sessions import SessionStore
from rigconsole.cli import page_urls
from rigconsole.config import ConfigError, load_config


class FakeClock:
    def __init__(self, t: float = 1_800_000_000.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def store(clock: FakeClock, **kw: float) -> SessionStore:
    args: dict[str, float] = {"ttl_s": 3600.0, "ticket_ttl_s": 30.0, "max_sessions": 10}
    args.update(kw)
    return SessionStore(
        ttl_s=args["ttl_s"],
        ticket_ttl_s=args["ticket_ttl_s"],
        max_sessions=int(args["max_sessions"]),
        clock=clock,
    )


def test_session_secrets_are_random_and_never_stored_or_listed() -> None:
    s = store(FakeClock())
    a, secret_a = s.create(Role.OPERATOR, "10.0.0.1:5000")
    b, secret_b = s.create(Role.SUPERVISOR, "10.0.0.2:5000")
    assert secret_a != secret_b and len(secret_a) >= 40 and a.id != b.id
    assert s.lookup(secret_a) is a and s.lookup(secret_b) is b
    assert s.lookup(a.id) is None and s.lookup("") is None and s.lookup(None) is None
    listed = repr(s.list()) + repr(vars(s))
    assert secret_a not in listed and secret_b not in listed


def test_session_expires_after_its_ttl_and_lookups_update_last_seen() -> None:
    clock = FakeClock()
    s = store(clock, ttl_s=100.0)
    session, secret = s.create(Role.OPERATOR, "c")
    clock.t += 60
    assert s.lookup(secret) is session and session.last_seen_unix_s == clock.t
    clock.t += 39.9
    assert s.active(session.id)
    clock.t += 0.2
    assert s.lookup(secret) is None and not s.active(session.id) and s.list() == []


def test_revoked_session_is_gone_and_revoking_twice_finds_nothing() -> None:
    s = store(FakeClock())
    session, secret = s.create(Role.SUPERVISOR, "c")
    assert s.revoke(session.id) is session
    assert s.lookup(secret) is None and s.revoke(session.id) is None


def test_store_keeps_at_most_max_sessions_dropping_the_oldest() -> None:
    clock = FakeClock()
    s = store(clock, max_sessions=3)
    made = []
    for _ in range(5):
        clock.t += 1
        made.append(s.create(Role.OPERATOR, "c"))
    assert [x.id for x in s.list()] == [m[0].id for m in made[2:]]
    assert s.lookup(made[0][1]) is None


def test_ticket_is_single_use() -> None:
    s = store(FakeClock())
    session, _ = s.create(Role.OPERATOR, "c")
    ticket = s.issue_ticket(Role.OPERATOR, session.id)
    grant = s.redeem_ticket(ticket)
    assert grant is not None and grant.role is Role.OPERATOR and grant.session_id == session.id
    assert s.redeem_ticket(ticket) is None


def test_ticket_expires_after_its_ttl() -> None:
    clock = FakeClock()
    s = store(clock, ticket_ttl_s=30.0)
    early, late = s.issue_ticket(Role.SUPERVISOR, None), s.issue_ticket(Role.SUPERVISOR, None)
    clock.t += 29.9
    assert s.redeem_ticket(early) is not None
    clock.t += 0.2
    assert s.redeem_ticket(late) is None


def test_ticket_dies_with_its_session() -> None:
    s = store(FakeClock())
    session, _ = s.create(Role.OPERATOR, "c")
    ticket = s.issue_ticket(Role.OPERATOR, session.id)
    s.revoke(session.id)
    assert s.redeem_ticket(ticket) is None


def test_secret_query_parameters_are_removed_from_the_scope() -> None:
    scope = {"query_string": b"label=alice&token=abc&ticket=xyz&x=1"}
    assert scrub_secrets(scope) == {"token": "abc", "ticket": "xyz"}
    assert scope["query_string"] == b"label=alice&x=1"


def test_origin_policy_allows_the_served_origin_and_the_configured_list() -> None:
    policy = OriginPolicy(["https://rig.example:8443"])
    scope = {"type": "websocket", "scheme": "ws", "headers": [(b"host", b"127.0.0.1:8000")]}
    assert policy.allows(scope, "http://127.0.0.1:8000")
    assert policy.allows(scope, "https://RIG.example:8443")
    for bad in ("http://127.0.0.1:8001", "https://127.0.0.1:8000", "http://evil.example", "null"):
        assert not policy.allows(scope, bad), bad
    tls = {"type": "websocket", "scheme": "wss", "headers": [(b"host", b"rig.example")]}
    assert policy.allows(tls, "https://rig.example:443") and not policy.allows(
        tls, "http://rig.example"
    )


def test_sessions_config_refuses_a_bad_origin_naming_file_and_field(tmp_path: Path) -> None:
    assert load_config().sessions.ticket_ttl_s == 30.0
    bad = tmp_path / "origins.toml"
    bad.write_text('[sessions]\nallowed_origins = ["https://rig.example/path"]\n')
    with pytest.raises(ConfigError) as info:
        load_config(bad)
    assert str(bad) in str(info.value) and "sessions.allowed_origins" in str(info.value)
    short = tmp_path / "ttl.toml"
    short.write_text("[sessions]\nticket_ttl_s = 0\n")
    with pytest.raises(ConfigError, match=r"sessions\.ticket_ttl_s"):
        load_config(short)


def test_printed_urls_carry_tokens_only_after_the_hash() -> None:
    lines = page_urls("http://127.0.0.1:8000", "op-secret-token-123", "sup-secret-token-45", True)
    for line in lines:
        url = line.split()[-1]
        assert "?" not in url.split("#")[0]
    assert any(line.endswith("/#token=op-secret-token-123") for line in lines)
    assert sum("sup-secret-token-45" in line.split("#", 1)[-1] for line in lines) == 2

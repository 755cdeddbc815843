"""TURN credentials minted from the shared secret (video/turn.py): coturn's use-auth-secret
scheme, time-limited, and the secret itself never among the servers handed out."""

from __future__ import annotations

import base64
import hashlib
import hmac

import pytest
from pydantic import ValidationError

from rigconsole.config import IceServer, TurnConfig, VideoConfig
from rigconsole.video.turn import expires_s, ice_servers, mint_turn

SECRET = "shared-secret-0123456789"
TURN = TurnConfig(urls=["turn:127.0.0.1:3478?transport=udp"], secret=SECRET, credential_ttl_s=600)


def test_minted_credential_is_the_hmac_of_an_expiring_username() -> None:
    entry = mint_turn(TURN, now_s=1_000_000.0, who="operator")
    assert entry is not None
    expiry, label = entry["username"].split(":", 1)
    assert int(expiry) == 1_000_600 and label == "rigconsole-operator"
    want = hmac.new(SECRET.encode(), entry["username"].encode(), hashlib.sha1).digest()
    assert entry["credential"] == base64.b64encode(want).decode()


def test_credentials_for_later_starts_differ_and_never_hold_the_secret() -> None:
    cfg = VideoConfig(turn=TURN, ice_servers=[IceServer(urls=["stun:127.0.0.1:3478"])])
    a, b = ice_servers(cfg, 1000.0, "operator"), ice_servers(cfg, 2000.0, "operator")
    assert a[0] == {"urls": ["stun:127.0.0.1:3478"], "username": "", "credential": ""}
    assert a[1]["credential"] != b[1]["credential"]
    assert SECRET not in repr(a)
    assert expires_s(cfg, 1000.0) == 1600.0


def test_no_turn_without_urls_or_secret() -> None:
    assert mint_turn(TurnConfig(urls=["turn:x:3478"]), 0.0, "x") is None
    assert ice_servers(VideoConfig(), 0.0, "x") == [] and expires_s(VideoConfig(), 0.0) is None


def test_a_label_cannot_inject_into_the_username() -> None:
    entry = mint_turn(TURN, 0.0, "a:b c/../")
    assert entry is not None and entry["username"].count(":") == 1


def test_relay_only_without_a_turn_server_is_refused() -> None:
    with pytest.raises(ValidationError, match="relay"):
        VideoConfig(ice_transport_policy="relay")
    with pytest.raises(ValidationError, match="turn:"):
        TurnConfig(urls=["stun:127.0.0.1:3478"])

"""ICE servers for both ends of the video, with TURN credentials minted from a shared secret
(coturn ``use-auth-secret``, the "TURN REST API" scheme): username ``"<expiry unix s>:<label>"``,
password ``base64(HMAC-SHA1(secret, username))``. coturn accepts such a credential until its
expiry; nothing long-lived reaches a page, and a leaked credential lapses by itself."""

from __future__ import annotations

import base64
import hashlib
import hmac
from typing import Any

from rigconsole.config import TurnConfig, VideoConfig


def turn_credential(secret: str, username: str) -> str:
    digest = hmac.new(secret.encode(), username.encode(), hashlib.sha1).digest()
    return base64.b64encode(digest).decode("ascii")


def mint_turn(turn: TurnConfig, now_s: float, who: str) -> dict[str, Any] | None:
    """One TURN server entry valid for ``turn.credential_ttl_s`` from ``now_s`` (wall clock),
    or None when no TURN server (or no secret) is configured."""
    if not turn.urls or not turn.secret:
        return None
    expiry = int(now_s + turn.credential_ttl_s)
    safe = "".join(c for c in who if c.isalnum() or c in "-_.")[:32] or "viewer"
    username = f"{expiry}:{turn.username_label}-{safe}"
    return {
        "urls": list(turn.urls),
        "username": username,
        "credential": turn_credential(turn.secret, username),
    }


def ice_servers(cfg: VideoConfig, now_s: float, who: str) -> list[dict[str, Any]]:
    """The configured STUN/TURN servers plus a freshly minted TURN entry, as
    ``RTCIceServer`` dictionaries (the browser's shape; aiortc's takes the same fields)."""
    servers = [s.model_dump() for s in cfg.ice_servers]
    minted = mint_turn(cfg.turn, now_s, who)
    if minted is not None:
        servers.append(minted)
    return servers


def expires_s(cfg: VideoConfig, now_s: float) -> float | None:
    """When the minted credential lapses (unix s), or None without TURN."""
    return now_s + cfg.turn.credential_ttl_s if cfg.turn.urls and cfg.turn.secret else None
